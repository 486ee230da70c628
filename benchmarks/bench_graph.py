"""Benchmark of the ROS 2 graph against its own core, in one run (docs/performance.md).

Every node is its own process on real DDS (localhost). Printed, side by side:

- the in-process episode's frames/s (the core: ``run_episode``, same algorithm and frames)
  and the lockstep graph's, with their ratio (goal >= 0.6);
- each node's CPU ms per frame while frames flow (start-up excluded), and the sum;
- realtime delivery: clouds recorded, commands recorded per camera, missed ticks, gaps
  between recorded clouds p50 / p99 (goal: within 10 % of 1 / fps, <= 45 ms), round trip
  sim publish -> three positions back p50 / p99 (goal <= 15 ms);
- start-up: seconds from starting the launcher to frame 0 (goal <= 5 s);
- with ``--soak-frames N`` (e.g. 18000, 10 min): a long realtime run, its delivery, and
  each node's resident memory early in the run and at its end.

    .venv/bin/python benchmarks/bench_graph.py [--frames 1000] [--algorithm random]
        [--modes lockstep,realtime] [--soak-frames 18000]

Machines differ several-fold: read the ratios, and keep every figure with its machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from current import record

from multicam_bringup.graph import RunOptions, graph_nodes
from multicam_bringup.launcher import Launcher, lease_domain_id
from multicam_common import topics
from multicam_metrics.bags import BagReader


def proc_status_mb(pid: int, key: str) -> float | None:
    """A memory line of /proc/PID/status (``VmHWM``: peak, ``VmRSS``: now), in MiB."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time a process has used so far (/proc/PID/stat), in seconds."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class ProcessSampler(threading.Thread):
    """Samples every node process's CPU time and memory (wall-clock stamped) until stopped."""

    def __init__(self, launcher: Launcher, period_s: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.launcher = launcher
        self.period_s = period_s
        self.samples: dict[str, list[tuple[float, float, float]]] = {}  # (unix s, cpu s, rss)
        self.peaks: dict[str, float] = {}
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.is_set():
            now = time.time()
            for name, process in list(self.launcher.processes.items()):
                cpu, rss = cpu_seconds(process.pid), proc_status_mb(process.pid, "VmRSS")
                peak = proc_status_mb(process.pid, "VmHWM")
                if cpu is not None and rss is not None:
                    self.samples.setdefault(name, []).append((now, cpu, rss))
                if peak is not None:
                    self.peaks[name] = max(self.peaks.get(name, 0.0), peak)
            self.stopped.wait(self.period_s)

    def cpu_between(self, name: str, start_s: float, end_s: float) -> float:
        """CPU seconds ``name`` used between two wall-clock times (interpolated samples)."""
        times, cpu, _ = np.array(self.samples[name]).T
        return float(np.interp(end_s, times, cpu) - np.interp(start_s, times, cpu))

    def rss_at(self, name: str, at_s: float) -> float:
        """Resident memory (MiB) of ``name`` at a wall-clock time (the nearest sample)."""
        times, _, rss = np.array(self.samples[name]).T
        return float(rss[np.argmin(np.abs(times - at_s))])


def graph_run(options: RunOptions) -> dict:
    """One graph run: the sim's statistics, the process samples and the start-up time."""
    with lease_domain_id() as domain_id:
        launcher = Launcher(graph_nodes(options), domain_id, options.log_dir)
        sampler = ProcessSampler(launcher)
        launched = time.time()
        with launcher:
            sampler.start()
            launcher.wait_for_episode(timeout_s=120 + 0.2 * options.frames)
            sampler.stopped.set()
            sampler.join()
    stats = json.loads(options.sim_stats_path.read_text())
    return {"stats": stats, "sampler": sampler, "startup_s": stats["started_at_unix_s"] - launched}


def in_process_fps(algorithm: str, frames: int) -> float:
    """Frames/s of the in-process episode (the core the graph wraps)."""
    from multicam_policy.algorithms import make_policy
    from multicam_sim.episode import run_episode

    policy = make_policy(algorithm, 1000)
    run_episode(policy, 1000, 5)  # compile and warm up outside the timing
    started = time.perf_counter()
    run_episode(policy, 1000, frames)
    return frames / (time.perf_counter() - started)


def report_cpu(result: dict, frames: int) -> None:
    stats, sampler = result["stats"], result["sampler"]
    start, end = stats["started_at_unix_s"], stats["finished_at_unix_s"]
    total = 0.0
    for name in sorted(sampler.samples):
        milliseconds = 1000.0 * sampler.cpu_between(name, start, end) / frames
        total += milliseconds
        print(f"  CPU {name:<18} {milliseconds:7.2f} ms per frame")
    print(f"  CPU whole graph        {total:7.2f} ms per frame (frames flowing; start-up excluded)")


def recorded_messages(bag_dir: Path, topic: str):
    """The MCAP records of one topic, undecoded (receive times of an 18 000-frame bag in
    seconds, where decoding every cloud would take minutes)."""
    from mcap.reader import make_reader

    for path in sorted(bag_dir.glob("*.mcap")):
        with open(path, "rb") as stream:
            for _, _, message in make_reader(stream).iter_messages(topics=[topic]):
                yield message


def report_delivery(options: RunOptions, result: dict) -> None:
    stats = result["stats"]
    frames = stats["frames"]
    with BagReader(options.bag_dir) as bag:
        counts = {name: info.message_count for name, info in bag.topics.items()}
    cloud_times = np.array(
        [message.log_time for message in recorded_messages(options.bag_dir, topics.TISSUE_POINTS)],
        dtype=np.int64,
    )
    clouds = counts.get(topics.TISSUE_POINTS, 0)
    print(
        f"  clouds recorded: {clouds} / {frames} ({100.0 * clouds / frames:.2f} %; goal >= 99.5 %)"
    )
    commands = {i: counts.get(topics.camera_cmd(i), 0) for i in topics.CAMERA_IDS}
    print(
        "  commands recorded per camera: "
        + ", ".join(f"camera {i}: {n} ({100.0 * n / frames:.1f} %)" for i, n in commands.items())
        + " (goal >= 99 %)"
    )
    print(
        f"  missed ticks: {stats['missed_ticks']} (goal 0); late positions per camera: "
        f"{stats['late_positions']}"
    )
    if cloud_times.size > 2:
        gaps_ms = np.diff(np.sort(cloud_times)) / 1e6
        p50, p99 = np.percentile(gaps_ms, [50, 99])
        print(
            f"  cloud gaps at the recorder: p50 {p50:.2f} ms, p99 {p99:.2f} ms, max "
            f"{gaps_ms.max():.2f} ms (goal p50 within 10 % of 33.3, p99 <= 45)"
        )


def report_round_trip(result: dict, goal: str) -> None:
    trip = result["stats"]["round_trip_ms"]
    if trip.get("count"):
        print(
            f"  round trip publish -> 3 positions: p50 {trip['p50']:.2f} ms, p99 "
            f"{trip['p99']:.2f} ms, max {trip['max']:.2f} ms over {trip['count']} frames "
            f"({goal})"
        )


def report_memory(result: dict) -> None:
    stats, sampler = result["stats"], result["sampler"]
    start, end = stats["started_at_unix_s"], stats["finished_at_unix_s"]
    early = start + 0.1 * (end - start)  # past the first frames' allocations
    first_total = last_total = 0.0
    for name in sorted(sampler.samples):
        first, last = sampler.rss_at(name, early), sampler.rss_at(name, end)
        first_total, last_total = first_total + first, last_total + last
        print(
            f"  RSS {name:<18} {first:7.1f} MiB at 10 % of the run -> {last:7.1f} MiB at its "
            f"end ({100.0 * (last / first - 1.0):+.1f} %)"
        )
    print(
        f"  RSS whole graph        {first_total:7.1f} MiB -> {last_total:7.1f} MiB "
        f"({100.0 * (last_total / first_total - 1.0):+.1f} %; goal <= +5 %)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--algorithm", default="random")
    parser.add_argument("--modes", default="lockstep,realtime")
    parser.add_argument(
        "--compose",
        default="no",
        choices=("no", "yes", "both"),
        help="sim, drivers, policy in one process (both: side by side)",
    )
    parser.add_argument(
        "--soak-frames",
        type=int,
        default=0,
        help="also a realtime run this long (18000: 10 min); 0: none",
    )
    args = parser.parse_args()
    executor = os.environ.get("MULTICAM_EXECUTOR", "events")
    load = os.getloadavg()[0]
    print(
        f"machine: {platform.machine()} {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, executor {executor}, load {load:.2f}"
    )
    core_fps = in_process_fps(args.algorithm, args.frames)
    print(
        f"\n== in-process episode ({args.algorithm}, {args.frames} frames): {core_fps:.1f} frames/s"
    )
    record(
        "core.episode_fps",
        f"in-process episode ({args.algorithm}, {args.frames} frames)",
        core_fps,
        f"{core_fps:.0f} frames/s",
    )
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as scratch:
        composes = {"no": [False], "yes": [True], "both": [False, True]}[args.compose]
        runs = [(mode, args.frames, c) for mode in args.modes.split(",") if mode for c in composes]
        if args.soak_frames:
            runs += [("realtime", args.soak_frames, c) for c in composes]
        for mode, frames, compose in runs:
            label = f"{mode}-{frames}" + ("-composed" if compose else "")
            options = RunOptions(
                Path(scratch) / label,
                algorithm=args.algorithm,
                frames=frames,
                mode=mode,
                compose=compose,
            )
            options.out_dir.mkdir(parents=True)
            result = graph_run(options)
            stats = result["stats"]
            layout = "sim + drivers + policy in one process" if compose else "a process per node"
            kind = "composed" if compose else "processes"
            print(
                f"\n== {mode} graph ({layout}), {frames} frames: {stats['wall_time_s']:.2f} s "
                f"of episode, frame 0 {result['startup_s']:.2f} s after launch"
            )
            if mode == "lockstep":
                fps = frames / stats["wall_time_s"]
                print(
                    f"  lockstep throughput: {fps:.1f} frames/s = {fps / core_fps:.2f}x the "
                    f"in-process episode (the goal is against the messaging floor: >= 0.5x it)"
                )
                record(
                    f"graph.lockstep_fps.{kind}",
                    f"lockstep graph ({layout}), {frames} frames",
                    fps,
                    f"{fps:.1f} frames/s = {fps / core_fps:.2f}x the in-process episode",
                )
                report_round_trip(result, "the lockstep frame time's floor")
            else:
                report_delivery(options, result)
                record(
                    f"graph.realtime.{kind}.{frames}",
                    f"realtime 30 Hz graph ({layout}), {frames} frames: missed ticks, "
                    "round trip p99",
                    stats["missed_ticks"],
                    f"{stats['missed_ticks']} missed, round trip p99 "
                    f"{stats['round_trip_ms'].get('p99', float('nan')):.1f} ms",
                    "0 missed, p99 <= 15 ms",
                )
                report_round_trip(result, "goal p99 <= 15 ms")
            report_cpu(result, frames)
            if frames > args.frames:
                report_memory(result)
            peaks = result["sampler"].peaks
            print(f"  peak RSS whole graph   {sum(peaks.values()):7.1f} MiB (goal <= 2048)")
            record(
                f"graph.{mode}.{kind}.{frames}.startup",
                f"{mode} graph ({layout}): first frame after launch; peak RSS",
                result["startup_s"],
                f"{result['startup_s']:.2f} s; {sum(peaks.values()):.0f} MiB",
                "<= 5 s; <= 2048 MiB",
            )


if __name__ == "__main__":
    main()
