"""A3C + ICM training throughput with 1 and 2 workers, and peak memory of the process tree.

Goals (issue 5): 2 workers >= 1.7x the frames/s of one, <= 4 GB peak RSS for 2 workers,
and each shipped policy trained in <= 40 min on 2 cores. Prints the figures and asserts
nothing. Run: ``.venv/bin/python benchmarks/bench_train.py [--algorithm c3] [--frames 4000]``.
Frames/s is the steady rate between the first and last log rows (worker start-up and
numba compilation excluded); the inference cost of one policy step is printed too.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import threading
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import psutil  # noqa: E402
import torch  # noqa: E402
from current import record  # noqa: E402

from multicam_policy.config import default_config  # noqa: E402
from multicam_policy.icm import CuriosityAgent  # noqa: E402
from multicam_policy.models import observation_layout  # noqa: E402
from multicam_policy.train import train  # noqa: E402


class PeakMemory:
    """Samples the summed RSS of this process and its children in a thread."""

    def __init__(self, interval_s: float = 0.2) -> None:
        self.interval_s = interval_s
        self.peak_bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        me = psutil.Process()
        while not self._stop.is_set():
            total = 0
            for process in [me, *me.children(recursive=True)]:
                try:
                    total += process.memory_info().rss
                except psutil.NoSuchProcess:
                    pass
            self.peak_bytes = max(self.peak_bytes, total)
            time.sleep(self.interval_s)

    def __enter__(self) -> PeakMemory:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def steady_rate(rows: list[dict[str, float]]) -> float:
    """Frames per second between the first and last log rows."""
    first, last = rows[0], rows[-1]
    return (last["frames"] - first["frames"]) / max(last["elapsed_s"] - first["elapsed_s"], 1e-9)


def bench_training(algorithm: str, workers: int, frames: int) -> tuple[float, float, float]:
    """(steady frames/s, wall s, peak GB) of one short training run."""
    config = default_config(algorithm).replace(
        log_every_frames=max(frames // 8, 100), checkpoint_every_frames=10 * frames
    )
    with tempfile.TemporaryDirectory() as out, PeakMemory() as memory:
        start = time.perf_counter()
        result = train(
            algorithm,
            workers=workers,
            frames=frames,
            seed=0,
            out_dir=out,
            config=config,
            progress=False,
        )
        wall = time.perf_counter() - start
    return steady_rate(result.rows), wall, memory.peak_bytes / 1e9


def bench_inference(algorithm: str, steps: int = 300) -> float:
    """Milliseconds per policy forward pass + sample on one thread."""
    torch.set_num_threads(1)
    layout = observation_layout(algorithm)
    policy = CuriosityAgent(layout, default_config(algorithm)).policy.eval()
    if layout.is_image:
        main = torch.randint(0, 256, (1, len(layout.image_channels), 120, 160), dtype=torch.uint8)
    else:
        main = torch.rand(1, layout.keypoints)
    motion = torch.zeros(1, 36) if layout.motion_shape else None
    with torch.no_grad():
        for _ in range(20):
            policy(main, motion)
        start = time.perf_counter()
        for _ in range(steps):
            logits, _, _ = policy(main, motion)
            torch.multinomial(torch.softmax(logits[0], -1), 1)
    return (time.perf_counter() - start) / steps * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algorithm", default="c3")
    parser.add_argument("--frames", type=int, default=4000)
    args = parser.parse_args()
    print(f"machine: {platform.platform()}, {psutil.cpu_count()} cores; torch {torch.__version__}")
    for algorithm in ("q3d", "c3", "jerk"):
        milliseconds = bench_inference(algorithm)
        print(f"inference {algorithm}: {milliseconds:.2f} ms / frame (1 thread)")
        record(
            f"policy.inference_ms.{algorithm}",
            f"policy inference per decision, one thread ({algorithm})",
            milliseconds,
            f"{milliseconds:.2f} ms",
            "<= 5 ms",
        )
    rates = {}
    for workers in (1, 2):
        rate, wall, peak = bench_training(args.algorithm, workers, args.frames)
        rates[workers] = rate
        record(
            f"train.fps.{workers}",
            f"training {args.algorithm}, {workers} worker(s), {args.frames} frames: frames/s, "
            "peak RSS",
            rate,
            f"{rate:.0f} frames/s, {peak:.2f} GB",
            "<= 4 GB",
        )
        print(
            f"train {args.algorithm}, {workers} worker(s): {rate:.0f} frames/s steady, "
            f"{args.frames} frames in {wall:.1f} s, peak RSS {peak:.2f} GB"
        )
    print(f"speed-up 2 workers / 1 worker: {rates[2] / rates[1]:.2f}x (goal >= 1.7x)")
    record(
        "train.speedup",
        "training speed-up, 2 workers / 1 worker",
        rates[2] / rates[1],
        f"{rates[2] / rates[1]:.2f}x",
        ">= 1.7x",
    )
    print(f"40 min at 2 workers: {rates[2] * 2400 / 1e6:.2f} M frames")


if __name__ == "__main__":
    main()
