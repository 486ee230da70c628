"""recorder: every graph topic into a rosbag2 MCAP bag (docs/recording.md).

Subscribes to every topic of ``multicam_common.ros.qos.GRAPH_TOPICS`` (and, with
``record_bridge``, the bridge setpoint / feedback topics) with the same QoS as their
publishers, takes the messages serialised (``raw=True``: the CDR bytes as they came off
the wire, never decoded) and writes them through :class:`multicam_metrics.bags.BagWriter`
stamped with their receive time. SIGINT and SIGTERM close the bag (MCAP summary +
metadata.yaml); after SIGKILL everything up to the last flushed chunk (at most
``flush_interval_s`` old) is readable by :func:`multicam_metrics.bags.read_run`. A write
that fails (a full disk) ends the node with one error line saying where and what the bag
kept (:class:`~multicam_metrics.bags.BagWriteError`; the bag is cut back to its last
complete chunk).

With ``study:=true`` (a study graph, :mod:`multicam_common.ros.study`) ``output`` is not
used: each episode the study controller sends names its bag, which the node opens (then
``ready``) and closes as soon as it holds every message of the episode (``done``: every
per-frame topic of every frame, every command, and each driver's answer to the last one).

``ros2 run multicam_metrics recorder --ros-args -p output:=runs/x/bag``
"""

from __future__ import annotations

import json
import time
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.files import format_bytes
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.params import declare, declare_shared, install_choice_check
from multicam_common.ros.qos import (
    BRIDGE_TOPICS,
    GRAPH_TOPICS,
    RECORDING_DEPTH,
    message_class,
    recording_qos,
    topic_qos,
)
from multicam_common.ros.runtime import end_with_failure, run_node
from multicam_common.ros.source import PublisherCheck
from multicam_common.ros.study import DONE, READY, StudyFollower, declare_study
from multicam_metrics.bags import (
    COMPRESSIONS,
    ZSTD_LEVEL,
    ZSTD_LEVELS,
    BagError,
    BagWriteError,
    BagWriter,
)
from multicam_metrics.bags.completeness import (
    bag_qos,
    episode_answered,
    recording_finished,
    short_topics,
)
from multicam_metrics.bags.run import header_stamp_ns

__all__ = ["RECORDING_DEPTH", "Recorder", "main", "message_class", "recording_qos"]

# Messages that keep coming after the episode: they do not hold the bag open (linger_s).
QUIET_TOPICS = frozenset([topics.DIAGNOSTICS, *(spec.name for spec in BRIDGE_TOPICS)])
# A study graph's episode ends with each driver's answer to the last frame's commands.
ANSWER_TOPICS = frozenset(topics.magnet_position(camera_id) for camera_id in topics.CAMERA_IDS)


