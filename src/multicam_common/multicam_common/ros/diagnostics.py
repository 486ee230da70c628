"""A node's reports on /diagnostics: one builder of DiagnosticStatus / DiagnosticArray."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from multicam_common import topics
from multicam_common.ros.qos import topic_qos

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def diagnostic_status(
    name: str,
    level: bytes | int,
    message: str,
    values: Mapping[str, object],
    hardware_id: str = "multicam",
) -> DiagnosticStatus:
    """One status ``name`` at ``level`` (:data:`OK`, :data:`WARN`, :data:`ERROR` or 0..3)
    with ``values`` as strings."""
    return DiagnosticStatus(
        level=level if isinstance(level, bytes) else bytes([level]),
        name=name,
        hardware_id=hardware_id,
        message=message,
        values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
    )


def diagnostic_array(node: Node, *statuses: DiagnosticStatus) -> DiagnosticArray:
    """A /diagnostics message of ``statuses``, stamped with ``node``'s clock."""
    array = DiagnosticArray(status=list(statuses))
    array.header.stamp = node.get_clock().now().to_msg()
    return array


class Diagnostics:
    """A node's /diagnostics writer (``lazy``: created at the first report).

    Args:
        node: the reporting node.
        lazy: create the publisher only when something is reported (a node that may
            never have anything to say adds no writer to the graph).
    """

    def __init__(self, node: Node, lazy: bool = False) -> None:
        self.node = node
        self._publisher = None if lazy else self._create()

    def _create(self) -> Any:
        return self.node.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topic_qos(topics.DIAGNOSTICS)
        )

    def report(
        self,
        name: str,
        level: bytes | int,
        message: str,
        values: Mapping[str, object],
        hardware_id: str = "multicam",
        also: Any | None = None,
    ) -> DiagnosticStatus:
        """Publish one status (and on ``also``, a DiagnosticStatus publisher); returns it."""
        status = diagnostic_status(name, level, message, values, hardware_id)
        if also is not None:
            also.publish(status)
        self.publish(status)
        return status

    def publish(self, status: DiagnosticStatus) -> None:
        """Publish ``status`` as one /diagnostics message."""
        if self._publisher is None:
            self._publisher = self._create()
        self._publisher.publish(diagnostic_array(self.node, status))


def status_values(status: DiagnosticStatus) -> dict[str, str]:
    """A status's key / value pairs as a dict."""
    return {entry.key: entry.value for entry in status.values}
