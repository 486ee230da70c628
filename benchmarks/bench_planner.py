"""The planner's per-frame plan time: in-process and in the realtime policy node.

Goal (issue "Cameras that settle"): p99 <= 25 ms per frame in the realtime policy node on
the 2-core machine (the 30 Hz budget is 33.3 ms a frame). Prints, for the default
planner on sequence ``--seed`` (default 2003, a training sequence):

- in-process: the time of each ``ScenePlanner.act`` over a whole episode (p50, p99, max)
  and the time of the frames on which it planned;
- the realtime graph (``multicam run --mode realtime --algorithm planner``): the policy
  node's own p50 / p99 per act, from its closing line in ``logs/policy_node.log``, and the
  run's missed ticks.

Run with ``.venv/bin/python benchmarks/bench_planner.py [--frames 1000] [--no-graph]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from current import record  # noqa: E402


def in_process(seed: int, frames: int) -> None:
    from multicam_policy.algorithms import make_policy
    from multicam_sim.config import SceneConfig
    from multicam_sim.simulation import Simulation

    config = SceneConfig()
    planner = make_policy("planner", seed, config=config)
    simulation = Simulation(config, seed)
    frame = simulation.reset()
    planner.act(simulation.observation("scene", frame))  # kernels loaded before timing
    planner.reset()
    frame = simulation.reset()
    times, planned = [], []
    for _ in range(frames - 1):
        observation = simulation.observation("scene", frame)
        plans = planner.plans
        started = time.perf_counter()
        action = planner.act(observation)
        times.append(time.perf_counter() - started)
        planned.append(planner.plans > plans)
        frame = simulation.step(action)
    ms = 1000.0 * np.array(times)
    plan_ms = ms[np.array(planned)]
    print(
        f"in-process, {frames} frames of seed {seed}: act p50 {np.percentile(ms, 50):.2f} ms, "
        f"p99 {np.percentile(ms, 99):.2f} ms, max {ms.max():.2f} ms; {len(plan_ms)} plans: "
        f"p50 {np.percentile(plan_ms, 50):.2f} ms, p99 {np.percentile(plan_ms, 99):.2f} ms"
    )
    record(
        "planner.plan_p99_ms",
        f"planner, in-process, seed {seed}: a plan's time",
        float(np.percentile(plan_ms, 99)),
        f"p50 {np.percentile(plan_ms, 50):.1f} ms, p99 {np.percentile(plan_ms, 99):.1f} ms",
        "p99 <= 25 ms",
    )


def graph(seed: int, frames: int) -> None:
    from multicam_bringup import cli

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "run"
        status = cli.main(
            [
                "run",
                "--algorithm",
                "planner",
                "--mode",
                "realtime",
                "--seed",
                str(seed),
                "--frames",
                str(frames),
                "--out",
                str(out),
            ]
        )
        log = (out / "logs" / "policy_node.log").read_text()
        closing = re.search(r"policy_node: acted on .*", log)
        sim_log = (out / "logs" / "sim_node.log").read_text()
        missed = re.findall(r"missed[^\n]*", sim_log)
        print(
            f"realtime graph (exit {status}): {closing.group(0) if closing else 'no closing line'}"
        )
        if missed:
            print(f"  sim: {missed[-1]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=2003)
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--no-graph", action="store_true", help="in-process only")
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    )
    in_process(args.seed, args.frames)
    if not args.no_graph:
        graph(args.seed, args.frames)


if __name__ == "__main__":
    main()
