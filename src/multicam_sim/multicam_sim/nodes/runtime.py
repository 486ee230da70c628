"""``main()`` of every multicam node: init, spin until done or interrupted, shut down.

A node may finish on its own (the sim after the last frame, the metrics node once it has
written its summary) by completing its ``finished`` future; it then waits until every
reliable reader has acknowledged what it published, so nothing is lost by exiting.
Otherwise it spins until SIGINT / SIGTERM. A :class:`~multicam_sim.nodes.params.ParameterError`
or another named start-up error is printed as one line and the process exits with status 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future

from multicam_sim.config import ConfigError
from multicam_sim.nodes.params import ParameterError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_PARAMETER = 2
ACK_TIMEOUT = Duration(seconds=5.0)
STARTUP_ERRORS: tuple[type[Exception], ...] = (ParameterError, ConfigError)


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
        except STARTUP_ERRORS as error:
            print(f"error: {error}", file=sys.stderr)
            return EXIT_BAD_PARAMETER
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        finished: Future | None = getattr(node, "finished", None)
        if finished is None:
            executor.spin()
        else:
            executor.spin_until_future_complete(finished)
            if finished.done() and finished.exception() is not None:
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
