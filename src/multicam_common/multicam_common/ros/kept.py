"""A publisher that keeps its newest message until a reader has matched.

A command published on a volatile topic before the other side has subscribed is lost;
a :class:`KeptPublisher` holds the newest one and sends it once a subscriber matches
(:meth:`KeptPublisher.resend_pending`, called from the owner's timer).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node


class KeptPublisher:
    """A publisher of ``kind`` on ``topic`` that keeps its newest message until matched.

    Args:
        eager: create the publisher at once (so the reader matches before the first
            message); otherwise at the first :meth:`publish`.
    """

    def __init__(self, node: Node, kind: type, topic: str, qos: Any, eager: bool = False) -> None:
        self._node = node
        self._kind, self._topic, self._qos = kind, topic, qos
        self._publisher = node.create_publisher(kind, topic, qos) if eager else None
        self._unsent = None

    @property
    def pending(self) -> bool:
        """A message is kept: no reader has matched yet."""
        return self._unsent is not None

    def publish(self, message: Any) -> None:
        if self._publisher is None:
            self._publisher = self._node.create_publisher(self._kind, self._topic, self._qos)
        self._unsent = message
        self.resend_pending()

    def resend_pending(self) -> None:
        """Publish the kept message if a reader is listening now."""
        if self._unsent is not None and self._publisher.get_subscription_count() > 0:
            self._publisher.publish(self._unsent)
            self._unsent = None

    def close(self) -> None:
        if self._publisher is not None:
            self._node.destroy_publisher(self._publisher)
            self._publisher = self._unsent = None
