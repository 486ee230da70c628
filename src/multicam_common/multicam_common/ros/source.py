"""Taking a topic's messages from one node only: the publisher check (docs/safety.md).

With a source set to a node's fully qualified name (the drivers' ``command_source`` is
``/multicam/policy_node``, the policy's and the metrics node's ``observation_source``
``/multicam/sim_node``), the node's subscriptions are
:class:`~multicam_common.ros.sender.SenderSubscription`\\ s and every message's publisher
GID is looked up in a cache of the topics' publishers: the GIDs of the allowed node's
endpoints are taken, those of any other node are counted (``foreign_source``) and
dropped. The graph is queried only for a GID the cache does not know (a new or
restarted publisher), never per message. A publisher whose node name discovery has not
delivered yet is neither: its messages wait (at most ``MAX_PENDING``) and are re-checked
by :meth:`PublisherCheck.retry_pending` (the node's timer, or its next message, which
waits behind them: a publisher's messages are taken in the order they came). An empty
source accepts any publisher (plain subscriptions, the bare ``ros2 run`` default).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile

from multicam_common.errors import ParameterError
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.qos import message_type, topic_qos
from multicam_common.ros.sender import SenderSubscription

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name for an endpoint whose node is not known yet
MAX_PENDING = 256  # messages from not-yet-named publishers kept for a re-check (a few s of a graph)


def split_node_name(source: str, parameter: str = "command_source") -> tuple[str, str]:
    """``"/multicam/policy_node"`` -> ``("/multicam", "policy_node")``.

    Raises:
        ParameterError: not a fully qualified node name (names ``parameter``).
    """
    namespace, _, name = source.rpartition("/")
    if not source.startswith("/") or not name:
        raise ParameterError(
            f"parameter {parameter}={source!r} must be a fully qualified node name "
            "such as /multicam/policy_node, or '' (accept any publisher)"
        )
    return namespace or "/", name


class PublisherCheck:
    """A node's subscriptions that take messages only from the node ``source`` names.

    Args:
        node: the subscribing node.
        source: the allowed publisher's fully qualified node name ('' = any publisher).
        guard: counts what is dropped (``foreign_source``, ``unknown_source``).
        parameter: the node parameter that holds ``source`` (error messages, diagnostics).
        retry_s: with a source, re-check held-back messages on a timer of this period
            (None: the node calls :meth:`retry_pending` itself, as the driver does on its
            tick).
    """

    def __init__(
        self,
        node: Node,
        source: str,
        guard: InputGuard,
        parameter: str = "command_source",
        retry_s: float | None = None,
    ) -> None:
        self.node, self.command_source, self.guard = node, source, guard
        self.parameter = parameter
        timed = bool(source) and retry_s is not None
        self.retry_timer = node.create_timer(retry_s, self.retry_pending) if timed else None
        self.expected = split_node_name(source, parameter) if source else None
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
        self,
        kind: type,
        topic: str,
        qos: QoSProfile,
        callback: Callable[[Any], None],
        raw: bool = False,
    ) -> Any:
        """``callback(message)`` (already guarded) for the messages of ``topic`` to take
        (``raw``: their CDR bytes); the subscription (for :meth:`unsubscribe`)."""
        if self.accepts_any:
            return self.node.create_subscription(kind, topic, callback, qos, raw=raw)
        self.topics.append(topic)
        self.subscriptions.append(
            SenderSubscription(
                self.node,
                kind,
                topic,
                qos,
                lambda m, gid: self.admit(topic, m, gid, callback),
                raw,
            )
        )
        return self.subscriptions[-1]

    def subscribe_topic(
        self,
        topic: str,
        callback: Callable[[Any], None],
        newest_only: bool = False,
        raw: bool = False,
    ) -> Any:
        """:meth:`subscribe` to the graph topic ``topic`` (its type, its QoS in the guard's
        mode), ``callback`` guarded (``raw``: handed the CDR bytes)."""
        qos = topic_qos(topic, self.guard.mode, newest_only=newest_only)
        callback = self.guard.wrap(topic, callback)
        return self.subscribe(message_type(topic), topic, qos, callback, raw)

    def admit(self, topic: str, message: Any, gid: bytes, callback: Callable[[Any], None]) -> None:
        """Take, drop (counted) or hold back one message by its publisher. A publisher's
        messages keep their order: while some of its messages are held back, a new one
        waits behind them, and all are decided together once its node is known (a
        lockstep frame 0 held back while frame 1 went ahead would never be paired)."""
        if any(gid == held for _, _, held, _ in self.pending):
            self.hold(topic, message, gid, callback)
            self.retry_pending()
        elif gid in self.allowed:
            callback(message)
        elif gid in self.foreign or self.refresh(gid):
            self.verdict(topic, message, gid, callback)
        else:
            self.hold(topic, message, gid, callback)

    def hold(self, topic: str, message: Any, gid: bytes, callback: Callable[[Any], None]) -> None:
        """Keep a message of a publisher whose node is not known yet (at most MAX_PENDING)."""
        if len(self.pending) < MAX_PENDING:
            self.pending.append((topic, message, gid, callback))
        else:
            self.guard.reject(topic, "unknown_source", "its publisher's node is not known yet")

    def verdict(
        self, topic: str, message: Any, gid: bytes, callback: Callable[[Any], None]
    ) -> None:
        if gid in self.allowed:
            callback(message)
        else:
            detail = f"from {self.foreign[gid]} ({self.parameter} is {self.command_source})"
            self.guard.reject(topic, "foreign_source", detail)

    def refresh(self, gid: bytes) -> bool:
        """Re-read the topics' publishers; True once ``gid``'s node is known."""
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
        """On the node's timer: decide the messages held back for an unnamed publisher."""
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
        """What the node's diagnostics report about the check."""
        if self.accepts_any:
            return {self.parameter: "any"}
        return {self.parameter: self.command_source, f"{self.parameter}_lookups": str(self.lookups)}

    def destroy(self) -> None:
        for subscription in self.subscriptions:
            subscription.destroy()
        self.subscriptions.clear()
