"""The bridge backend's ROS side: setpoints out, feedback in (a SetpointTransport).

``camera_i/magnet/setpoint`` and ``camera_i/magnet/feedback`` are geometry_msgs/
PointStamped in frame abdominal_wall, metres, stamped with sim time. The publisher and
subscription are created only when a backend asks for them, so a driver on the ``sim``
backend has neither. A setpoint published before the actuation stack has subscribed
would be lost (volatile QoS), so it is kept and sent once a subscriber matches.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from std_msgs.msg import Header

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.qos import topic_qos
from multicam_common.units import MM_PER_M, NANOSECONDS_PER_SECOND


class RosSetpointTransport:
    """:class:`multicam_sim.magnet.SetpointTransport` over the node's ROS topics."""

    def __init__(self, node: Node, camera_id: int, mode: str) -> None:
        self._node = node
        self._camera_id = camera_id
        self._mode = mode
        self._publisher = None
        self._subscription = None
        self._unsent: PointStamped | None = None

    def publish_setpoint(self, target_mm: np.ndarray, time_s: float) -> None:
        """Send ``target_mm`` stamped ``time_s`` (kept until a subscriber matches)."""
        if self._publisher is None:
            topic = topics.magnet_setpoint(self._camera_id)
            self._publisher = self._node.create_publisher(
                PointStamped, topic, topic_qos(topic, self._mode)
            )
        sec, nanosec = divmod(
            round(time_s * NANOSECONDS_PER_SECOND), NANOSECONDS_PER_SECOND
        )
        header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=topics.WALL_FRAME)
        message = convert.point_to_message(np.asarray(target_mm) / MM_PER_M, header)
        self._unsent = message
        self.resend_pending()

    def resend_pending(self) -> None:
        """Publish the kept setpoint if the actuation stack is listening now."""
        if self._unsent is not None and self._publisher.get_subscription_count() > 0:
            self._publisher.publish(self._unsent)
            self._unsent = None

    def subscribe_feedback(self, handler: Callable[[np.ndarray, float, str], None]) -> None:
        """Call ``handler(position_mm (2,), stamp_s, frame_id)`` for every feedback message."""
        topic = topics.magnet_feedback(self._camera_id)

        def on_feedback(message: PointStamped) -> None:
            stamp_s = (
                convert.stamp_nanoseconds(message.header.stamp) / NANOSECONDS_PER_SECOND
            )
            position_mm = convert.point_from_message(message)[:2] * MM_PER_M
            handler(position_mm, stamp_s, message.header.frame_id)

        self._subscription = self._node.create_subscription(
            PointStamped, topic, on_feedback, topic_qos(topic, self._mode)
        )
