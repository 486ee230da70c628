"""sim_node: the surgical scene as a ROS node (docs/ros_graph.md).

Publishes each frame (:mod:`.sim_messages`), episode/info and episode/done; reads the
drivers' positions and statuses. Which frame comes when is
:class:`multicam_sim.graph_episode.GraphEpisode`'s; frame 0 waits for
``wait_for_subscribers`` (:class:`~multicam_common.ros.readiness.Readiness`).
"""

from __future__ import annotations

import json
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Bool, String

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.names import ALGORITHMS
from multicam_common.ros.diagnostics import status_values
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.params import Param, declare_table, shared
from multicam_common.ros.qos import graph_publisher
from multicam_common.ros.readiness import Readiness, parse_counts
from multicam_common.ros.runtime import end_episode, end_with_failure, run_node
from multicam_common.ros.study_follower import READY, follow_study
from multicam_sim.config import scene_config_file
from multicam_sim.graph_episode import GraphEpisode
from multicam_sim.nodes.sim_messages import frame_messages, position_from_message
from multicam_sim.simulation import Frame

WAIT_FOR = "wait_for_subscribers"
PARAMETERS = (
    *shared("seed", "frames", "mode", "config_file"),
    Param("algorithm", "static", "algorithm (metadata; jerk adds gamma)", choices=ALGORITHMS),
    Param(WAIT_FOR, [""], "'<topic>=<count>' before frame 0"),
    Param("start_timeout_s", 30.0, "wait for the graph's start", (0.1, 3600.0), read_only=False),
    Param("step_timeout_s", 10.0, "wait for the drivers' answer", (0.01, 3600.0), read_only=False),
    Param("stats_path", "", "write run statistics JSON here"),
)
EPISODE_KEYS = ("seed", "frames", "algorithm")  # and a study episode's stats_path, WAIT_FOR


class SimNode(Node):
    """The simulation shell: parameters, publishers, subscriptions, timers (module docstring)."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("sim_node", namespace=topics.NAMESPACE, **node_options)
        self.parameters = declare_table(self, PARAMETERS)
        self.mode = self.parameters["mode"]
        self.config = scene_config_file(self.parameters["config_file"])
        self.finished = Future()
        self.outputs = {
            t: graph_publisher(self, t, self.mode)
            for t in (*topics.OBSERVATION_TOPICS, topics.EPISODE_DONE, topics.EPISODE_INFO)
        }
        self.guard = InputGuard(self, mode=self.mode)
        for i in topics.CAMERA_IDS:
            self.guard.subscribe(topics.magnet_position(i), lambda m, i=i: self.on_position(i, m))
            self.guard.subscribe(topics.magnet_status(i), lambda m, i=i: self.on_status(i, m))
        self.readiness = Readiness(
            self,
            also=lambda: self.episode.drivers_not_ready(),
            timeout_s=lambda: self.get_parameter("start_timeout_s").value,
            on_timeout=lambda waiting: end_with_failure(self, f"graph not ready: {waiting}"),
        )
        self.study = follow_study(self, prepare=self.begin_episode, start=self.start)
        if self.study is not None and self.mode != "lockstep":
            raise ParameterError("parameter study=true (a study graph) needs mode lockstep")
        self.begin_episode(self.parameters)
        self.create_timer(0.25, self.check_progress)
        # Realtime: one timer at fps from the start (frame 0 too): frame k is k periods on.
        if self.mode == "realtime":
            self.tick_timer = self.create_timer(1.0 / self.config.fps, self.on_tick)
        if self.study is None:
            self.start()

    def begin_episode(self, spec: dict[str, Any]) -> None:
        """An episode's settings and a fresh core (warmed while DDS discovery runs)."""
        self.episode = GraphEpisode(self.config, self.mode, **{k: spec[k] for k in EPISODE_KEYS})
        self.stats_path = spec["stats_path"]
        wanted = parse_counts(spec[WAIT_FOR], WAIT_FOR, topics.OBSERVATION_TOPICS)
        self.readiness.readers = [(self.outputs[topic], count) for topic, count in wanted.items()]
        frame_messages(self.episode.simulation.warm_up(), self.config.fps)
        if self.study is not None and self.study.index is not None:
            self.study.report(READY)

    def start(self, spec: dict[str, Any] | None = None) -> None:
        """Announce the episode (episode/info), then wait for the graph."""
        self.outputs[topics.EPISODE_INFO].publish(String(data=json.dumps(self.episode.info())))
        self.readiness.wait(self.publish_first_frame, None if self.mode == "realtime" else 0.05)

    def publish_first_frame(self) -> None:
        waited = time.monotonic() - self.readiness.since
        self.publish(self.episode.start(time.monotonic(), time.time()))
        self.get_logger().info(f"frame 0 published ({waited:.2f} s waiting for the graph)")

    def on_status(self, camera_id: int, message: DiagnosticStatus) -> None:
        if self.episode.driver_status(camera_id, status_values(message)):
            end_with_failure(self, f"magnet driver {camera_id}: {message.message}")

    def on_position(self, camera_id: int, message: PointStamped) -> None:
        limit_m = self.episode.position_limit_m
        frame, position_m = position_from_message(message, self.config.fps, limit_m)
        answered = self.episode.add_position(camera_id, frame, position_m, time.monotonic())
        if answered is not None:
            self.publish(answered)

    def on_tick(self) -> None:
        if not self.episode.running:
            self.readiness.poll()
        elif (frame := self.episode.tick(time.monotonic())) is not None:
            self.publish(frame)

    def check_progress(self) -> None:
        reason = self.episode.overdue(time.monotonic(), self.get_parameter("step_timeout_s").value)
        if reason and not self.finished.done():
            end_with_failure(self, reason)

    def publish(self, frame: Frame) -> None:
        self.episode.published(time.monotonic())
        for topic, message in frame_messages(frame, self.config.fps, self.episode.held).items():
            self.outputs[topic].publish(message)
        if self.episode.over:
            self.finish()
        elif self.mode == "lockstep":
            self.episode.simulation.prefetch()  # while the policy and the drivers answer

    def finish(self) -> None:
        if self.mode == "realtime":
            self.tick_timer.cancel()
        self.outputs[topics.EPISODE_DONE].publish(Bool(data=True))
        stats = self.episode.statistics(time.monotonic(), time.time())
        self.get_logger().info(f"episode done: {json.dumps(stats)}")
        end_episode(self, stats, self.stats_path, self.study)


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_sim sim_node``."""
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
