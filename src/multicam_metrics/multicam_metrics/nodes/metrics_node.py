"""metrics_node: the paper's metrics of the running episode, frame by frame.

Subscribes to tissue/points (n_views, tool weight) and cameras/poses (the wall positions
the sim used for that frame), pairs them by stamp, and publishes on ``metrics`` a
sensor_msgs/JointState whose ``name`` / ``position`` are the metric names and values of
:data:`multicam_metrics.online.METRIC_NAMES` (self-describing; plottable by name in
Foxglove / PlotJuggler). ``/diagnostics`` carries the node's frame counts once a second.

After ``frames`` frames, or in realtime (where frames may be lost) at the latest
``drain_s`` after episode/done, it summarises the run with ``multicam_metrics.summary.summarise``
— the same numbers as the in-process episode — and writes them to ``summary_path``.

With ``study:=true`` (a study graph, :mod:`multicam_common.ros.study`) each episode the
study controller sends gives ``frames`` and ``summary_path``: the node starts fresh
metrics, reports ``ready``, and ``done`` once that episode's summary is written.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseArray
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Bool

from multicam_common import topics
from multicam_common.files import write_json_file
from multicam_common.ros import convert, runtime
from multicam_common.ros.input_guard import InputGuard, check_finite, check_frame_id
from multicam_common.ros.params import declare, declare_shared
from multicam_common.ros.qos import topic_qos
from multicam_common.ros.runtime import run_node
from multicam_common.ros.source import PublisherCheck
from multicam_common.ros.study import DONE, READY, StudyFollower, declare_study
from multicam_common.sync import FrameAssembler
from multicam_common.units import MM_PER_M
from multicam_metrics.config import MetricsConfig
from multicam_metrics.online import OnlineMetrics
from multicam_metrics.summary import SeriesRecorder
from multicam_sim.config import scene_config_file

WAIT_WARNING_S = 5.0  # say what the start waits for this often


class MetricsNode(Node):
    """The metrics shell: pairs cloud and poses, streams metrics, writes the summary."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("metrics_node", namespace=topics.NAMESPACE, **node_options)
        self.frames, self.mode, config_file, source = declare_shared(
            self, "frames", "mode", "config_file", "observation_source"
        )
        self.summary_path = declare(
            self, "summary_path", "", "write the run summary JSON here", read_only=True
        )
        self.exit_when_done = declare(
            self, "exit_when_done", False, "exit once the summary is written", read_only=True
        )
        declare(
            self,
            "drain_s",
            1.0,
            "realtime: wait this long after episode/done for late frames",
            float_range=(0.0, 60.0),
        )
        self.metrics_subscribers = declare(
            self,
            "metrics_subscribers",
            0,
            "subscribe to the frames once the metrics topic has "
            "this many readers (the graph: 1 with the recorder), so none of its messages is "
            "published before they match",
            integer_range=(0, 100),
            read_only=True,
        )
        fps = scene_config_file(config_file).fps
        self.config = MetricsConfig(fps=fps)
        self.finished = Future()
        self.begin_episode(self.frames, self.summary_path)
        self.publisher = self.create_publisher(
            JointState, topics.METRICS, topic_qos(topics.METRICS, self.mode)
        )
        self.diagnostics = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topic_qos(topics.DIAGNOSTICS, self.mode)
        )
        self.guard = InputGuard(self, self.diagnostics)  # bad input: counted, not fatal
        # Frames from the sim only (the graph's observation_source): foreign ones are counted.
        self.frames_from = PublisherCheck(self, source, self.guard, "observation_source", 0.1)
        # The start handshake: the sim waits for this node's frame subscriptions, and they
        # are made only once the metrics writer has matched its readers. (Without it a
        # recorder matched the writer at frame 75 of 200 once: 75 metrics never recorded.)
        self.waiting_since = time.monotonic()
        self.study = StudyFollower(self, prepare=self.prepare) if declare_study(self) else None
        self.ready_timer = self.create_timer(0.05, self.subscribe_when_heard)
        self.subscribe_when_heard()
        self.create_subscription(
            Bool,
            topics.EPISODE_DONE,
            self.guard.wrap(topics.EPISODE_DONE, self.on_done),
            topic_qos(topics.EPISODE_DONE),
        )
        self.create_timer(1.0, self.publish_diagnostics)

    def begin_episode(self, frames: int, summary_path: str) -> None:
        """Fresh metrics for an episode of ``frames`` frames."""
        self.frames, self.summary_path = frames, summary_path
        self.online = OnlineMetrics(self.config)
        # Lockstep: every frame comes, however far the clouds lag the poses (a 900-frame run
        # on a loaded machine had them > 256 frames apart: 92 frames dropped, and the run
        # waited for ever). Realtime keeps the newest 256 frames waiting at most.
        self.pairs = FrameAssembler(
            (topics.TISSUE_POINTS, topics.CAMERA_POSES),
            max_pending=None if self.mode == "lockstep" else 256,
        )
        self.series = SeriesRecorder(self.config)  # per-frame values only: flat memory
        self.done_at: float | None = None
        self.summary_written = False

    def prepare(self, spec: dict[str, Any]) -> None:
        """A study graph's next episode (:mod:`multicam_common.ros.study`)."""
        self.begin_episode(spec["frames"], spec["summary_path"])
        if self.ready_timer.is_canceled():  # subscribed to the frames: ready now
            self.study.report(READY)

    def subscribe_when_heard(self) -> None:
        """Subscribe to the frames once ``metrics_subscribers`` readers have matched."""
        if self.ready_timer.is_canceled():
            return
        readers = self.publisher.get_subscription_count()
        if readers < self.metrics_subscribers:
            if time.monotonic() - self.waiting_since > WAIT_WARNING_S:
                self.get_logger().warning(
                    f"waiting for {self.metrics_subscribers} readers of "
                    f"{topics.METRICS} ({readers} so far)"
                )
                self.waiting_since = time.monotonic()
            return
        self.ready_timer.cancel()
        for topic, message_type in (
            (topics.TISSUE_POINTS, PointCloud2),
            (topics.CAMERA_POSES, PoseArray),
        ):
            self.frames_from.subscribe(
                message_type,
                topic,
                topic_qos(topic, self.mode),
                self.guard.wrap(topic, lambda message, topic=topic: self.on_part(topic, message)),
            )
        if self.study is not None and self.study.index is not None:
            self.study.report(READY)

    def on_part(self, topic: str, message: PointCloud2 | PoseArray) -> None:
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
        frame = convert.frame_from_stamp(message.header.stamp, self.config.fps)
        parts = self.pairs.add(frame, topic, value)
        wanted = self.frames == 0 or frame < self.frames  # frames = 0: until stopped
        if parts is not None and wanted and not self.summarised:
            self.add_frame(message.header, *parts[topics.TISSUE_POINTS], parts[topics.CAMERA_POSES])

    def add_frame(
        self, header, n_views: np.ndarray, tool_weight: np.ndarray, wall_mm: np.ndarray
    ) -> None:
        values = self.online.update(n_views, tool_weight, wall_mm / MM_PER_M)
        self.series.add(values, wall_mm)
        self.publisher.publish(convert.named_values_to_message(values, header))
        if self.received == self.frames:
            self.write_summary()

    @property
    def received(self) -> int:
        """Frames added so far."""
        return self.series.frames

    def on_done(self, message: Bool) -> None:
        # Lockstep loses nothing: the summary waits for the last frame, however late.
        if message.data and self.done_at is None and self.mode == "realtime":
            self.done_at = time.monotonic()
            self.create_timer(0.1, self.drain)

    def drain(self) -> None:
        if (
            not self.summarised
            and time.monotonic() - self.done_at >= self.get_parameter("drain_s").value
        ):
            self.write_summary()

    @property
    def summarised(self) -> bool:
        """The episode is summarised and over (a study graph's: until its next episode)."""
        return self.finished.done() or (self.study is not None and self.summary_written)

    def write_summary(self, publish: bool = True) -> None:
        if self.summarised:
            return
        count = self.received
        summary = {"frames_received": count, "frames_missing": max(self.frames - count, 0)}
        if count:
            summary.update(self.series.summarise())
        self.get_logger().info(
            f"summary of {count}/{self.frames} frames ({self.pairs.dropped_frames} dropped, "
            f"{self.pairs.stale_messages} stale): {json.dumps(summary.get('visual'))}"
        )
        # Readers never see a half-written file, and a full disk leaves none.
        if self.summary_path and (problem := write_json_file(self.summary_path, summary)):
            runtime.end_with_failure(self, problem, spinning=publish)
            return
        self.summary_written = True
        if publish:
            self.publish_diagnostics()
        if self.study is not None:
            self.study.report(DONE)
        elif self.exit_when_done:
            self.finished.set_result(summary)

    def destroy_node(self) -> None:
        # Stopped before the summary (frames = 0, or Ctrl-C): summarise what came in. The
        # context is gone by now, so nothing is published.
        if not self.summary_written and self.summary_path:
            self.write_summary(publish=False)
        super().destroy_node()

    def publish_diagnostics(self) -> None:
        values = {
            "frames_received": self.received,
            "frames_expected": self.frames,
            "frames_dropped": self.pairs.dropped_frames,
            "stale_messages": self.pairs.stale_messages,
            **self.guard.values(),
        }
        level = DiagnosticStatus.OK if self.pairs.dropped_frames == 0 else DiagnosticStatus.WARN
        name = f"{self.get_fully_qualified_name()}: metrics"
        message = f"{self.received}/{self.frames} frames"
        self.diagnostics.publish(convert.diagnostic_array(self, name, level, message, values))


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_metrics metrics_node``."""
    return run_node(MetricsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
