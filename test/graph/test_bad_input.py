"""No node dies of bad input: every subscribed message type, malformed, is a counted rejection.

Each node runs as its own process (real rclpy over DDS). A feeder node publishes, on each
topic the node subscribes to, messages that are malformed (a cloud with no fields, an
image in another encoding), in the wrong ``frame_id``, non-finite or out of range; the
node must count each kind on /diagnostics, keep running, and exit cleanly on SIGINT.
"""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped, Vector3Stamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Image, PointCloud2

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.qos import topic_qos

from helpers.driver_probe import FPS, node_process


class Feeder:
    """Publishes bad messages and collects every /diagnostics value by status name."""

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("feeder", namespace=topics.NAMESPACE, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.publishers: dict[str, object] = {}
        self.values: dict[str, dict[str, str]] = {}
        self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics, topic_qos(topics.DIAGNOSTICS)
        )

    def on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            self.values[status.name] = {kv.key: kv.value for kv in status.values}

    def publisher(self, kind: type, topic: str):
        if topic not in self.publishers:
            self.publishers[topic] = self.node.create_publisher(kind, topic, topic_qos(topic))
        return self.publishers[topic]

    def spin_until(self, condition, timeout_s: float = 90.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not condition():
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def send(self, kind: type, topic: str, messages: list) -> None:
        """Publish ``messages`` once the node under test has subscribed to ``topic``."""
        publisher = self.publisher(kind, topic)
        assert self.spin_until(lambda: publisher.get_subscription_count() > 0), topic
        for message in messages:
            publisher.publish(message)

    def counted(self, name_part: str, expected: dict[str, int]) -> dict[str, str]:
        """The node's diagnostics once every ``input_rejected_<key>`` has reached its count."""

        def entry() -> dict[str, str]:
            return next((v for n, v in self.values.items() if name_part in n), {})

        def complete() -> bool:
            values = entry()
            return all(int(values.get(f"input_rejected_{k}", 0)) >= n for k, n in expected.items())

        assert self.spin_until(complete), f"diagnostics of {name_part}: {entry()}"
        return entry()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def feeder(ros_domain_id: int):
    feeder = Feeder(ros_domain_id)
    yield feeder
    feeder.close()


WORLD = convert.header(3, FPS, topics.WORLD_FRAME)
WRONG = convert.header(3, FPS, "map")
NAN_POSES = convert.poses_to_message(np.full((3, 3), math.nan), np.eye(3), WORLD)


def bad_points() -> list[PointStamped]:
    wall = convert.header(1, FPS, topics.WALL_FRAME)
    return [
        convert.point_to_message([math.nan, 0.0, 0.0], wall),
        convert.point_to_message([0.0, 0.01, 0.0], convert.header(1, FPS, "map")),
        convert.point_to_message([15.0, 0.0, 0.0], wall),  # 15 m: mm sent as m
    ]


def key(topic: str, reason: str) -> str:
    return f"{topic.strip('/').replace('/', '_')}_{reason}"


def survives(process, feeder: Feeder) -> None:
    """Still running after the bad input, and exits cleanly on SIGINT."""
    feeder.spin_until(lambda: False, timeout_s=0.5)
    assert process.poll() is None, "the node died of bad input"
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=30) == 0


def test_sim_node_survives_malformed_positions(feeder, ros_domain_id, tmp_path: Path) -> None:
    parameters = {"mode": "lockstep", "start_timeout_s": 3600.0}
    with node_process(
        "multicam_sim.nodes.sim_node", parameters, ros_domain_id, tmp_path, "sim_node"
    ) as sim:
        topic = topics.magnet_position(1)
        feeder.send(PointStamped, topic, bad_points())
        values = feeder.counted(
            "sim_node: input",
            {
                key(topic, "not_finite"): 1,
                key(topic, "frame_id"): 1,
                key(topic, "out_of_range"): 1,
            },
        )
        assert values["input_rejected_total"] == "3"
        survives(sim, feeder)


