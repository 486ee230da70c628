"""recorder: every graph topic into a rosbag2 MCAP bag (docs/recording.md).

Subscribes to every graph topic serialised (``raw=True``: the CDR bytes as they came) with
its publishers' QoS into one bag (:mod:`.recorder_episode`). SIGINT and SIGTERM close the
bag; after SIGKILL everything up to the last flushed chunk is readable
(:func:`multicam_metrics.bags.read_run`). ``study:=true``: each study episode names its
bag, opened (``ready``) and closed once it holds every message of the episode (``done``).
``ros2 run multicam_metrics recorder --ros-args -p output:=runs/x/bag``
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import String

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros.params import Param, declare_table, shared
from multicam_common.ros.runtime import end_with_failure, run_node
from multicam_common.ros.study_follower import DONE, READY, follow_study
from multicam_metrics.bags import COMPRESSIONS, ZSTD_LEVEL, ZSTD_LEVELS, BagWriteError
from multicam_metrics.nodes import recorder_topics
from multicam_metrics.nodes.recorder_episode import RecordedEpisode, RecorderSettings, write_failure

PARAMETERS = (
    Param("output", "", "bag directory to create (must not exist)"),
    *shared("mode", "observation_source"),
    Param("command_source", "", "record camera_i/cmd only from this node ('' = any)"),
    Param("record_bridge", False, "also record magnet setpoints / feedback"),
    Param("compression", "zstd", "MCAP chunk compression", choices=COMPRESSIONS),
    Param("compression_level", ZSTD_LEVEL, "zstd level (higher: smaller, more CPU)", ZSTD_LEVELS),
    Param("flush_interval_s", 0.5, "flush a chunk at least this often", (0.01, 60.0)),
    Param("linger_s", 0.0, "after episode/done, close when quiet this long", (0.0, 60.0)),
    Param("drain_timeout_s", 10.0, "lockstep: wait this long for missing frames", (0.0, 600.0)),
)


class Recorder(Node):
    """Subscriptions to every graph topic, written to one bag."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("recorder", namespace=topics.NAMESPACE, **node_options)
        parameters = declare_table(self, PARAMETERS)
        output, mode = parameters["output"], parameters["mode"]
        self.finished = Future()
        self.study = follow_study(self, prepare=self.prepare)
        if not output and self.study is None:
            raise ParameterError("parameter output: the bag directory is required")
        self.stopping, self.lockstep = False, mode == "lockstep"
        self.settings = RecorderSettings.from_parameters(parameters, self.study is not None)
        self.topics = recorder_topics.recorded_topics(mode, self.settings.record_bridge)
        self.episode: RecordedEpisode | None = None
        if self.study is None:
            self.open_bag(output)
        sources = {name: parameters[name] for name in ("observation_source", "command_source")}
        self.guard = recorder_topics.subscribe_recorded(
            self, self.topics, mode, sources, self.on_message
        )
        self.create_timer(parameters["flush_interval_s"], self.on_flush_timer)
        where = "each study episode's bag" if self.study is not None else output
        self.get_logger().info(f"recording {len(self.topics)} topics to {where}")

    def open_bag(self, output: str) -> None:
        """Create the bag ``output`` with every recorded topic (a new episode)."""
        self.episode = RecordedEpisode(output, self.topics, self.settings, time.monotonic())

    def prepare(self, spec: dict[str, Any]) -> None:
        """A study graph's next episode: its bag (:mod:`multicam_common.ros.study_follower`)."""
        self.close_bag()
        self.open_bag(spec["bag"])
        self.episode.frames = int(spec["frames"])
        self.study.report(READY)

    @property
    def recording(self) -> bool:
        """A bag is open (not closed by linger_s or a failed write; in a study episode)."""
        return self.episode is not None and self.episode.bag.is_open

    def on_message(self, topic: str, data: bytes) -> None:
        now_ns, now_s = self.get_clock().now().nanoseconds, time.monotonic()
        if not self.recording or not self.written(self.episode.write, topic, now_ns, data, now_s):
            return
        if topic == topics.EPISODE_INFO and self.lockstep:
            try:
                self.episode.take_info(deserialize_message(data, String).data)
            except (ValueError, KeyError, TypeError) as error:  # JSONDecodeError is a ValueError
                self.get_logger().warning(f"{topics.EPISODE_INFO} without a frame count: {error}")
        if self.study is not None or (self.lockstep and self.episode.done_at is not None):
            self.close_when_over()  # as soon as the episode is in (not at the next flush)

    def on_flush_timer(self) -> None:
        if self.recording and self.written(self.episode.bag.flush):
            self.close_when_over()

    def close_when_over(self) -> None:
        """Close the bag once its episode is over (:meth:`RecordedEpisode.closing`)."""
        if self.episode.done_at is None:
            return
        # A metrics node publishes one message a frame too, and may lag the sim by seconds
        # on a loaded machine: wait for those as well while it is there.
        metrics = (topics.METRICS,) if self.count_publishers(topics.METRICS) else ()
        close, short = self.episode.closing(time.monotonic(), metrics)
        if not close:
            return
        if short:
            self.get_logger().warning(short)
        self.close_bag()
        if self.study is not None:
            self.study.report(DONE)
        elif not self.finished.done():
            self.finished.set_result(dict(self.episode.bag.counts))

    def written(self, action, *args) -> bool:
        """Run a bag write; on failure end the node with its one line (False)."""
        try:
            action(*args)
        except BagWriteError as error:
            end_with_failure(self, write_failure(error), spinning=not self.stopping)
            return False
        return True

    def close_bag(self) -> None:
        """Write its exact rejection counts, the summary and metadata.yaml (idempotent)."""
        if not self.recording:
            return
        last = recorder_topics.rejection_counts(self.guard, self.topics)
        if self.written(self.episode.close, self.get_clock().now().nanoseconds, last):
            bag = self.episode.bag
            counts = ", ".join(f"{topic} {n}" for topic, n in bag.counts.items())
            self.get_logger().info(f"closed {bag.path}: {counts}")

    def destroy_node(self) -> None:
        self.stopping = True
        self.close_bag()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_metrics recorder``."""
    return run_node(Recorder, args)


if __name__ == "__main__":
    raise SystemExit(main())
