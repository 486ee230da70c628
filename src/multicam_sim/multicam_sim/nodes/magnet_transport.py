"""The ROS side of the magnet backends that talk to an actuation stack.

:class:`RosSetpointTransport` (the bridge): ``camera_i/magnet/setpoint`` and
``camera_i/magnet/feedback`` are geometry_msgs/PointStamped in frame abdominal_wall,
metres, stamped with sim time. :class:`RosJointTransport` (ros2_control): the camera's
controller command (std_msgs/Float64MultiArray or trajectory_msgs/JointTrajectory) and
sensor_msgs/JointState. Publishers and subscriptions are created only when a backend asks
for them, so a driver on the ``sim`` backend has none. A command published before the
stack has subscribed would be lost (volatile QoS), so it is kept and sent once a
subscriber matches (:class:`~multicam_common.ros.kept.KeptPublisher`). :meth:`close`
destroys them (the driver's cleanup).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.kept import KeptPublisher
from multicam_common.ros.qos import STACK_COMMAND_QOS, STACK_STATE_QOS, topic_qos
from multicam_common.units import MM_PER_M, NANOSECONDS_PER_SECOND
from multicam_sim.magnet.ros2_control import FORWARD_COMMAND, Ros2ControlSettings


def _time(seconds: float) -> tuple[int, int]:
    return divmod(round(seconds * NANOSECONDS_PER_SECOND), NANOSECONDS_PER_SECOND)


class RosSetpointTransport:
    """:class:`multicam_sim.magnet.SetpointTransport` over the node's ROS topics."""

    def __init__(self, node: Node, camera_id: int, mode: str) -> None:
        self._node = node
        self._camera_id = camera_id
        self._mode = mode
        setpoint = topics.magnet_setpoint(camera_id)
        self._publisher = KeptPublisher(node, PointStamped, setpoint, topic_qos(setpoint, mode))
        self._subscription = None

    def publish_setpoint(self, target_mm: np.ndarray, time_s: float) -> None:
        """Send ``target_mm`` stamped ``time_s`` (kept until a subscriber matches)."""
        sec, nanosec = _time(time_s)
        header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=topics.WALL_FRAME)
        self._publisher.publish(convert.point_to_message(np.asarray(target_mm) / MM_PER_M, header))

    def resend_pending(self) -> None:
        """Publish the kept setpoint if the actuation stack is listening now."""
        self._publisher.resend_pending()

    def subscribe_feedback(self, handler: Callable[[np.ndarray, float, str], None]) -> None:
        """Call ``handler(position_mm (2,), stamp_s, frame_id)`` for every feedback message."""
        topic = topics.magnet_feedback(self._camera_id)

        def on_feedback(message: PointStamped) -> None:
            stamp_s = convert.stamp_nanoseconds(message.header.stamp) / NANOSECONDS_PER_SECOND
            position_mm = convert.point_from_message(message)[:2] * MM_PER_M
            handler(position_mm, stamp_s, message.header.frame_id)

        self._subscription = self._node.create_subscription(
            PointStamped, topic, on_feedback, topic_qos(topic, self._mode)
        )

    def close(self) -> None:
        """Destroy the setpoint publisher and the feedback subscription."""
        self._publisher.close()
        if self._subscription is not None:
            self._node.destroy_subscription(self._subscription)
            self._subscription = None


class RosJointTransport:
    """:class:`multicam_sim.magnet.JointTransport` over a ros2_control stack's topics.

    Args:
        node: the driver node.
        settings: the backend's settings (topics, controller type and joints).
        wrap: wraps the joint state callback (the node's InputGuard).
    """

    def __init__(
        self,
        node: Node,
        settings: Ros2ControlSettings,
        wrap: Callable[[str, Callable[[Any], None]], Callable[[Any], None]] = lambda t, c: c,
    ) -> None:
        self._node = node
        self._settings = settings
        self._wrap = wrap
        kind = Float64MultiArray if settings.controller_type == FORWARD_COMMAND else JointTrajectory
        # Created at once, so that the controller has matched before the first command.
        self._publisher = KeptPublisher(
            node, kind, settings.command_topic, STACK_COMMAND_QOS, eager=True
        )
        self._subscription = None

    @property
    def pending(self) -> bool:
        """The newest command is kept until the controller subscribes (not sent yet)."""
        return self._publisher.pending

    def publish_command(self, positions: Sequence[float]) -> None:
        """Send the controller's joint positions (kept until the controller subscribes)."""
        values = [float(value) for value in positions]
        if self._settings.controller_type == FORWARD_COMMAND:
            self._publisher.publish(Float64MultiArray(data=values))
            return
        sec, nanosec = _time(self._settings.trajectory_duration_s)
        point = JointTrajectoryPoint(
            positions=values, time_from_start=Duration(sec=sec, nanosec=nanosec)
        )
        joints = list(self._settings.joint_map.joints)
        self._publisher.publish(JointTrajectory(joint_names=joints, points=[point]))

    def resend_pending(self) -> None:
        """Publish the kept command if the controller is listening now."""
        self._publisher.resend_pending()

    def subscribe_states(
        self, handler: Callable[[Sequence[str], Sequence[float], float, float], None]
    ) -> None:
        """Call ``handler(names, positions, stamp_s, arrival_s)`` for every JointState."""
        topic = self._settings.joint_states_topic

        def on_state(message: JointState) -> None:
            stamp_s = convert.stamp_nanoseconds(message.header.stamp) / NANOSECONDS_PER_SECOND
            handler(list(message.name), list(message.position), stamp_s, time.monotonic())

        self._subscription = self._node.create_subscription(
            JointState, topic, self._wrap(topic, on_state), STACK_STATE_QOS
        )

    def close(self) -> None:
        """Destroy the command publisher and the joint state subscription."""
        self._publisher.close()
        if self._subscription is not None:
            self._node.destroy_subscription(self._subscription)
            self._subscription = None
