"""How a node survives bad input (docs/safety.md).

Every subscription callback is wrapped by :class:`InputGuard`: a message that is malformed
(a ``ConversionError``, an ``ObservationError``, any ``ValueError`` ...), in the wrong
``frame_id``, non-finite or out of range becomes a counted rejection
(``input_rejected_<topic>_<reason>`` on /diagnostics, a throttled warning in the log) and
the node goes on.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node

from multicam_common.errors import MulticamError
from multicam_common.ros.diagnostics import WARN, Diagnostics, diagnostic_status
from multicam_common.ros.qos import message_type, topic_qos


class BadInput(MulticamError, ValueError):
    """A message a node cannot use: wrong frame_id, non-finite or out of range (a reason)."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason = reason


# What a callback may raise on a message it cannot use (ConversionError, ObservationError
# and BadInput are ValueErrors); anything else is a bug and still ends the node.
BAD_INPUT_ERRORS: tuple[type[Exception], ...] = (
    ValueError,
    KeyError,
    IndexError,
    TypeError,
    ArithmeticError,
)
LOG_EVERY = 100  # after the first warning of a kind, one per this many


def check_frame_id(message: Any, expected: str) -> None:
    """Raise :class:`BadInput` unless ``message.header.frame_id`` is ``expected``."""
    frame_id = message.header.frame_id
    if frame_id != expected:
        raise BadInput("frame_id", f"frame_id {frame_id!r}, expected {expected!r}")


def check_finite(values: Any, what: str, limit: float = np.inf) -> np.ndarray:
    """``values`` as a float array; :class:`BadInput` if non-finite or beyond ``limit``."""
    array = np.asarray(values, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise BadInput("not_finite", f"{what} is not finite: {array.tolist()}")
    if np.any(np.abs(array) > limit):
        raise BadInput("out_of_range", f"{what} {array.tolist()} is beyond +-{limit:g}")
    return array


class InputGuard:
    """Wraps a node's subscription callbacks so that bad input is counted, not fatal.

    Rejections are counted per topic and reason and published on /diagnostics (at most
    once a second, as ``<node>: input``); the first of each kind is logged, then one in
    :data:`LOG_EVERY`.

    Args:
        node: the guarded node.
        diagnostics: the node's /diagnostics writer (None: one of its own, created at the
            first rejection).
        mode: the node's mode (the QoS of what :meth:`subscribe` subscribes to).
    """

    def __init__(
        self, node: Node, diagnostics: Diagnostics | None = None, mode: str = "lockstep"
    ) -> None:
        self.node, self.mode = node, mode
        self.rejected: Counter = Counter()
        self.diagnostics = diagnostics or Diagnostics(node, lazy=True)
        self._published_at = 0.0
        self._timer = None

    def wrap(self, topic: str, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        """``callback`` with bad input turned into a counted rejection."""

        def guarded(message: Any) -> None:
            try:
                callback(message)
            except BAD_INPUT_ERRORS as error:
                self.reject(topic, getattr(error, "reason", type(error).__name__), str(error))

        return guarded

    def subscribe(self, topic: str, callback: Callable[[Any], None]) -> Any:
        """A guarded subscription to the graph topic ``topic`` (its type and QoS)."""
        kind, qos = message_type(topic), topic_qos(topic, self.mode)
        return self.node.create_subscription(kind, topic, self.wrap(topic, callback), qos)

    def reject(self, topic: str, reason: str, detail: str) -> None:
        """Count one rejected message of ``topic``."""
        key = f"{topic.strip('/').replace('/', '_')}_{reason}"
        self.rejected[key] += 1
        count = self.rejected[key]
        if count == 1 or count % LOG_EVERY == 0:
            self.node.get_logger().warning(
                f"rejected a message on {topic} ({reason}, {count} so far): {detail}"
            )
        if self._timer is None:
            self._timer = self.node.create_timer(1.0, self.publish)
        if time.monotonic() - self._published_at >= 1.0:
            self.publish()

    def values(self) -> dict[str, str]:
        """``input_rejected_total`` and one ``input_rejected_<topic>_<reason>`` per kind."""
        return {
            "input_rejected_total": str(sum(self.rejected.values())),
            **{f"input_rejected_{key}": str(n) for key, n in sorted(self.rejected.items())},
        }

    def status(self) -> DiagnosticStatus:
        """The rejection counts as one WARN status, ``<node>: input``."""
        total = sum(self.rejected.values())
        name = f"{self.node.get_fully_qualified_name()}: input"
        return diagnostic_status(name, WARN, f"{total} messages rejected", self.values())

    def publish(self) -> None:
        """The rejection counts on /diagnostics (once anything was rejected)."""
        if not self.rejected:
            return
        self._published_at = time.monotonic()
        self.diagnostics.publish(self.status())
