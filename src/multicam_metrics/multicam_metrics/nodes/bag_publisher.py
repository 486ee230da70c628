"""The player's node: one publisher per played topic, with the QoS the bag recorded.

Each topic is published with its recorded offered QoS (:func:`rclpy_qos`; or the default
profile: reliable, keep-last 10, volatile), the serialised bytes as they are
(``Publisher.publish(bytes)``: nothing is decoded or re-encoded), and /clock with a clock
rate (:mod:`.player`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from builtin_interfaces.msg import Time
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos
from rosgraph_msgs.msg import Clock

from multicam_common import topics
from multicam_common.ros.qos import message_class
from multicam_common.units import NANOSECONDS_PER_SECOND
from multicam_metrics.bags import TopicInfo
from multicam_metrics.bags.playback import PlaybackError

DEFAULT_QOS = QoSProfile(depth=10)  # reliable, keep-last 10, volatile: what `ros2 topic` uses
CLOCK_QOS = QoSProfile(depth=1)


def rclpy_qos(offered: Sequence[Qos]) -> QoSProfile:
    """The publisher profile for a topic recorded with the ``offered`` profiles.

    Reliability, durability, history and depth are taken over when every recording
    publisher offered the same (deadline, lifespan and liveliness stay at their defaults;
    the graph sets none); otherwise, or with none recorded, :data:`DEFAULT_QOS`.
    """
    kinds = {(q.reliability.name, q.durability.name, q.history.name, q.depth) for q in offered}
    if len(kinds) != 1:
        return DEFAULT_QOS
    reliability, durability, history, depth = kinds.pop()

    def member(enum: Any, name: str) -> Any:
        return enum.__members__.get(name, enum.SYSTEM_DEFAULT)

    history_policy = member(HistoryPolicy, history)
    return QoSProfile(
        reliability=member(ReliabilityPolicy, reliability),
        durability=member(DurabilityPolicy, durability),
        history=history_policy,
        depth=max(int(depth), 1),
    )


class Player(Node):
    """One publisher per played topic (and /clock with a clock rate)."""

    def __init__(
        self,
        bag_topics: Mapping[str, TopicInfo],
        played: Sequence[str],
        *,
        context: Context,
        default_qos: bool = False,
        clock: bool = False,
    ) -> None:
        super().__init__("bag_player", namespace=topics.NAMESPACE, context=context)
        self.outputs = {}
        for name in played:
            info = bag_topics[name]
            profile = DEFAULT_QOS if default_qos else rclpy_qos(info.offered_qos)
            try:
                kind = message_class(info.type_name)
            except (ImportError, AttributeError, ValueError):
                raise PlaybackError(
                    f"{name}: message type {info.type_name!r} is not installed here "
                    "(leave the topic out with --topics)"
                ) from None
            self.outputs[name] = self.create_publisher(kind, name, profile)
        self.clock = self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS) if clock else None

    def publish(self, topic: str, type_name: str, data: bytes) -> None:
        self.outputs[topic].publish(data)

    def publish_clock(self, nanoseconds: int) -> None:
        seconds, rest = divmod(nanoseconds, NANOSECONDS_PER_SECOND)
        self.clock.publish(Clock(clock=Time(sec=seconds, nanosec=rest)))

    def matched(self) -> dict[str, int]:
        """Matched subscribers of every played topic (and /clock with a clock)."""
        counts = {topic: p.get_subscription_count() for topic, p in self.outputs.items()}
        if self.clock is not None:
            counts[topics.CLOCK] = self.clock.get_subscription_count()
        return counts
