"""policy_node: turns each frame's observation into the three camera commands.

Subscribes to the observations its algorithm needs (:mod:`.policy_messages`), pairs them
by stamp, asks ``make_policy(algorithm, seed, checkpoint).act(observation)`` and publishes
camera_i/cmd. It observes only once every camera_i/cmd writer has ``wait_for_subscribers``
readers (the start handshake: the drivers and the recorder listen). A driver fault stops
it; a bad observation is counted (``InputGuard``). ``study:=true``: each episode's policy
comes from the study controller (:mod:`multicam_common.ros.study_follower`).
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.names import ALGORITHMS
from multicam_common.ros.diagnostics import status_values
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.params import Param, declare_table, shared
from multicam_common.ros.qos import graph_publisher, message_type
from multicam_common.ros.readiness import Readiness, unmatched_readers
from multicam_common.ros.runtime import run_node
from multicam_common.ros.source import PublisherCheck
from multicam_common.ros.study_follower import READY, follow_study
from multicam_common.sync import FrameAssembler
from multicam_policy.algorithms import make_policy
from multicam_policy.nodes.policy_messages import closing_line, command_messages, decode_observation
from multicam_policy.observation_builder import ObservationBuilder
from multicam_policy.planner_config import parse_settings
from multicam_sim.config import scene_config_file

PARAMETERS = (
    *shared("seed", "mode", "config_file", "observation_source"),
    Param("algorithm", "static", "which policy", choices=ALGORITHMS),
    Param("checkpoint", "", "checkpoint of a learned policy ('' = the shipped one)"),
    Param("planner_settings", "", "the planner's settings, 'NAME=VALUE ...'"),
    Param(
        "wait_for_subscribers", 3, "observe once every camera_i/cmd has this many readers", (0, 100)
    ),
)
EPISODE_KEYS = ("algorithm", "seed", "checkpoint", "planner_settings")


class PolicyNode(Node):
    """The policy shell: parameters, observation pairing, command publishing."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("policy_node", namespace=topics.NAMESPACE, **node_options)
        parameters = declare_table(self, PARAMETERS)
        self.mode = parameters["mode"]
        self.config = scene_config_file(parameters["config_file"])
        self.commands = {
            i: graph_publisher(self, topics.camera_cmd(i), self.mode) for i in topics.CAMERA_IDS
        }
        count = parameters["wait_for_subscribers"]
        self.readiness = Readiness(self, readers=[(p, count) for p in self.commands.values()])
        self.guard = InputGuard(self, mode=self.mode)
        # Observations from the sim only (observation_source): a foreign frame is counted.
        source = parameters["observation_source"]
        self.observations = PublisherCheck(self, source, self.guard, "observation_source", 0.1)
        self.observing: dict[str, Any] = {}  # topic -> its subscription
        self.fault: str | None = None
        for i in topics.CAMERA_IDS:
            self.guard.subscribe(topics.magnet_status(i), self.on_status)
        self.act_times: list[float] = []  # seconds per act (p50 / p99 in the closing line)
        self.matched = Readiness(self, also=lambda: unmatched_readers(self.observing))
        self.study = follow_study(self, prepare=self.load)
        if self.study is None:
            self.load(parameters)

    def load(self, spec: dict[str, Any]) -> None:
        """The episode's policy; its observations are subscribed once the drivers listen.

        Raises:
            ParameterError: a bad checkpoint or planner setting.
        """
        algorithm, seed, checkpoint, planner_settings = (spec[key] for key in EPISODE_KEYS)
        try:
            settings = parse_settings(planner_settings)
            self.policy = make_policy(
                algorithm, seed, checkpoint or None, self.config, planner_settings=settings
            )
        except (ValueError, OSError) as error:  # a bad checkpoint or planner setting
            raise ParameterError(
                f"parameters algorithm={algorithm!r}, checkpoint={checkpoint!r}, "
                f"planner_settings={planner_settings!r}: {error}"
            ) from None
        self.policy.reset()
        self.builder = ObservationBuilder(self.policy.observation_kind, self.config)
        self.frames = FrameAssembler(self.builder.topics)
        self.act_times = []
        self.readiness.wait(self.observe)
        self.get_logger().info(f"policy {algorithm} (seed {seed}) observes {self.builder.kind}")

    def observe(self) -> None:
        """Subscribe to what this episode's policy observes. A subscription stays for the
        next episodes (a study's): one destroyed and made again on a topic of a composed
        graph got no messages; on_message skips (undecoded) what this episode does not use."""
        for topic in (t for t in self.builder.topics if t not in self.observing):
            callback = functools.partial(self.on_message, topic, message_type(topic))
            self.observing[topic] = self.observations.subscribe_topic(
                topic, callback, newest_only=True, raw=True
            )
        if self.study is not None:  # ready once each reader has matched the sim's writer too
            self.matched.wait(lambda: self.study.report(READY))

    def on_status(self, message: DiagnosticStatus) -> None:
        if status_values(message).get("fault") and self.fault is None:
            self.fault = message.message
            self.get_logger().error(f"{message.name}: {message.message}; no more commands")

    def on_message(self, topic: str, kind: type, data: bytes) -> None:
        if topic not in self.builder.topics:  # an earlier episode's observation
            return
        message = deserialize_message(data, kind)
        frame, value = decode_observation(topic, message, self.builder, self.config.fps)
        if self.fault is None and (parts := self.frames.add(frame, topic, value)) is not None:
            self.act(frame, message.header.stamp, parts)

    def act(self, frame: int, stamp, parts: dict) -> None:
        observation = self.builder.build_from_parts(frame, parts)
        started = time.perf_counter()
        action = self.policy.act(observation)
        self.act_times.append(time.perf_counter() - started)
        for camera_id, command in command_messages(action, self.config, stamp).items():
            self.commands[camera_id].publish(command)

    def destroy_node(self) -> None:
        if self.act_times:  # on stderr: after SIGINT the context (and /rosout) is gone
            print(closing_line(self.act_times, self.frames.dropped_frames), file=sys.stderr)
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_policy policy_node``."""
    return run_node(PolicyNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
