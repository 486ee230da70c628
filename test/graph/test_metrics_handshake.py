"""The metrics node's start handshake, over real DDS: with ``wait_for_subscribers`` = 1 it
subscribes to the frames only once its ``metrics`` writer has a reader, so a sim that waits
for its cloud's readers cannot start before the recorder hears every metrics message.

(Without it, a recorder once matched the metrics writer at frame 75 of a 200-frame run.)
"""

from __future__ import annotations

import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState, PointCloud2

from multicam_common import topics
from multicam_common.ros.qos import topic_qos

from helpers.driver_probe import node_process

QUIET_S = 3.0  # long past discovery on localhost (the nodes announce every 50 ms at start)


def test_the_metrics_node_subscribes_to_the_frames_only_once_its_metrics_have_a_reader(
    ros_domain_id, tmp_path
):
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = Node("handshake_probe", namespace=topics.NAMESPACE, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    cloud = node.create_publisher(
        PointCloud2, topics.TISSUE_POINTS, topic_qos(topics.TISSUE_POINTS, "lockstep")
    )

    def spin_for(seconds: float, until=lambda: False) -> bool:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not until():
            executor.spin_once(timeout_sec=0.05)
        return until()

    try:
        parameters = {"frames": 10, "wait_for_subscribers": 1}
        with node_process(
            "multicam_metrics.nodes.metrics_node",
            parameters,
            ros_domain_id,
            tmp_path,
            "metrics_node",
        ) as metrics:
            # The node is up (its metrics writer is discovered) but has no reader yet.
            assert spin_for(60.0, lambda: node.count_publishers(topics.METRICS) == 1)
            spin_for(QUIET_S)
            assert cloud.get_subscription_count() == 0
            assert metrics.poll() is None
            node.create_subscription(
                JointState, topics.METRICS, lambda _: None, topic_qos(topics.METRICS, "lockstep")
            )
            assert spin_for(30.0, lambda: cloud.get_subscription_count() == 1)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
