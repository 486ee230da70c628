"""The metrics node's episode: frames decoded and checked, paired, measured, summarised.

:func:`decode_part` turns a tissue/points or cameras/poses message into what the metrics
need (a bad message raises, the node counts it); a :class:`MetricsEpisode` pairs the two
by frame, streams :class:`~multicam_metrics.online.OnlineMetrics` and summarises the run
(:class:`~multicam_metrics.summary.SeriesRecorder`: the in-process episode's numbers).
"""

from __future__ import annotations

import json
from typing import Any

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.input_guard import check_finite, check_frame_id
from multicam_common.sync import FrameAssembler
from multicam_common.units import MM_PER_M
from multicam_metrics.config import MetricsConfig
from multicam_metrics.online import OnlineMetrics
from multicam_metrics.summary import SeriesRecorder

FRAME_TOPICS = (topics.TISSUE_POINTS, topics.CAMERA_POSES)
REALTIME_PENDING = 256  # realtime keeps the newest frames waiting at most


def decode_part(topic: str, message: Any, fps: float) -> tuple[int, Any]:
    """``(frame, value)``: ``(n_views, tool_weight)`` of tissue/points, the (3, 2) wall
    positions in mm of cameras/poses.

    Raises:
        BadInput, ConversionError, ValueError: a message the metrics cannot use.
    """
    check_frame_id(message, topics.WORLD_FRAME)
    if topic == topics.TISSUE_POINTS:
        cloud = convert.cloud_from_message(message)
        check_finite([cloud["n_views"], cloud["tool_weight"]], "cloud n_views, tool_weight")
        value = convert.cloud_channels(cloud)[:2]
    else:
        value = check_finite(
            convert.wall_mm_from_poses(convert.positions_from_poses(message)), "camera wall"
        )
        if value.shape != (3, 2):
            raise ValueError(f"cameras/poses must hold 3 poses, got {len(value)}")
    return convert.frame_from_stamp(message.header.stamp, fps), value


class MetricsEpisode:
    """One episode of ``frames`` frames (0: until stopped).

    Args:
        config: the metrics' settings.
        frames: frames in the episode.
        lockstep: every frame comes, however far the clouds lag the poses (nothing is
            dropped for waiting); else the newest :data:`REALTIME_PENDING` wait at most.
    """

    def __init__(self, config: MetricsConfig, frames: int, lockstep: bool) -> None:
        self.frames = frames
        self.online = OnlineMetrics(config)
        pending = None if lockstep else REALTIME_PENDING
        self.pairs = FrameAssembler(FRAME_TOPICS, max_pending=pending)
        self.series = SeriesRecorder(config)  # per-frame values only: flat memory

    @property
    def received(self) -> int:
        """Frames measured so far."""
        return self.series.frames

    def add(
        self, frame: int, topic: str, value: Any, measure: bool = True
    ) -> dict[str, float] | None:
        """One part of ``frame``; the frame's metrics once both parts are in (None before,
        for a frame past the episode, and without ``measure``: the episode is summarised)."""
        parts = self.pairs.add(frame, topic, value)
        if parts is None or 0 < self.frames <= frame or not measure:
            return None
        (n_views, tool_weight), wall_mm = parts[topics.TISSUE_POINTS], parts[topics.CAMERA_POSES]
        values = self.online.update(n_views, tool_weight, wall_mm / MM_PER_M)
        self.series.add(values, wall_mm)
        return values

    def summary(self) -> tuple[dict[str, Any], str]:
        """The run summary (JSON) and its one log line."""
        count = self.received
        summary = {"frames_received": count, "frames_missing": max(self.frames - count, 0)}
        if count:
            summary.update(self.series.summarise())
        line = (
            f"summary of {count}/{self.frames} frames ({self.pairs.dropped_frames} dropped, "
            f"{self.pairs.stale_messages} stale): {json.dumps(summary.get('visual'))}"
        )
        return summary, line

    def diagnostics(self) -> dict[str, Any]:
        """The frame counts the node reports on /diagnostics."""
        return {
            "frames_received": self.received,
            "frames_expected": self.frames,
            "frames_dropped": self.pairs.dropped_frames,
            "stale_messages": self.pairs.stale_messages,
        }
