"""Which publisher a magnet driver obeys: the ``command_source`` check (docs/safety.md).

With ``command_source`` set to a node's fully qualified name (the graph sets
``/multicam/policy_node``), a driver's command subscriptions are
:class:`~multicam_sim.nodes.sender.SenderSubscription`\\ s and every command's publisher GID
is looked up in a cache of the cmd topics' publishers: the GIDs of the allowed node's
endpoints are obeyed, those of any other node are counted (``foreign_source``) and
dropped. The graph is queried only for a GID the cache does not know (a new or
restarted publisher), never per message. A publisher whose node name discovery has not
delivered yet is neither: its commands wait (at most ``MAX_PENDING``) and are re-checked on
the driver's tick. An empty ``command_source`` accepts any publisher (plain subscriptions,
the bare ``ros2 run`` default).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile

from multicam_common.errors import ParameterError
from multicam_common.ros.runtime import InputGuard
from multicam_sim.nodes.sender import SenderSubscription

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name for an endpoint whose node is not known yet
MAX_PENDING = 32  # commands from not-yet-named publishers kept for a re-check


def split_node_name(command_source: str) -> tuple[str, str]:
    """``"/multicam/policy_node"`` -> ``("/multicam", "policy_node")``."""
    namespace, _, name = command_source.rpartition("/")
    if not command_source.startswith("/") or not name:
        raise ParameterError(
            f"parameter command_source={command_source!r} must be a fully qualified node name "
            "such as /multicam/policy_node, or '' (accept any publisher)"
        )
    return namespace or "/", name


class CommandSource:
    """The command subscriptions of one driver, obeying only ``command_source``."""

    def __init__(self, node: Node, command_source: str, guard: InputGuard) -> None:
        self.node, self.command_source, self.guard = node, command_source, guard
        self.expected = split_node_name(command_source) if command_source else None
        self.topics: list[str] = []
        self.subscriptions: list[SenderSubscription] = []
        self.allowed: set[bytes] = set()
        self.foreign: dict[bytes, str] = {}  # GID -> the node it belongs to
        self.pending: list[tuple[str, Any, bytes, Callable[[Any], None]]] = []
        self.lookups = 0  # graph queries (cache misses)

    @property
    def accepts_any(self) -> bool:
        return self.expected is None

    def subscribe(
        self, kind: type, topic: str, qos: QoSProfile, callback: Callable[[Any], None]
    ) -> None:
        """``callback(message)`` (already guarded) for the commands ``topic`` may obey."""
        if self.accepts_any:
            self.node.create_subscription(kind, topic, callback, qos)
            return
        self.topics.append(topic)
        self.subscriptions.append(
            SenderSubscription(
                self.node, kind, topic, qos, lambda m, gid: self.admit(topic, m, gid, callback)
            )
        )

    def admit(self, topic: str, message: Any, gid: bytes, callback: Callable[[Any], None]) -> None:
        """Obey, drop (counted) or hold back one command by its publisher."""
        if gid in self.allowed:
            callback(message)
        elif gid in self.foreign or self.refresh(gid):
            self.verdict(topic, message, gid, callback)
        elif len(self.pending) < MAX_PENDING:
            self.pending.append((topic, message, gid, callback))
        else:
            self.guard.reject(topic, "unknown_source", "its publisher's node is not known yet")

    def verdict(
        self, topic: str, message: Any, gid: bytes, callback: Callable[[Any], None]
    ) -> None:
        if gid in self.allowed:
            callback(message)
        else:
            detail = f"from {self.foreign[gid]} (command_source is {self.command_source})"
            self.guard.reject(topic, "foreign_source", detail)

    def refresh(self, gid: bytes) -> bool:
        """Re-read the cmd topics' publishers; True once ``gid``'s node is known."""
        self.lookups += 1
        for topic in self.topics:
            for endpoint in self.node.get_publishers_info_by_topic(topic):
                key = bytes(endpoint.endpoint_gid)
                node = (endpoint.node_namespace, endpoint.node_name)
                if node == self.expected:
                    self.allowed.add(key)
                elif endpoint.node_name != UNKNOWN_NODE:
                    self.foreign[key] = "/".join(node).replace("//", "/")
        return gid in self.allowed or gid in self.foreign

    def retry_pending(self) -> None:
        """On the driver's tick: decide the commands held back for an unnamed publisher."""
        if not self.pending:
            return
        waiting, self.pending = self.pending, []
        self.refresh(waiting[0][2])
        for topic, message, gid, callback in waiting:
            if gid in self.allowed or gid in self.foreign:
                self.verdict(topic, message, gid, callback)
            else:
                self.pending.append((topic, message, gid, callback))

    def values(self) -> dict[str, str]:
        """What the driver's diagnostics report about the check."""
        if self.accepts_any:
            return {"command_source": "any"}
        return {"command_source": self.command_source, "command_source_lookups": str(self.lookups)}

    def destroy(self) -> None:
        for subscription in self.subscriptions:
            subscription.destroy()
        self.subscriptions.clear()
