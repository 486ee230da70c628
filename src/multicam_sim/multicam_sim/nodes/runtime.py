"""``main()`` of every multicam node: init, spin until done or interrupted, shut down.

A node may finish on its own (the sim after the last frame, the metrics node once it has
written its summary) by completing its ``finished`` future; it then waits until every
reliable reader has acknowledged what it published, so nothing is lost by exiting.
Otherwise it spins until SIGINT / SIGTERM. A :class:`~multicam_sim.nodes.params.ParameterError`
or another named start-up error is printed as one line and the process exits with status 2.

The executor is rclpy's ``EventsExecutor`` (docs/performance.md: it cuts the graph's CPU per
frame several-fold against ``SingleThreadedExecutor``), or the latter with
``MULTICAM_EXECUTOR=single``. In the pinned rclpy 7.1.6 the EventsExecutor's ``spin()`` and
``spin_until_future_complete()`` without a timeout never run a callback: they busy-wait in
C++ and ignore SIGINT (that is what hung a lockstep graph when it was first swapped in).
So every node spins here with :func:`spin_until`, ``spin_once`` calls with a finite timeout.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future

from multicam_sim.config import ConfigError
from multicam_sim.nodes.params import ParameterError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_PARAMETER = 2
ACK_TIMEOUT = Duration(seconds=5.0)
STARTUP_ERRORS: tuple[type[Exception], ...] = (ParameterError, ConfigError)
EXECUTORS = ("events", "single")
SPIN_PERIOD_S = 0.25  # spin_once's wait when nothing happens (a bound, not a poll rate)


def make_executor() -> Executor:
    """The executor ``MULTICAM_EXECUTOR`` names (``events``, the default, or ``single``)."""
    name = os.environ.get("MULTICAM_EXECUTOR", "events")
    if name not in EXECUTORS:
        raise ParameterError(f"MULTICAM_EXECUTOR={name!r} must be one of {EXECUTORS}")
    return EventsExecutor() if name == "events" else SingleThreadedExecutor()


def spin_until(executor: Executor, done: Callable[[], bool] = lambda: False) -> None:
    """Run callbacks until ``done()`` or the context shuts down (SIGINT, SIGTERM)."""
    while rclpy.ok() and not done():
        executor.spin_once(timeout_sec=SPIN_PERIOD_S)


class NodeFailure(RuntimeError):
    """A node could not go on (a lockstep timeout, an inconsistent message, ...)."""


def run_node(make_node: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin it, and return the process exit status.

    The node's optional ``finished`` attribute (an :class:`rclpy.task.Future`) ends the
    spin when it completes; its result, if an exception, is reported as a failure.
    """
    rclpy.init(args=list(sys.argv if args is None else args))
    node: Node | None = None
    try:
        try:
            node = make_node()
            executor = make_executor()
        except STARTUP_ERRORS as error:
            print(f"error: {error}", file=sys.stderr)
            return EXIT_BAD_PARAMETER
        executor.add_node(node)
        finished: Future | None = getattr(node, "finished", None)
        if finished is None:
            spin_until(executor)
        else:
            spin_until(executor, finished.done)
            if not finished.done():  # interrupted
                return EXIT_OK
            if finished.exception() is not None:
                node.get_logger().error(str(finished.exception()))
                return EXIT_FAILED
            for publisher in node.publishers:  # reliable readers (the recorder) get it all
                publisher.wait_for_all_acked(ACK_TIMEOUT)
        return EXIT_OK
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_OK
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
