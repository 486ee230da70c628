"""Env steps per second on one core (visibility + state + reward) and peak memory.

Goal (issue 2): >= 500 steps/s, i.e. a 1000-frame episode in <= 2 s, and <= 500 MB peak
RSS. Prints the figures; run with `.venv/bin/python benchmarks/bench_env.py`.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from multicam_sim.env import MulticamEnv  # noqa: E402


def bench(algorithm: str, frames: int, seed: int) -> float:
    env = MulticamEnv(algorithm, seed=seed, frames=frames)
    rng = np.random.default_rng(0)
    env.reset()
    env.step(np.ones(6, dtype=int))  # compile / load the numba kernels outside the timing
    env.reset()
    start = time.perf_counter()
    for _ in range(frames - 1):
        env.step(rng.integers(0, 3, size=6))
    return (frames - 1) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, {platform.python_version()}")
    for algorithm in ("c3", "jerk", "q3d"):
        rates = [bench(algorithm, args.frames, args.seed) for _ in range(args.repeats)]
        best = max(rates)
        print(
            f"{algorithm:5s} env steps/s: best {best:7.1f}  median {np.median(rates):7.1f}"
            f"  -> {args.frames} frames in {args.frames / best:.2f} s"
        )
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS: {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
