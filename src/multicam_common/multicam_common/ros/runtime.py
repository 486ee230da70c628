"""``main()`` of every multicam node: init, spin until done or interrupted, shut down.

A node may finish on its own (the sim after the last frame, the metrics node once it has
written its summary) by completing its ``finished`` future; it then waits until every
reliable reader has acknowledged what it published, so nothing is lost by exiting.
Otherwise it spins until SIGINT / SIGTERM. A :class:`~multicam_common.errors.ParameterError`
or another named start-up error is printed as one line and the process exits with status 2.

The executor is rclpy's ``EventsExecutor`` (docs/performance.md: it cuts the graph's CPU per
frame several-fold against ``SingleThreadedExecutor``), or the latter with
``MULTICAM_EXECUTOR=single``. In the pinned rclpy 7.1.6 the EventsExecutor's ``spin()`` and
``spin_until_future_complete()`` without a timeout never run a callback: they busy-wait in
C++ and ignore SIGINT (that is what hung a lockstep graph when it was first swapped in).
So every node spins here with :func:`spin_until`, ``spin_once`` calls with a finite timeout.

:class:`InputGuard` is how a node survives bad input: every subscription callback is
wrapped, and a message that is malformed (a ``ConversionError``, an ``ObservationError``,
any ``ValueError`` ...), in the wrong ``frame_id``, non-finite or out of range becomes a
counted rejection (``input_rejected_<topic>_<reason>`` on /diagnostics, a throttled warning in
the log) and the node goes on.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from multicam_common.errors import MulticamError, ParameterError, StartupError
from multicam_common.ros.convert import diagnostic_array
from multicam_common.ros.params import warn_unknown_parameters
from multicam_common.signals import stop_requested

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_PARAMETER = 2
ACK_TIMEOUT = Duration(seconds=5.0)
STARTUP_ERRORS: tuple[type[Exception], ...] = (StartupError,)  # ParameterError, ConfigError
EXECUTORS = ("events", "single")
SPIN_PERIOD_S = 0.25  # spin_once's wait when nothing happens (a bound, not a poll rate)
# glibc mallopt(3) parameters: every block below the mmap threshold comes from the heap,
# and up to the trim threshold of free memory at its top stays mapped.
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 16 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 128 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Let glibc reuse freed blocks instead of handing them back to the OS.

    A node handles ~0.5 MB buffers every frame (a tissue cloud, its bytes, its CDR). By
    default glibc maps such blocks fresh or trims them off the heap once freed, so each
    frame page-faults them in again: ~150 faults a frame in the metrics node, and the
    sim's packing and serialising of a frame took 0.6-0.9 ms instead of 0.26
    (docs/performance.md). Returns False where the C library has no ``mallopt`` (not
    glibc): nothing changes there.
    """
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    if mallopt is None:
        return False
    return bool(
        mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
        and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )


def make_executor() -> Executor:
    """The executor ``MULTICAM_EXECUTOR`` names (``events``, the default, or ``single``)."""
    name = os.environ.get("MULTICAM_EXECUTOR", "events")
    if name not in EXECUTORS:
        raise ParameterError(f"MULTICAM_EXECUTOR={name!r} must be one of {EXECUTORS}")
    return EventsExecutor() if name == "events" else SingleThreadedExecutor()


def spin_until(executor: Executor, done: Callable[[], bool] = lambda: False) -> None:
    """Run callbacks until ``done()`` or the context shuts down."""
    while rclpy.ok() and not done():
        executor.spin_once(timeout_sec=SPIN_PERIOD_S)


class NodeFailure(MulticamError, RuntimeError):
    """A node could not go on (a lockstep timeout, an inconsistent message, ...)."""


def end_with_failure(node: Node, reason: str, spinning: bool = True) -> None:
    """End ``node`` (one with a ``finished`` future) with ``reason``: :func:`run_nodes`
    logs it as one error line and exits with status 1. After the spin (``spinning``
    False, or the future already done) the reason is logged here instead."""
    if spinning and not node.finished.done():
        node.finished.set_exception(NodeFailure(reason))
    else:
        node.get_logger().error(reason)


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


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin it, and return the process exit status (:func:`run_nodes`)."""
    return run_nodes([make_node], args)


def run_nodes(makers: Sequence[Callable[[], Node]], args: Sequence[str] | None = None) -> int:
    """Create the nodes (one process, one executor), spin them, return the exit status.

    A node's optional ``finished`` attribute (an :class:`rclpy.task.Future`) marks work that
    ends: the spin ends once every such future is done (if none has one, at SIGINT /
    SIGTERM); an exception in one is reported as a failure (status 1). Several nodes in
    one process are ``multicam run --compose`` (docs/performance.md).
    """
    keep_freed_memory()
    with stop_requested() as stop:
        return _run_nodes(makers, args, stop)


def _run_nodes(makers: Sequence[Callable[[], Node]], args: Sequence[str] | None, stop) -> int:
    # rclpy's own SIGINT / SIGTERM handler would shut the context down while callbacks
    # still run (a timer then publishing into it logs a FATAL traceback): the spin stops
    # on ``stop`` instead, and the nodes and the context go down after it, in order.
    rclpy.init(
        args=list(sys.argv if args is None else args),
        signal_handler_options=SignalHandlerOptions.NO,
    )
    nodes: list[Node] = []
    try:
        try:
            for make_node in makers:
                nodes.append(make_node())
                warn_unknown_parameters(nodes[-1])
            executor = make_executor()
        except STARTUP_ERRORS as error:
            print(f"error: {error}", file=sys.stderr)
            return EXIT_BAD_PARAMETER
        for node in nodes:
            executor.add_node(node)
        ending = [(node, node.finished) for node in nodes if getattr(node, "finished", None)]
        if not ending:
            spin_until(executor, stop.is_set)
            return EXIT_OK
        spin_until(executor, lambda: stop.is_set() or all(f.done() for _, f in ending))
        if not all(finished.done() for _, finished in ending):  # interrupted
            return EXIT_OK
        failures = [(node, f.exception()) for node, f in ending if f.exception() is not None]
        for node, error in failures:
            node.get_logger().error(str(error))
        if failures:
            return EXIT_FAILED
        for node in nodes:
            for publisher in node.publishers:  # reliable readers (the recorder) get it all
                publisher.wait_for_all_acked(ACK_TIMEOUT)
        return EXIT_OK
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_OK
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
