"""Pairing the messages of one frame by their sim-time stamp (no rclpy import).

A node that needs several topics of the same frame (the policy: image + poses; the
metrics node: cloud + poses; the sim: the three magnet positions) feeds each message to
:meth:`FrameAssembler.add` with the frame index decoded from its stamp; the assembler
hands back the frame's parts once all of them are in. Each topic is delivered in order,
so complete frames come out in order too. Frames older than the newest complete one are
dropped (and counted), which is what realtime wants and never happens in lockstep. A
reader outside the lockstep loop (the metrics node) can fall hundreds of frames behind on
one topic (its clouds) while the other (poses) comes on: it waits with ``max_pending=None``
instead of dropping the oldest frames.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable
from typing import Any


class FrameAssembler:
    """Collects named parts per frame index and releases complete frames.

    Args:
        parts: the names every frame needs (e.g. ``("image", "poses")``).
        max_pending: frames kept waiting at most; the oldest beyond that is dropped
            (None: no limit, nothing is dropped for waiting).
    """

    def __init__(self, parts: Iterable[Hashable], max_pending: int | None = 256) -> None:
        self.parts = frozenset(parts)
        if not self.parts:
            raise ValueError("a frame needs at least one part")
        self.max_pending = max_pending
        self._pending: dict[int, dict[Hashable, Any]] = {}
        self.latest: dict[Hashable, tuple[int, Any]] = {}
        self.last_complete = -1
        self.dropped_frames = 0
        self.stale_messages = 0

    def add(self, frame: int, part: Hashable, value: Any) -> dict[Hashable, Any] | None:
        """Store one part; return ``{part: value}`` if that completed ``frame``, else None."""
        if part not in self.parts:
            raise KeyError(f"unknown part {part!r}; expected one of {sorted(map(str, self.parts))}")
        previous = self.latest.get(part)
        if previous is None or frame >= previous[0]:
            self.latest[part] = (frame, value)
        if frame <= self.last_complete:
            self.stale_messages += 1
            return None
        slot = self._pending.setdefault(frame, {})
        slot[part] = value
        if len(slot) < len(self.parts):
            self._trim()
            return None
        del self._pending[frame]
        self.last_complete = frame
        for older in [f for f in self._pending if f < frame]:
            del self._pending[older]
            self.dropped_frames += 1
        return slot

    def missing(self, frame: int) -> set[Hashable]:
        """The parts of ``frame`` not yet received."""
        return set(self.parts) - set(self._pending.get(frame, {}))

    def latest_frame(self, part: Hashable) -> int:
        """Newest frame index received for ``part`` (-1 if none)."""
        return self.latest.get(part, (-1, None))[0]

    def _trim(self) -> None:
        if self.max_pending is None:
            return
        while len(self._pending) > self.max_pending:
            del self._pending[min(self._pending)]
            self.dropped_frames += 1
