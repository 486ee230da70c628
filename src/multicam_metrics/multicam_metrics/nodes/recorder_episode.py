"""The recorder's episode: one bag being written and what the recorder knows of its run.

The bag holds every recorded topic (:mod:`.recorder_topics`) with its publishers' QoS, each
message as its CDR bytes stamped with its receive time (:class:`~multicam_metrics.bags.BagWriter`).
A write that fails (a full disk) ends the recorder with one line saying where and what
the bag kept (:func:`write_failure`; the bag is cut back to its last complete chunk).

A :class:`RecordedEpisode` opens the bag with every recorded topic, writes what comes
(stamped with its receive time) and keeps what decides when the bag may close: the
episode's frame count (episode/info, or a study episode's), when episode/done came, when
the last message that is activity came (:data:`QUIET_TOPICS` are not), and, for a study
graph, the newest position each driver answered. The rules are
:mod:`multicam_metrics.bags.completeness`'s.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.files import format_bytes
from multicam_metrics.bags import BagError, BagWriteError, BagWriter
from multicam_metrics.bags.completeness import (
    episode_answered,
    recording_finished,
    short_topics,
)
from multicam_metrics.bags.run import header_stamp_ns
from multicam_metrics.nodes.recorder_topics import ANSWER_TOPICS, QUIET_TOPICS


def write_failure(error: BagWriteError) -> str:
    """The one line a failed write ends the recorder with: what happened, what the bag kept."""
    frames = error.kept.get(topics.TISSUE_POINTS, 0)
    kept = f"{frames} frames ({format_bytes(error.kept_bytes)}"
    return f"{error.reason}: {error.path} keeps {kept}, to its last chunk; not closed)"


@dataclass(frozen=True)
class RecorderSettings:
    """The recorder's parameters a bag needs: how it is written, when it closes
    (:meth:`RecordedEpisode.closing`), whether the bridge topics are recorded and whether
    the recorder follows a study graph."""

    compression: str
    compression_level: int
    flush_interval_s: float
    linger_s: float
    drain_timeout_s: float
    record_bridge: bool
    study: bool
    lockstep: bool

    @classmethod
    def from_parameters(cls, parameters: dict[str, Any], study: bool) -> RecorderSettings:
        names = cls.__dataclass_fields__.keys() - {"study", "lockstep"}
        lockstep = parameters["mode"] == "lockstep"
        return cls(**{name: parameters[name] for name in names}, study=study, lockstep=lockstep)

    @property
    def writer_options(self) -> dict[str, Any]:
        """:class:`~multicam_metrics.bags.BagWriter` keywords."""
        return {
            "compression": self.compression,
            "compression_level": self.compression_level,
            "flush_interval_s": self.flush_interval_s,
        }


class RecordedEpisode:
    """The bag ``output`` and its episode (module docstring).

    Args:
        recorded: ``{topic: (type name, rosbags QoS)}`` (:func:`.recorder_topics.recorded_topics`).
        settings: how the bag is written, when it closes.
        now_s: the recorder's clock (monotonic seconds).

    Raises:
        ParameterError: the bag cannot be created (it exists, ...).
    """

    def __init__(
        self,
        output: str,
        recorded: dict[str, tuple[str, Any]],
        settings: RecorderSettings,
        now_s: float,
    ) -> None:
        self.rules = settings
        try:
            self.bag = BagWriter(output, **settings.writer_options).open()
        except BagError as error:
            raise ParameterError(f"parameter output={output!r}: {error}") from None
        for name, (type_name, qos) in recorded.items():
            self.bag.add_topic(name, type_name, [qos])
        self.frames: int | None = None  # from episode/info
        self.fps: float | None = None
        self.done_at: float | None = None
        self.last_message_at = now_s
        self.newest_stamps_ns: dict[str, int] = {}  # per position topic

    def write(self, topic: str, receive_ns: int, data: bytes, now_s: float) -> None:
        """Write one message (raises :class:`BagWriteError`)."""
        self.bag.write(topic, receive_ns, data)
        if topic not in QUIET_TOPICS:  # periodic status / stack feedback is not activity
            self.last_message_at = now_s
        if topic == topics.EPISODE_DONE and self.done_at is None:
            self.done_at = self.last_message_at
        if topic in ANSWER_TOPICS:
            stamp_ns = header_stamp_ns(topic, data)
            self.newest_stamps_ns[topic] = max(stamp_ns, self.newest_stamps_ns.get(topic, -1))

    def close(self, stamp_ns: int, last: bytes | None) -> None:
        """Write ``last`` (the recorder's own /diagnostics, if any) and close the bag: its
        summary and metadata.yaml (raises :class:`BagWriteError`)."""
        if last is not None:
            self.bag.write(topics.DIAGNOSTICS, stamp_ns, last)
        self.bag.close()

    def take_info(self, text: str) -> None:
        """The frame count and rate of episode/info's JSON ``text`` (raises ValueError,
        KeyError or TypeError for one without)."""
        info = json.loads(text)
        self.frames, self.fps = int(info["frames"]), float(info["fps"])

    def closing(self, now_s: float, also: tuple[str, ...]) -> tuple[bool, str]:
        """``(close now, why it closes short or '')`` once episode/done is in.

        A run's bag closes once quiet for ``linger_s`` with nothing missing, or for
        ``drain_timeout_s`` if per-frame messages (``also``: the metrics too) still are
        (:func:`~multicam_metrics.bags.completeness.recording_finished`); a lockstep run's
        (``linger_s`` > 0) also as soon as it holds the whole episode (each driver's answer
        to the last frame too); a study episode's only so, or after ``drain_timeout_s``.
        """
        if self.done_at is None:
            return False, ""
        idle_s, rules, counts = now_s - self.last_message_at, self.rules, self.bag.counts
        short = short_topics(counts, self.frames, also, rules.record_bridge and not rules.study)
        whole = not short and episode_answered(counts, self.frames, self.fps, self.newest_stamps_ns)
        drain_s = rules.drain_timeout_s
        if rules.study:
            close, complete = whole or idle_s >= drain_s, whole
        else:
            early = rules.lockstep and rules.linger_s > 0 and whole
            close = early or recording_finished(True, idle_s, rules.linger_s, drain_s, short)
            complete = not short
        return close, "" if complete else f"closing with fewer than {self.frames} of {short}"