class Recorder(Node):
    """Subscriptions to every graph topic, written to one bag."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("recorder", namespace=topics.NAMESPACE, **node_options)
        output = declare(
            self, "output", "", "bag directory to create (must not exist)", read_only=True
        )
        mode, observation_source = declare_shared(self, "mode", "observation_source")
        command_source = declare(
            self,
            "command_source",
            "",
            "record camera_i/cmd only from "
            "this node (the graph sets /multicam/policy_node); '' = any",
            read_only=True,
        )
        record_bridge = declare(
            self, "record_bridge", False, "also record magnet setpoints / feedback", read_only=True
        )
        compression = declare(
            self,
            "compression",
            "zstd",
            "MCAP chunk compression (zstd: a 1000-frame run is ~0.5 GB uncompressed)",
            choices=COMPRESSIONS,
            read_only=True,
        )
        compression_level = declare(
            self,
            "compression_level",
            ZSTD_LEVEL,
            "zstd level (higher: smaller bags, more CPU; 3 is zstd's default)",
            integer_range=ZSTD_LEVELS,
            read_only=True,
        )
        flush_interval_s = declare(
            self,
            "flush_interval_s",
            0.5,
            "flush a chunk at least this often",
            float_range=(0.01, 60.0),
            read_only=True,
        )
        self.linger_s = declare(
            self,
            "linger_s",
            0.0,
            "after episode/done, close the bag once no message but /diagnostics came for "
            "this long (0: record until SIGINT / SIGTERM)",
            float_range=(0.0, 60.0),
            read_only=True,
        )
        self.drain_timeout_s = declare(
            self,
            "drain_timeout_s",
            10.0,
            "lockstep, with linger_s: wait this long for per-frame messages still missing",
            float_range=(0.0, 600.0),
            read_only=True,
        )
        install_choice_check(self, {"compression": COMPRESSIONS})
        study = declare_study(self)
        if not output and not study:
            raise ParameterError("parameter output: the bag directory is required")
        self.finished = Future()
        self.stopping = False
        self.lockstep = mode == "lockstep"
        self.record_bridge = record_bridge
        self.writer_options = {
            "compression": compression,
            "compression_level": compression_level,
            "flush_interval_s": flush_interval_s,
        }
        specs = GRAPH_TOPICS + (BRIDGE_TOPICS if record_bridge else ())
        self.topics = {
            spec.name: (spec.type_name, bag_qos(topic_qos(spec.name, mode))) for spec in specs
        }
        self.bag: BagWriter | None = None
        if not study:
            self.open_bag(output)
        # The sim's topics from the sim, commands from the policy: a foreign publisher's
        # messages are counted on /diagnostics, never stored as the graph's.
        guard = InputGuard(self)
        sim = PublisherCheck(self, observation_source, guard, "observation_source", 0.1)
        policy = PublisherCheck(self, command_source, guard, "command_source", 0.1)
        sources = {
            **dict.fromkeys(topics.SIM_TOPICS, sim),
            **{topics.camera_cmd(i): policy for i in topics.CAMERA_IDS},
        }
        for spec in specs:
            profile = topic_qos(spec.name, mode)
            sources.get(spec.name, PublisherCheck(self, "", guard)).subscribe(
                message_class(spec.type_name),
                spec.name,
                recording_qos(profile),
                lambda data, topic=spec.name: self.on_message(topic, data),
                raw=True,
            )
        self.flush_timer = self.create_timer(flush_interval_s, self.on_flush_timer)
        self.study = StudyFollower(self, prepare=self.prepare) if study else None
        where = "each study episode's bag" if study else output
        self.get_logger().info(f"recording {len(specs)} topics to {where}")

    def open_bag(self, output: str) -> None:
        """Create the bag ``output`` with every recorded topic; reset the episode's state.

        Raises:
            ParameterError: the bag cannot be created (it exists, ...).
        """
        try:
            self.bag = BagWriter(output, **self.writer_options).open()
        except BagError as error:
            raise ParameterError(f"parameter output={output!r}: {error}") from None
        for name, (type_name, qos) in self.topics.items():
            self.bag.add_topic(name, type_name, [qos])
        self.frames: int | None = None  # from episode/info
        self.fps: float | None = None
        self.done_at: float | None = None
        self.last_message_at = time.monotonic()
        self.newest_stamps_ns: dict[str, int] = {}  # a study graph's: per position topic

    def prepare(self, spec: dict[str, Any]) -> None:
        """A study graph's next episode: its bag (:mod:`multicam_common.ros.study`)."""
        self.close_bag()
        self.open_bag(spec["bag"])
        self.frames = int(spec["frames"])
        self.study.report(READY)

    def on_message(self, topic: str, data: bytes) -> None:
        if self.bag is None or not self.bag.is_open:
            return  # linger_s closed the bag (or a write failed), or between study episodes
        if not self.written(self.bag.write, topic, self.get_clock().now().nanoseconds, data):
            return
        if topic not in QUIET_TOPICS:  # periodic status / stack feedback is not activity
            self.last_message_at = time.monotonic()
        if topic == topics.EPISODE_DONE and self.done_at is None:
            self.done_at = self.last_message_at
        if topic == topics.EPISODE_INFO and self.lockstep:
            try:
                info = json.loads(deserialize_message(data, String).data)
                self.frames, self.fps = int(info["frames"]), float(info["fps"])
            except (ValueError, KeyError, TypeError) as error:  # JSONDecodeError is a ValueError
                self.get_logger().warning(f"{topics.EPISODE_INFO} without a frame count: {error}")
        if self.study is not None:
            if topic in ANSWER_TOPICS:
                stamp_ns = header_stamp_ns(topic, data)
                self.newest_stamps_ns[topic] = max(stamp_ns, self.newest_stamps_ns.get(topic, -1))
            if self.done_at is not None:
                self.close_when_answered()

    def close_when_answered(self) -> None:
        """A study graph's episode: close the bag once it holds every message of it."""
        short = short_topics(self.bag.counts, self.frames, self.metrics_topics())
        answered = episode_answered(self.bag.counts, self.frames, self.fps, self.newest_stamps_ns)
        idle_s = time.monotonic() - self.last_message_at
        if (not short and answered) or idle_s >= self.drain_timeout_s:
            if short or not answered:
                self.get_logger().warning(f"closing with fewer than {self.frames} of {short}")
            self.close_bag()
            self.study.report(DONE)

    def metrics_topics(self) -> tuple[str, ...]:
        # A metrics node publishes one message a frame too, and may lag the sim by seconds
        # on a loaded machine: wait for those as well while it is there.
        return (topics.METRICS,) if self.count_publishers(topics.METRICS) else ()

    def on_flush_timer(self) -> None:
        if self.bag is None or not self.bag.is_open or not self.written(self.bag.flush):
            return
        if self.study is not None:
            if self.done_at is not None:
                self.close_when_answered()
            return
        idle_s = time.monotonic() - self.last_message_at
        short = short_topics(
            self.bag.counts, self.frames, self.metrics_topics(), self.record_bridge
        )
        done = self.done_at is not None
        if recording_finished(done, idle_s, self.linger_s, self.drain_timeout_s, short):
            if short:
                self.get_logger().warning(f"closing with fewer than {self.frames} of {short}")
            self.close_bag()
            if not self.finished.done():
                self.finished.set_result(dict(self.bag.counts))

    def written(self, action, *args) -> bool:
        """Run a bag write; on failure end the node with its one line (False)."""
        try:
            action(*args)
        except BagWriteError as error:
            frames = error.kept.get(topics.TISSUE_POINTS, 0)
            kept = f"{frames} frames ({format_bytes(error.kept_bytes)}"
            what = f"{error.reason}: {error.path} keeps {kept}, to its last chunk; not closed)"
            end_with_failure(self, what, spinning=not self.stopping)
            return False
        return True

    def close_bag(self) -> None:
        """Write the summary and metadata.yaml (idempotent); log the message counts."""
        if self.bag is not None and self.bag.is_open and self.written(self.bag.close):
            counts = ", ".join(f"{topic} {n}" for topic, n in self.bag.counts.items())
            self.get_logger().info(f"closed {self.bag.path}: {counts}")

    def destroy_node(self) -> None:
        self.stopping = True
        self.close_bag()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_metrics recorder``."""
    return run_node(Recorder, args)


if __name__ == "__main__":
    raise SystemExit(main())
