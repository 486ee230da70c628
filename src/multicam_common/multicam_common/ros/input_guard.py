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
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node

from multicam_common.errors import MulticamError
from multicam_common.ros.convert import diagnostic_array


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
    """

    def __init__(self, node: Node, diagnostics_publisher: Any | None = None) -> None:
        self.node = node
        self.rejected: Counter = Counter()
        self._publisher = diagnostics_publisher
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

    def publish(self) -> None:
        """The rejection counts on /diagnostics (WARN once anything was rejected)."""
        if not self.rejected:
            return
        if self._publisher is None:
            from multicam_common import topics
            from multicam_common.ros.qos import topic_qos

            self._publisher = self.node.create_publisher(
                DiagnosticArray, topics.DIAGNOSTICS, topic_qos(topics.DIAGNOSTICS)
            )
        self._published_at = time.monotonic()
        name = f"{self.node.get_fully_qualified_name()}: input"
        total = sum(self.rejected.values())
        self._publisher.publish(
            diagnostic_array(
                self.node, name, DiagnosticStatus.WARN, f"{total} messages rejected", self.values()
            )
        )
