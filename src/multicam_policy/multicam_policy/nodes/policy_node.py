"""policy_node: turns each frame's observation into the three camera commands.

Subscribes to the observation topics its algorithm needs (state/image, cameras/poses,
tool/pose, tissue/points; see :mod:`observation_builder`), pairs them by stamp, asks
``make_policy(algorithm, seed, checkpoint).act(observation)`` for the (6,) action in
{-1, 0, +1} mm, and publishes camera_i/cmd (geometry_msgs/Vector3Stamped, dx, dy in
metres) stamped with the observed frame's stamp.

The observation subscriptions are only created once every camera_i/cmd publisher has
``command_subscribers`` matched readers (every driver reads every command; +1 with the
recorder), so a sim that sees this node subscribed knows commands will arrive (the start
handshake: the command topics are volatile). A driver fault on ``camera_i/magnet/status``
stops the policy (no more commands). A malformed, wrong-frame or non-finite observation
is a counted rejection (``InputGuard``), not a crash.

With ``study:=true`` (a study graph, :mod:`multicam_common.ros.study`) the algorithm, seed,
checkpoint and planner settings come from each episode the study controller sends: the
node loads that episode's policy, subscribes to what it observes (dropping what it no
longer needs) once the drivers listen, and reports ``ready``.
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseArray, PoseStamped, Vector3Stamped
from rclpy.node import Node
from sensor_msgs.msg import Image, PointCloud2

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.names import ALGORITHMS
from multicam_common.ros import convert
from multicam_common.ros.input_guard import InputGuard, check_finite, check_frame_id
from multicam_common.ros.params import declare, declare_shared, install_choice_check
from multicam_common.ros.qos import topic_qos
from multicam_common.ros.runtime import run_node
from multicam_common.ros.source import PublisherCheck
from multicam_common.ros.study import READY, StudyFollower, declare_study
from multicam_common.sync import FrameAssembler
from multicam_common.units import MM_PER_M
from multicam_policy.algorithms import make_policy
from multicam_policy.nodes.observation_builder import ObservationBuilder
from multicam_policy.planner_config import parse_settings
from multicam_sim.cameras import action_to_delta_mm
from multicam_sim.config import scene_config_file

_DECODERS = {
    topics.STATE_IMAGE: (Image, convert.image_from_message),
    topics.CAMERA_POSES: (PoseArray, convert.positions_from_poses),
    topics.TOOL_POSE: (PoseStamped, lambda message: convert.pose_from_message(message)[0]),
    topics.TISSUE_POINTS: (PointCloud2, convert.cloud_from_message),
}


class PolicyNode(Node):
    """The policy shell: parameters, observation pairing, command publishing."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("policy_node", namespace=topics.NAMESPACE, **node_options)
        seed, self.mode, config_file, source = declare_shared(
            self, "seed", "mode", "config_file", "observation_source"
        )
        algorithm = declare(
            self, "algorithm", "static", "which policy", choices=ALGORITHMS, read_only=True
        )
        checkpoint = declare(
            self,
            "checkpoint",
            "",
            "checkpoint of a learned policy ('' = the shipped one)",
            read_only=True,
        )
        planner_settings = declare(
            self, "planner_settings", "", "the planner's settings, 'NAME=VALUE ...'", read_only=True
        )
        self.command_subscribers = declare(
            self,
            "command_subscribers",
            3,
            "subscribe to observations once every camera_i/cmd has this many readers",
            integer_range=(0, 100),
            read_only=True,
        )
        install_choice_check(self, {"algorithm": ALGORITHMS})
        self.config = scene_config_file(config_file)
        self.commands = {
            i: self.create_publisher(
                Vector3Stamped, topics.camera_cmd(i), topic_qos(topics.camera_cmd(i), self.mode)
            )
            for i in topics.CAMERA_IDS
        }
        self.subscriptions_: list = []
        self.observing: dict[str, Any] = {}  # topic -> its subscription
        self.guard = InputGuard(self)
        # Observations from the sim only (the graph's observation_source): a foreign
        # publisher's frame is counted, never acted on.
        self.observations = PublisherCheck(self, source, self.guard, "observation_source", 0.1)
        self.fault: str | None = None
        for i in topics.CAMERA_IDS:
            self.subscriptions_.append(
                self.create_subscription(
                    DiagnosticStatus,
                    topics.magnet_status(i),
                    self.guard.wrap(topics.magnet_status(i), self.on_status),
                    topic_qos(topics.magnet_status(i)),
                )
            )
        self.acted = 0
        self.ready_timer = None
        self.study = StudyFollower(self, prepare=self.prepare) if declare_study(self) else None
        if self.study is None:
            self.load(algorithm, seed, checkpoint, planner_settings)

    def load(self, algorithm: str, seed: int, checkpoint: str, planner_settings: str) -> None:
        """The episode's policy; its observations are subscribed once the drivers listen.

        Raises:
            ParameterError: a bad checkpoint or planner setting.
        """
        try:
            self.policy = make_policy(
                algorithm,
                seed,
                checkpoint or None,
                config=self.config,
                planner_settings=parse_settings(planner_settings),
            )
        except (ValueError, OSError) as error:  # a bad checkpoint or planner setting
            raise ParameterError(
                f"parameters algorithm={algorithm!r}, checkpoint={checkpoint!r}, "
                f"planner_settings={planner_settings!r}: {error}"
            ) from None
        self.policy.reset()
        self.builder = ObservationBuilder(self.policy.observation_kind, self.config)
        self.frames = FrameAssembler(self.builder.topics)
        self.acted = 0
        self.act_times: list[float] = []  # seconds per act (p50 / p99 in the closing line)
        self.waiting_since = time.monotonic()
        if self.ready_timer is not None:  # the last episode's (cancelled)
            self.destroy_timer(self.ready_timer)
        self.ready_timer = self.create_timer(0.05, self.subscribe_when_drivers_listen)
        self.get_logger().info(f"policy {algorithm} (seed {seed}) observes {self.builder.kind}")

    def prepare(self, spec: dict[str, Any]) -> None:
        """A study graph's next episode (:mod:`multicam_common.ros.study`)."""
        self.load(spec["algorithm"], spec["seed"], spec["checkpoint"], spec["planner_settings"])

    def subscribe_when_drivers_listen(self) -> None:
        silent = [
            i
            for i, publisher in self.commands.items()
            if publisher.get_subscription_count() < self.command_subscribers
        ]
        if silent:
            if time.monotonic() - self.waiting_since > 5.0:
                self.get_logger().warn(f"waiting for the magnet drivers of cameras {silent}")
                self.waiting_since = time.monotonic()
            return
        self.ready_timer.cancel()
        for topic in set(self.observing) - set(self.builder.topics):  # the last episode's
            self.observations.unsubscribe(self.observing.pop(topic))
        for topic in self.builder.topics:
            if topic in self.observing:
                continue
            message_type, decode = _DECODERS[topic]
            callback = self.guard.wrap(topic, functools.partial(self.on_message, topic, decode))
            qos = topic_qos(topic, self.mode, newest_only=True)
            self.observing[topic] = self.observations.subscribe(message_type, topic, qos, callback)
        if self.study is not None:
            self.study.report(READY)

    def on_status(self, message: DiagnosticStatus) -> None:
        values = {entry.key: entry.value for entry in message.values}
        if values.get("fault") and self.fault is None:
            self.fault = message.message
            self.get_logger().error(f"{message.name}: {message.message}; no more commands")

    def on_message(self, topic: str, decode, message) -> None:
        check_frame_id(message, topics.WORLD_FRAME)
        stamp = message.header.stamp
        value = decode(message)
        self.builder.check(topic, value)  # a foreign image of another size is counted too
        if topic != topics.STATE_IMAGE:  # (an image is uint8: always finite)
            cloud = topic == topics.TISSUE_POINTS
            check_finite([value[c] for c in "xyz"] if cloud else value, topic)
        if self.fault is not None:
            return
        parts = self.frames.add(convert.frame_from_stamp(stamp, self.config.fps), topic, value)
        if parts is not None:
            self.act(convert.frame_from_stamp(stamp, self.config.fps), stamp, parts)

    def act(self, frame: int, stamp, parts: dict) -> None:
        cameras_m = parts.get(topics.CAMERA_POSES)
        cloud = parts.get(topics.TISSUE_POINTS)
        observation = self.builder.build(
            frame,
            state=parts.get(topics.STATE_IMAGE),
            wall_mm=None if cameras_m is None else convert.wall_mm_from_poses(cameras_m),
            cameras_m=cameras_m,
            tool_tip_m=parts.get(topics.TOOL_POSE),
            tissue_m=None
            if cloud is None
            else np.stack([cloud["x"], cloud["y"], cloud["z"]], axis=-1),
        )
        started = time.perf_counter()
        action = self.policy.act(observation)
        self.act_times.append(time.perf_counter() - started)
        self.acted += 1
        delta_m = action_to_delta_mm(action, self.config) / MM_PER_M
        for index, camera_id in enumerate(topics.CAMERA_IDS):
            header = convert.Header(stamp=stamp, frame_id=topics.WALL_FRAME)
            self.commands[camera_id].publish(convert.vector_to_message(delta_m[index], header))

    def destroy_node(self) -> None:
        if self.acted:  # on stderr: after SIGINT the context (and /rosout) is already gone
            p50, p99 = 1000.0 * np.percentile(self.act_times, [50, 99])
            print(
                f"policy_node: acted on {self.acted} frames, "
                f"{1000.0 * np.mean(self.act_times):.2f} ms per act "
                f"(p50 {p50:.2f}, p99 {p99:.2f}), {self.frames.dropped_frames} frames dropped",
                file=sys.stderr,
            )
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_policy policy_node``."""
    return run_node(PolicyNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
