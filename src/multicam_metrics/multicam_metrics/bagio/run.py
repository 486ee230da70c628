"""Assembling a run from its bag: the per-frame arrays of a
:class:`~multicam_common.record.RunRecord` (docs/recording.md).

Frames are indexed by header stamp (frame = stamp x fps); messages are decoded by
:mod:`multicam_common.messages`, the same readers the nodes use. A message that does not
conform (undecodable, malformed, in another frame_id, non-finite, of another shape, or a
second one for a frame: a foreign publisher on a graph topic) is skipped and counted by
topic and reason (``RunRecord.rejected``, and a warning), never raised. No rclpy import.
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from multicam_common import messages, topics
from multicam_common.names import REWARD_TERMS
from multicam_common.record import RunRecord
from multicam_common.units import DEFAULT_FPS, MM_PER_M, NANOSECONDS_PER_SECOND, quantise_mm
from multicam_metrics.bags.errors import BagCorruptError, BagMissingTopicError
from multicam_metrics.bags.reader import BagReader

REQUIRED_TOPICS = (topics.TISSUE_POINTS, topics.CAMERA_POSES)


def read_run(bag_dir: Path | str) -> RunRecord:
    """Read a run's per-frame arrays from a bag (closed, or partial after a crash).

    Frames are indexed by header stamp (frame = stamp * fps). T is the number of leading
    frames for which the tissue cloud and the camera poses are both present; anything
    missing after that is reported in ``warnings``. Messages that do not conform are
    skipped and counted in ``rejected`` (module docstring).

    Raises:
        BagNotFoundError, BagCorruptError: see :class:`BagReader`.
        BagMissingTopicError: the tissue cloud or camera poses are not in the bag.
    """
    with BagReader(bag_dir) as bag:
        return record_of(bag)


def record_of(bag: BagReader, progress: Callable[[int], Any] | None = None) -> RunRecord:
    """:func:`read_run` of a bag already open.

    Args:
        progress: ``progress(total)`` -> a tqdm-like bar (``update``, ``close``) over the
            messages read.

    Raises:
        BagCorruptError, BagMissingTopicError: see :func:`read_run`.
    """
    missing = [name for name in REQUIRED_TOPICS if bag.topics.get(name, None) is None]
    if missing:
        raise BagMissingTopicError(
            bag.path, f"no {', '.join(missing)} (topics: {sorted(bag.topics)})"
        )
    info, warnings = episode_info(bag)
    fps = float(info.get("fps") or info.get("config", {}).get("fps") or DEFAULT_FPS)
    frames = _FrameTables(fps, _grid_shape(info))
    wanted = [name for name in _RUN_TOPICS if name in bag.topics]
    bar = progress(sum(bag.topics[name].message_count for name in wanted)) if progress else None
    try:
        for topic, type_name, timestamp, raw in bag.raw_messages(wanted):
            if bar is not None:
                bar.update(1)
            try:
                message = bag.decode(topic, type_name, timestamp, raw).message
            except BagCorruptError as error:
                frames.reject(topic, "undecodable", error.problem)
                continue
            frames.add(topic, message)
    finally:
        if bar is not None:
            bar.close()
    if info and topics.HEALTH not in bag.topics:
        warnings.append(f"no {topics.HEALTH} in the bag: held frames were not recorded")
    record = frames.build(bag.path, info, fps, bag.complete, [*bag.warnings, *warnings])
    record.topics = dict(bag.topics)
    return record


def _grid_shape(info: Mapping[str, Any]) -> tuple[int, int] | None:
    config = info.get("config") or {}
    rows, cols = config.get("grid_rows"), config.get("grid_cols")
    return (int(rows), int(cols)) if isinstance(rows, int) and isinstance(cols, int) else None


_CMD_TOPICS = {topics.camera_cmd(i): i for i in topics.CAMERA_IDS}
_RUN_TOPICS = (
    topics.TISSUE_POINTS,
    topics.CAMERA_POSES,
    topics.TOOL_POSE,
    topics.REWARD,
    topics.METRICS,
    topics.HEALTH,
    topics.DIAGNOSTICS,
    *_CMD_TOPICS,
)
REJECTED_PREFIX = "input_rejected_"  # multicam_common.ros.input_guard.InputGuard's keys
# The frame_id each run topic's messages carry (the rest have none to check).
_FRAME_IDS = {
    **dict.fromkeys(
        (topics.TISSUE_POINTS, topics.CAMERA_POSES, topics.TOOL_POSE, topics.REWARD, topics.HEALTH),
        topics.WORLD_FRAME,
    ),
    **dict.fromkeys(_CMD_TOPICS, topics.WALL_FRAME),
}
# What a message that does not conform raises while it is read (ConversionError is a
# ValueError); the reason it is counted under.
_REJECTED_ERRORS = (ValueError, KeyError, IndexError, TypeError, AttributeError)


def episode_info(bag: BagReader) -> tuple[dict[str, Any], list[str]]:
    """The bag's ``/multicam/episode/info`` JSON ({} and a warning if absent).

    Raises:
        BagCorruptError: the message is not a JSON object.
    """
    if topics.EPISODE_INFO not in bag.topics:
        return {}, [f"no {topics.EPISODE_INFO} in the bag: algorithm and seed unknown"]
    for item in bag.messages([topics.EPISODE_INFO]):
        try:
            info = json.loads(item.message.data)
        except json.JSONDecodeError as error:
            raise BagCorruptError(
                bag.path, f"{topics.EPISODE_INFO} is not JSON: {error}"
            ) from error
        if not isinstance(info, dict):
            raise BagCorruptError(bag.path, f"{topics.EPISODE_INFO} is not a JSON object")
        return info, []
    return {}, [f"{topics.EPISODE_INFO} holds no message: algorithm and seed unknown"]


def header_stamp_ns(topic: str, raw: bytes) -> int:
    """The header stamp (ns) of a serialised message that starts with a std_msgs/Header.

    Read from the CDR bytes (4 bytes encapsulation, then int32 sec, uint32 nanosec), so
    a 460 kB cloud need not be decoded to learn its frame.

    Raises:
        ValueError: too short, or not CDR (the message names the topic).
    """
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        raise ValueError(f"{topic}: not a CDR message with a header ({len(raw)} bytes)")
    sec, nanosec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
    return sec * NANOSECONDS_PER_SECOND + nanosec


class _FrameTables:
    """Per-topic frame -> value tables, assembled into a :class:`RunRecord`."""

    def __init__(self, fps: float, grid_shape: tuple[int, int] | None = None) -> None:
        self.fps = fps
        self.grid_shape = grid_shape  # the clouds' (rows, cols); None: the first cloud's
        self.health: dict[int, dict[str, float]] = {}
        self.commanded: set[tuple[str, int]] = set()  # (cmd topic, frame) taken
        self.node_rejected: dict[str, dict[str, int]] = {}  # node -> key -> last count
        self.rejected: Counter = Counter()  # (topic, reason) -> messages skipped
        self.rejected_examples: dict[tuple[str, str], str] = {}
        self.n_views: dict[int, np.ndarray] = {}
        self.tool_weight: dict[int, np.ndarray] = {}
        self.wall_mm: dict[int, np.ndarray] = {}
        self.tool_tip_mm: dict[int, np.ndarray] = {}
        self.reward: dict[int, np.ndarray] = {}
        self.metrics: dict[int, dict[str, float]] = {}
        self.actions: dict[int, np.ndarray] = {}
        self.problems: list[str] = []

    def reject(self, topic: str, reason: str, detail: str) -> None:
        """Skip one message of ``topic`` that does not conform (counted by reason)."""
        self.rejected[(topic, reason)] += 1
        self.rejected_examples.setdefault((topic, reason), detail)

    def add(self, topic: str, message: Any) -> None:
        """Take one decoded message into its frame's table, or skip it (:meth:`reject`)."""
        try:
            if topic == topics.DIAGNOSTICS:
                self._take_rejections(message)
                return
            frame_id = _FRAME_IDS.get(topic)
            if frame_id is not None and message.header.frame_id != frame_id:
                self.reject(topic, "frame_id", f"frame_id {message.header.frame_id!r}")
                return
            frame = messages.frame_from_stamp(message.header.stamp, self.fps)
            reason = self._take(topic, frame, message)
        except messages.ConversionError as error:
            reason = f"malformed: {error}"
        except _REJECTED_ERRORS as error:
            reason = f"malformed: {type(error).__name__}: {error}"
        if reason is not None:
            kind, _, detail = reason.partition(": ")
            self.reject(topic, kind, detail or reason)

    def _take(self, topic: str, frame: int, message: Any) -> str | None:
        """Store the message of ``frame``; the reason it was not taken, or None."""
        table = self._table(topic)
        if (frame in table) if table is not None else (topic, frame) in self.commanded:
            return f"duplicate: a second message for frame {frame}"
        if topic == topics.TISSUE_POINTS:
            n_views, tool_weight, _ = messages.cloud_channels(messages.cloud_from_message(message))
            self.grid_shape = self.grid_shape or n_views.shape
            if n_views.shape != self.grid_shape:
                return f"shape: a {n_views.shape} cloud, the run's are {self.grid_shape}"
            self.n_views[frame], self.tool_weight[frame] = n_views, tool_weight
        elif topic == topics.CAMERA_POSES:
            positions_m = messages.positions_from_poses(message)
            if positions_m.shape != (len(topics.CAMERA_IDS), 3):
                return f"shape: {len(positions_m)} poses, expected {len(topics.CAMERA_IDS)}"
            if not np.all(np.isfinite(positions_m)):
                return "not_finite: a camera position is not finite"
            self.wall_mm[frame] = messages.wall_mm_from_poses(positions_m)
        elif topic == topics.TOOL_POSE:
            position_m, _ = messages.pose_from_message(message)
            if not np.all(np.isfinite(position_m)):
                return "not_finite: the tool tip is not finite"
            self.tool_tip_mm[frame] = quantise_mm(position_m * MM_PER_M)
        elif topic == topics.REWARD:
            values = messages.named_values_from_message(message)
            missing = [name for name in REWARD_TERMS if name not in values]
            if missing:
                self.problems.append(f"reward of frame {frame} lacks {missing}")
            self.reward[frame] = np.array([values.get(name, np.nan) for name in REWARD_TERMS])
        elif topic == topics.METRICS:
            self.metrics[frame] = messages.named_values_from_message(message)
        elif topic == topics.HEALTH:
            self.health[frame] = messages.named_values_from_message(message)
        elif topic in _CMD_TOPICS:
            step_m = messages.vector_from_message(message)[:2]
            if not np.all(np.isfinite(step_m)):
                return "not_finite: a command step is not finite"
            self.commanded.add((topic, frame))
            row = self.actions.setdefault(frame, np.zeros(6))
            camera = _CMD_TOPICS[topic]
            row[2 * camera - 2 : 2 * camera] = quantise_mm(step_m * MM_PER_M)
        return None

    def _take_rejections(self, message: Any) -> None:
        """The cumulative ``input_rejected_*`` counts a node reported (the newest wins)."""
        for status in message.status:
            counts = {
                kv.key.removeprefix(REJECTED_PREFIX): int(kv.value)
                for kv in status.values
                if kv.key.startswith(REJECTED_PREFIX) and kv.key != REJECTED_PREFIX + "total"
            }
            if counts:
                node = status.name.removesuffix(": input").removesuffix(": metrics")
                self.node_rejected.setdefault(node, {}).update(counts)

    def _table(self, topic: str) -> dict | None:
        return {
            topics.TISSUE_POINTS: self.n_views,
            topics.CAMERA_POSES: self.wall_mm,
            topics.TOOL_POSE: self.tool_tip_mm,
            topics.REWARD: self.reward,
            topics.METRICS: self.metrics,
            topics.HEALTH: self.health,
        }.get(topic)

    def rejected_by_topic(self) -> dict[str, dict[str, int]]:
        """topic -> reason -> messages skipped."""
        table: dict[str, dict[str, int]] = {}
        for (topic, reason), count in sorted(self.rejected.items()):
            table.setdefault(topic, {})[reason] = count
        return table

    def build(
        self, path: Path, info: Mapping[str, Any], fps: float, complete: bool, warnings: list[str]
    ) -> RunRecord:
        count = 0
        while count in self.n_views and count in self.wall_mm:
            count += 1
        frames_seen = set(self.n_views) | set(self.wall_mm)
        lost = sorted(
            set(range(max(frames_seen, default=-1) + 1)) - (set(self.n_views) & set(self.wall_mm))
        )
        if lost:
            warnings.append(
                f"frames lost (no tissue cloud or no camera poses): {frame_ranges(lost)}"
            )
        for name, table in (("tissue cloud", self.n_views), ("camera poses", self.wall_mm)):
            extra = sorted(t for t in table if t >= count)
            if extra:
                warnings.append(
                    f"{name}: frames {extra[0]}..{extra[-1]} dropped (after the {count} "
                    "complete ones)"
                )
        if self.rejected:
            kinds = "; ".join(
                f"{topic} {reason} {count} (e.g. {self.rejected_examples[(topic, reason)]})"
                for (topic, reason), count in sorted(self.rejected.items())
            )
            warnings.append(
                f"skipped {sum(self.rejected.values())} messages that do not conform: {kinds}"
            )
        requested = int(info.get("frames") or 0)
        if requested and count != requested:
            warnings.append(f"the bag holds {count} of the episode's {requested} frames")
        frames = range(count)
        shape = next(iter(self.n_views.values())).shape if self.n_views else (0, 0)

        def stack(
            table: dict[int, np.ndarray], fill: np.ndarray, what: str, due: int = count
        ) -> np.ndarray:
            absent = [t for t in range(due) if t not in table]
            if table and absent:
                warnings.append(f"{what}: {len(absent)} of {count} frames missing (filled)")
            elif not table and count:
                warnings.append(f"{what}: not recorded (filled)")
            return np.stack([table.get(t, fill) for t in frames]) if count else fill[np.newaxis][:0]

        # No command is sent from the last frame: only the frames before it are due.
        actions = stack(self.actions, np.zeros(6), "actions", due=max(count - 1, 0))
        if count:
            actions[-1] = 0.0  # no action is taken from the last frame (as in-process)
        return RunRecord(
            path=path,
            n_views=stack(self.n_views, np.zeros(shape, np.uint8), "n_views"),
            tool_weight=stack(self.tool_weight, np.zeros(shape, np.uint8), "tool_weight"),
            camera_wall_mm=stack(self.wall_mm, np.zeros((3, 2)), "camera poses"),
            actions=actions,
            reward=stack(self.reward, np.full(len(REWARD_TERMS), np.nan), "reward"),
            tool_tip_mm=stack(self.tool_tip_mm, np.full(3, np.nan), "tool pose"),
            metrics_online=[self.metrics.get(t, {}) for t in frames] if self.metrics else [],
            health=[self.health.get(t, {}) for t in frames] if self.health else [],
            rejected=self.rejected_by_topic(),
            node_rejected=self.node_rejected,
            algorithm=str(info.get("algorithm", "unknown")),
            seed=int(info.get("seed", -1)),
            frames_requested=requested or count,
            dt_s=1.0 / fps,
            config=dict(info.get("config", {})),
            complete=complete,
            warnings=warnings + self.problems,
        )


def frame_ranges(frames: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3..5, 9"`` (sorted frame indices as ranges)."""
    parts: list[str] = []
    start = previous = None
    for frame in [*frames, None]:
        if start is not None and frame == previous + 1:
            previous = frame
            continue
        if start is not None:
            parts.append(str(start) if start == previous else f"{start}..{previous}")
        start = previous = frame
    return ", ".join(parts)
