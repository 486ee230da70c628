"""metrics_node: the paper's metrics of the running episode, frame by frame.

Pairs tissue/points and cameras/poses by stamp (:mod:`.metrics_episode`) and publishes on
``metrics`` a JointState of :data:`multicam_metrics.online.METRIC_NAMES`; its frame counts
go on /diagnostics once a second. After ``frames`` frames (realtime: at the latest
``drain_s`` after episode/done) it writes the summary (the in-process episode's numbers)
to ``summary_path``. It observes only once ``metrics`` has ``wait_for_subscribers`` readers
(the start handshake). ``study:=true``: the episodes of a study graph.
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Bool

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.diagnostics import OK, WARN, Diagnostics
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.params import Param, declare_table, shared
from multicam_common.ros.qos import graph_publisher
from multicam_common.ros.readiness import Readiness
from multicam_common.ros.runtime import end_episode, run_node
from multicam_common.ros.source import PublisherCheck
from multicam_common.ros.study_follower import READY, follow_study
from multicam_metrics.config import MetricsConfig
from multicam_metrics.nodes.metrics_episode import FRAME_TOPICS, MetricsEpisode, decode_part
from multicam_sim.config import scene_config_file

PARAMETERS = (
    *shared("frames", "mode", "config_file", "observation_source"),
    Param("summary_path", "", "write the run summary JSON here"),
    Param("exit_when_done", False, "exit once the summary is written"),
    Param("drain_s", 1.0, "realtime: wait for frames after done", (0.0, 60.0), read_only=False),
    Param("wait_for_subscribers", 0, "observe once metrics has this many readers", (0, 100)),
)


class MetricsNode(Node):
    """The metrics shell: pairs cloud and poses, streams metrics, writes the summary."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("metrics_node", namespace=topics.NAMESPACE, **node_options)
        parameters = declare_table(self, PARAMETERS)
        self.mode, self.exit_when_done = parameters["mode"], parameters["exit_when_done"]
        self.config = MetricsConfig(fps=scene_config_file(parameters["config_file"]).fps)
        self.finished = Future()
        self.publisher = graph_publisher(self, topics.METRICS, self.mode)
        self.diagnostics = Diagnostics(self)
        self.guard = InputGuard(self, self.diagnostics, self.mode)  # bad input: counted
        # Frames from the sim only (observation_source): foreign ones are counted.
        source = parameters["observation_source"]
        self.frames_from = PublisherCheck(self, source, self.guard, "observation_source", 0.1)
        self.study = follow_study(self, prepare=self.prepare)
        self.begin_episode(parameters)
        readers = [(self.publisher, parameters["wait_for_subscribers"])]
        self.readiness = Readiness(self, readers)
        self.readiness.wait(self.observe)
        self.readiness.poll()
        self.guard.subscribe(topics.EPISODE_DONE, self.on_done)
        self.create_timer(1.0, self.publish_diagnostics)

    def begin_episode(self, spec: dict[str, Any]) -> None:
        """Fresh metrics for an episode of ``frames`` frames."""
        self.episode = MetricsEpisode(self.config, spec["frames"], self.mode == "lockstep")
        self.summary_path = spec["summary_path"]
        self.done_at: float | None = None
        self.summary_written = False

    def prepare(self, spec: dict[str, Any]) -> None:
        """A study graph's next episode (:mod:`multicam_common.ros.study_follower`)."""
        self.begin_episode(spec)
        if self.readiness.ready:  # subscribed to the frames: ready now
            self.study.report(READY)

    def observe(self) -> None:
        """Subscribe to the frames (once the metrics topic has its readers)."""
        for topic in FRAME_TOPICS:
            self.frames_from.subscribe_topic(topic, lambda m, topic=topic: self.on_part(topic, m))
        if self.study is not None and self.study.index is not None:
            self.study.report(READY)

    def on_part(self, topic: str, message: Any) -> None:
        frame, value = decode_part(topic, message, self.config.fps)
        values = self.episode.add(frame, topic, value, measure=not self.summarised)
        if values is not None:
            self.publisher.publish(convert.named_values_to_message(values, message.header))
            if self.episode.received == self.episode.frames:
                self.write_summary()

    def on_done(self, message: Bool) -> None:
        # Lockstep loses nothing: the summary waits for the last frame, however late.
        if message.data and self.done_at is None and self.mode == "realtime":
            self.done_at = time.monotonic()
            self.create_timer(0.1, self.drain)

    def drain(self) -> None:
        drained = time.monotonic() - self.done_at >= self.get_parameter("drain_s").value
        if drained and not self.summarised:
            self.write_summary()

    @property
    def summarised(self) -> bool:
        """The episode is summarised and over (a study graph's: until its next episode)."""
        return self.finished.done() or (self.study is not None and self.summary_written)

    def write_summary(self, publish: bool = True) -> None:
        if self.summarised:
            return
        summary, line = self.episode.summary()
        self.get_logger().info(line)
        # Readers never see a half-written file, and a full disk leaves none.
        if end_episode(self, summary, self.summary_path, self.study, self.exit_when_done, publish):
            self.summary_written = True
            if publish:
                self.publish_diagnostics()

    def destroy_node(self) -> None:
        # Stopped before the summary (frames = 0, or Ctrl-C): summarise what came in. The
        # context is gone by now, so nothing is published.
        if not self.summary_written and self.summary_path:
            self.write_summary(publish=False)
        super().destroy_node()

    def publish_diagnostics(self) -> None:
        values = {**self.episode.diagnostics(), **self.guard.values()}
        level = OK if values["frames_dropped"] == 0 else WARN
        name = f"{self.get_fully_qualified_name()}: metrics"
        message = f"{self.episode.received}/{self.episode.frames} frames"
        self.diagnostics.report(name, level, message, values)


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_metrics metrics_node``."""
    return run_node(MetricsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
