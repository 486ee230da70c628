"""Cost of the paper's metrics: online per frame (goal <= 1 ms) and offline per run.

Run: ``.venv/bin/python benchmarks/bench_metrics.py [--frames 1000]``. Prints figures;
asserts nothing (tests never assert on wall time).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from current import record

from multicam_common.names import REWARD_TERMS
from multicam_common.record import RunRecord
from multicam_common.units import DEFAULT_FPS, MM_PER_M
from multicam_metrics.online import OnlineMetrics
from multicam_metrics.summary import run_series, summarise

START_MM = np.array([[0.0, 15.0], [-13.0, -7.5], [13.0, -7.5]])


def random_run(frames: int, seed: int = 0) -> RunRecord:
    """A 1000-frame-like run: random views, tool weights and +-1 mm camera steps."""
    rng = np.random.default_rng(seed)
    steps_mm = rng.integers(-1, 2, (frames, 3, 2)).astype(float)
    steps_mm[0] = 0.0
    return RunRecord(
        algorithm="random",
        seed=seed,
        n_views=rng.integers(0, 4, (frames, 120, 160), dtype=np.uint8),
        tool_weight=rng.integers(0, 256, (frames, 120, 160), dtype=np.uint8),
        camera_wall_mm=START_MM + np.cumsum(steps_mm, axis=0),
        dt_s=1.0 / DEFAULT_FPS,
        actions=np.zeros((frames, 6)),
        reward=np.zeros((frames, len(REWARD_TERMS))),
        tool_tip_mm=np.zeros((frames, 3)),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=1000, help="frames per run")
    parser.add_argument("--repeats", type=int, default=3, help="offline repetitions")
    args = parser.parse_args()
    run = random_run(args.frames)

    online = OnlineMetrics()
    costs_s = np.empty(args.frames)
    for frame in range(args.frames):
        positions_m = run.camera_wall_mm[frame] / MM_PER_M
        start = time.perf_counter()
        online.update(run.n_views[frame], run.tool_weight[frame], positions_m)
        costs_s[frame] = time.perf_counter() - start
    full = costs_s[60:]  # frames with every window full (M_S from frame 60)
    print(
        f"online OnlineMetrics.update, 12 metrics x 3 cameras, {args.frames} frames: "
        f"median {np.median(full) * 1e3:.3f} ms, p99 {np.percentile(full, 99) * 1e3:.3f} ms, "
        f"max {full.max() * 1e3:.3f} ms per frame (goal <= 1 ms)"
    )
    record(
        "metrics.online_p99_ms",
        "online metrics, all 12 per frame, 3 cameras",
        float(np.percentile(full, 99) * 1e3),
        f"median {np.median(full) * 1e3:.2f} ms, p99 {np.percentile(full, 99) * 1e3:.2f} ms",
        "<= 1 ms",
    )

    timings = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        run_series(run)
        timings.append(time.perf_counter() - start)
    print(f"offline run_series, {args.frames}-frame run: best {min(timings):.3f} s")
    start = time.perf_counter()
    summarise(run)
    print(f"offline summarise (series + means + comfort): {time.perf_counter() - start:.3f} s")


if __name__ == "__main__":
    main()
