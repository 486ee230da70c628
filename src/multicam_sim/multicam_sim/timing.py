"""Latency statistics in constant memory, for runs of any length (no rclpy import)."""

from __future__ import annotations

import numpy as np


class LatencyHistogram:
    """Counts durations in fixed bins, so p50 / p99 of a run of any length take the same
    memory (a per-frame list grew without bound in a long realtime run).

    Args:
        bin_ms: bin width; percentiles are exact to half of it.
        max_ms: the last bin's upper edge; longer durations count in an overflow bin
            (their percentile reads as ``max_ms``; ``max`` is kept exactly).
    """

    def __init__(self, bin_ms: float = 0.02, max_ms: float = 500.0) -> None:
        if not 0.0 < bin_ms < max_ms:
            raise ValueError(f"need 0 < bin_ms < max_ms, got bin_ms={bin_ms}, max_ms={max_ms}")
        self.bin_ms = float(bin_ms)
        self.max_ms = float(max_ms)
        self.counts = np.zeros(int(np.ceil(max_ms / bin_ms)) + 1, dtype=np.int64)
        self.count = 0
        self.largest_ms = 0.0

    def add(self, seconds: float) -> None:
        """Count one duration (seconds)."""
        milliseconds = 1000.0 * float(seconds)
        index = min(max(int(milliseconds / self.bin_ms), 0), self.counts.size - 1)
        self.counts[index] += 1
        self.count += 1
        self.largest_ms = max(self.largest_ms, milliseconds)

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0-100) in ms: the centre of the bin it falls in."""
        if self.count == 0:
            raise ValueError("no duration was added")
        rank = max(1, int(np.ceil(q / 100.0 * self.count)))
        index = int(np.searchsorted(np.cumsum(self.counts), rank))
        if index == self.counts.size - 1:
            return self.max_ms
        return (index + 0.5) * self.bin_ms

    def summary(self) -> dict[str, float | int]:
        """``{"count", "p50", "p99", "max"}`` in ms (``{"count": 0}`` when empty)."""
        if self.count == 0:
            return {"count": 0}
        return {
            "count": self.count,
            "p50": self.percentile(50),
            "p99": self.percentile(99),
            "max": self.largest_ms,
        }


class RealtimeSchedule:
    """Realtime's frame slots: frame ``k`` is due ``k / fps`` after frame 0 went out.

    A tick the timer could not make (a callback overran, the wall clock a whole period
    ahead of the frame being stepped to) is a *missed tick*; :attr:`missed_ticks` is the
    most the run fell behind. The clock is the caller's (``now_s``: monotonic seconds).

    Args:
        fps: frames per second.
    """

    def __init__(self, fps: float) -> None:
        self.fps = fps
        self.started_at_s = 0.0
        self.missed_ticks = 0

    def start(self, now_s: float) -> None:
        """Frame 0 went out at ``now_s``."""
        self.started_at_s = now_s

    def tick(self, frame: int, now_s: float) -> int:
        """A tick stepping to ``frame`` at ``now_s``: the whole periods it is behind
        (counted into :attr:`missed_ticks`)."""
        behind = int((now_s - self.started_at_s) * self.fps) - frame
        self.missed_ticks = max(self.missed_ticks, behind)
        return behind
