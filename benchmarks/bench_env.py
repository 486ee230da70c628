"""Env steps per second on one core (visibility + state + reward) and peak memory.

Goal (issue 2): >= 500 steps/s, i.e. a 1000-frame episode in <= 2 s, and <= 500 MB peak
RSS. Prints the figures; run with `.venv/bin/python benchmarks/bench_env.py`.

``--baseline PATH`` (issue 13: >= 3x the env step of a5a3dd1) compares this checkout's core
against another checkout of the repository, e.g. one made with
``git worktree add /tmp/old a5a3dd1``: fresh processes of the two, one after the other
(A B A B ...), each timing a 1000-frame episode of the same action sequence, so that a
machine whose load drifts slows both alike. It prints the steps/s of each run and the
ratio new / old of each pair (wall clock and the process's CPU time), then their medians.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from current import record  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("multicam_sim", "multicam_policy", "multicam_metrics", "multicam_bringup")


def bench(algorithm: str, frames: int, seed: int) -> tuple[float, float]:
    """(steps/s by the wall clock, steps/s by this process's CPU time) of one episode."""
    from multicam_sim.env import MulticamEnv

    env = MulticamEnv(algorithm, seed=seed, frames=frames)
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 3, size=(frames - 1, 6))
    env.reset()
    env.step(np.ones(6, dtype=int))  # compile / load the numba kernels outside the timing
    env.reset()
    wall, cpu = time.perf_counter(), time.process_time()
    for action in actions:
        env.step(action)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return (frames - 1) / wall, (frames - 1) / cpu


def checkout_env(checkout: Path) -> dict[str, str]:
    """The environment of a process that imports the packages of ``checkout``."""
    core = checkout / "src" / "multicam_sim" / "multicam_sim"
    if not core.is_dir():
        raise SystemExit(f"--baseline {checkout}: no scene core at {core}")
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(str(checkout / "src" / package) for package in PACKAGES)
    return env


def run_worker(checkout: Path, algorithm: str, frames: int, seed: int) -> tuple[float, float]:
    """steps/s (wall, CPU) of one episode in a fresh process on ``checkout``'s core."""
    command = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        "--algorithm",
        algorithm,
        "--frames",
        str(frames),
        "--seed",
        str(seed),
    ]
    done = subprocess.run(
        command, env=checkout_env(checkout), capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        raise SystemExit(f"the run on {checkout} failed:\n{done.stderr[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if Path(result["core"]).resolve() != (checkout / "src" / "multicam_sim").resolve():
        raise SystemExit(f"the run meant for {checkout} imported {result['core']}")
    return result["wall"], result["cpu"]


def compare(baseline: Path, algorithm: str, frames: int, seed: int, pairs: int) -> None:
    from tqdm import tqdm

    print(f"baseline {baseline} vs this checkout {REPO}: {algorithm}, {frames} frames")
    rows = []
    for _ in tqdm(range(pairs), desc="pairs", unit="pair"):
        old = run_worker(baseline, algorithm, frames, seed)
        new = run_worker(REPO, algorithm, frames, seed)
        rows.append((*old, *new))
        tqdm.write(
            f"  old {old[0]:7.1f} steps/s (cpu {old[1]:7.1f})   new {new[0]:7.1f} (cpu"
            f" {new[1]:7.1f})   ratio {new[0] / old[0]:.2f} (cpu {new[1] / old[1]:.2f})"
        )
    table = np.array(rows)
    wall_ratio, cpu_ratio = table[:, 2] / table[:, 0], table[:, 3] / table[:, 1]
    print(
        f"median steps/s: old {np.median(table[:, 0]):.1f}, new {np.median(table[:, 2]):.1f};"
        f" ratio new/old: wall {np.median(wall_ratio):.2f}"
        f" (min {wall_ratio.min():.2f}, max {wall_ratio.max():.2f}),"
        f" cpu {np.median(cpu_ratio):.2f} (min {cpu_ratio.min():.2f}, max {cpu_ratio.max():.2f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--baseline", type=Path, help="a checkout to compare against (prints ratios)"
    )
    parser.add_argument("--algorithm", default="c3", help="with --baseline: the env's algorithm")
    parser.add_argument("--pairs", type=int, default=7, help="with --baseline: old/new pairs")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        import multicam_sim

        wall, cpu = bench(args.algorithm, args.frames, args.seed)
        core = str(Path(multicam_sim.__file__).resolve().parent.parent)
        print(json.dumps({"wall": wall, "cpu": cpu, "core": core}))
        return
    print(
        f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.processor() or '?'},"
        f" Python {platform.python_version()}, load average {os.getloadavg()[0]:.1f}"
    )
    if args.baseline is not None:
        compare(args.baseline.resolve(), args.algorithm, args.frames, args.seed, args.pairs)
        return
    for algorithm in ("c3", "jerk", "q3d"):
        rates = [bench(algorithm, args.frames, args.seed)[0] for _ in range(args.repeats)]
        best = max(rates)
        print(
            f"{algorithm:5s} env steps/s: best {best:7.1f}  median {np.median(rates):7.1f}"
            f"  -> {args.frames} frames in {args.frames / best:.2f} s"
        )
        record(
            f"env.steps_per_s.{algorithm}",
            f"env steps/s, one core ({algorithm}, {args.frames} frames, median of {args.repeats})",
            float(np.median(rates)),
            f"{np.median(rates):.0f} steps/s (best {best:.0f})",
            ">= 500",
        )
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {peak_mb:.0f} MB")
    record("env.peak_rss", "env peak RSS", peak_mb, f"{peak_mb:.0f} MB", "<= 500 MB")


if __name__ == "__main__":
    main()
