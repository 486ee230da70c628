"""Benchmark of the ROS 2 graph: every node its own process, real DDS on localhost.

Prints, for a lockstep and a realtime run of the test sequence (issue 3 goals in brackets):

- lockstep frames per second through the whole graph (>= 100 fps),
- realtime missed ticks and late positions over the run (0),
- round trip sim publish -> all three magnet positions back, p50 / p99 (p99 <= 5 ms),
- peak resident memory of each node and of the whole graph (<= 2 GB).

    .venv/bin/python benchmarks/bench_graph.py [--frames 1000] [--algorithm random]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path

from multicam_bringup.graph import RunOptions, graph_nodes
from multicam_bringup.launcher import Launcher, lease_domain_id


def peak_rss_mb(pid: int) -> float | None:
    """The kernel's high-water mark of a process's resident memory (VmHWM), in MiB."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class PeakMemory(threading.Thread):
    """Samples VmHWM of every node process until stopped (the last sample is the peak)."""

    def __init__(self, launcher: Launcher, period_s: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.launcher = launcher
        self.period_s = period_s
        self.peaks: dict[str, float] = {}
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.is_set():
            for name, process in list(self.launcher.processes.items()):
                value = peak_rss_mb(process.pid)
                if value is not None:
                    self.peaks[name] = max(self.peaks.get(name, 0.0), value)
            self.stopped.wait(self.period_s)


def run(options: RunOptions) -> dict:
    """One graph run; returns the sim's statistics, peak memory and wall times."""
    with lease_domain_id() as domain_id:
        launcher = Launcher(graph_nodes(options), domain_id, options.log_dir)
        sampler = PeakMemory(launcher)
        started = time.monotonic()
        with launcher:
            sampler.start()
            launcher.wait_for_episode(timeout_s=600)
            sampler.stopped.set()
            sampler.join()
        total_s = time.monotonic() - started
    stats = json.loads(options.sim_stats_path.read_text())
    return {"stats": stats, "peak_rss_mb": sampler.peaks, "total_s": total_s}


def report(mode: str, result: dict) -> None:
    stats = result["stats"]
    frames = stats["frames"]
    print(f"\n== {mode}: {frames} frames, {stats['wall_time_s']:.2f} s of episode, "
          f"{result['total_s']:.2f} s with start-up and shutdown")  # fmt: skip
    if mode == "lockstep":
        print(f"lockstep throughput: {frames / stats['wall_time_s']:.1f} frames/s (goal >= 100)")
    else:
        late = stats["late_positions"]
        print(f"realtime missed ticks: {stats['missed_ticks']} (goal 0); late positions per "
              f"camera: {late}")  # fmt: skip
    trip = stats["round_trip_ms"]
    if trip.get("count"):
        print(f"round trip publish -> 3 positions: p50 {trip['p50']:.2f} ms, p99 "
              f"{trip['p99']:.2f} ms, max {trip['max']:.2f} ms over {trip['count']} frames "
              f"(goal p99 <= 5 ms)")  # fmt: skip
    peaks = result["peak_rss_mb"]
    for name, value in sorted(peaks.items()):
        print(f"  peak RSS {name:<16} {value:8.1f} MiB")
    print(f"  peak RSS whole graph     {sum(peaks.values()):8.1f} MiB (goal <= 2048)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--algorithm", default="random")
    parser.add_argument("--modes", default="lockstep,realtime")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as scratch:
        for mode in args.modes.split(","):
            options = RunOptions(Path(scratch) / mode, algorithm=args.algorithm, frames=args.frames,
                                 mode=mode)  # fmt: skip
            options.out_dir.mkdir(parents=True)
            report(mode, run(options))


if __name__ == "__main__":
    main()