@pytest.mark.parametrize("algorithm", ["static", "q3d"])
def test_policy_node_survives_a_malformed_message_of_every_observation_type(
    feeder, ros_domain_id, tmp_path: Path, algorithm: str
) -> None:
    parameters = {"algorithm": algorithm, "wait_for_subscribers": 0}
    with node_process(
        "multicam_policy.nodes.policy_node", parameters, ros_domain_id, tmp_path, "policy_node"
    ) as policy:
        if algorithm == "static":
            image = convert.image_to_message(np.zeros((120, 160, 3), np.uint8), WORLD)
            image.encoding = "bgr8"
            wrong = convert.image_to_message(np.zeros((120, 160, 3), np.uint8), WRONG)
            small = convert.image_to_message(np.zeros((50, 50, 3), np.uint8), WORLD)
            feeder.send(Image, topics.STATE_IMAGE, [image, wrong, small])
            expected = {
                key(topics.STATE_IMAGE, "ConversionError"): 1,
                key(topics.STATE_IMAGE, "frame_id"): 1,
                key(topics.STATE_IMAGE, "ObservationError"): 1,
            }
        else:
            nan_tool = convert.pose_to_message([math.nan] * 3, [1.0, 0.0, 0.0], WORLD)
            feeder.send(PoseArray, topics.CAMERA_POSES, [NAN_POSES])
            feeder.send(PoseStamped, topics.TOOL_POSE, [nan_tool])
            feeder.send(PointCloud2, topics.TISSUE_POINTS, [PointCloud2(header=WORLD)])
            expected = {
                key(topics.CAMERA_POSES, "not_finite"): 1,
                key(topics.TOOL_POSE, "not_finite"): 1,
                key(topics.TISSUE_POINTS, "ConversionError"): 1,
            }
        feeder.counted("policy_node: input", expected)
        survives(policy, feeder)


def test_metrics_node_survives_malformed_clouds_and_poses(feeder, ros_domain_id, tmp_path):
    with node_process(
        "multicam_metrics.nodes.metrics_node",
        {"frames": 10},
        ros_domain_id,
        tmp_path,
        "metrics_node",
    ) as metrics:
        feeder.send(PointCloud2, topics.TISSUE_POINTS, [PointCloud2(header=WORLD)])
        wrong = convert.poses_to_message(np.zeros((3, 3)), np.tile([0, 0, -1.0], (3, 1)), WRONG)
        feeder.send(PoseArray, topics.CAMERA_POSES, [NAN_POSES, wrong])
        values = feeder.counted(
            "metrics_node: metrics",
            {
                key(topics.TISSUE_POINTS, "ConversionError"): 1,
                key(topics.CAMERA_POSES, "not_finite"): 1,
                key(topics.CAMERA_POSES, "frame_id"): 1,
            },
        )
        assert values["frames_received"] == "0"  # nothing bad was taken for a frame
        survives(metrics, feeder)


def test_driver_survives_malformed_commands_and_peer_positions(feeder, ros_domain_id, tmp_path):
    with node_process(
        "multicam_sim.nodes.magnet_driver_node",
        {"camera_id": 1},
        ros_domain_id,
        tmp_path,
        "magnet_driver_1",
    ) as driver:
        feeder.send(PointStamped, topics.magnet_position(2), bad_points())
        command = convert.vector_to_message([1e-3, 0.0], convert.header(0, FPS, "map"))
        feeder.send(Vector3Stamped, topics.camera_cmd(1), [command])

        nan = f"input_rejected_{key(topics.magnet_position(2), 'not_finite')}"

        def counted() -> bool:
            values = feeder.values.get("multicam/magnet_driver_1", {})
            return (
                values.get("rejected_wrong_frame_id") == "1"
                and values.get("peer_rejected") == "2"
                and values.get(nan) == "1"
            )

        assert feeder.spin_until(counted), feeder.values.get("multicam/magnet_driver_1")
        survives(driver, feeder)
