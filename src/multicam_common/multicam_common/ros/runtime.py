"""``main()`` of every multicam node: init, spin until done or interrupted, shut down.

A node may finish on its own (the sim after the last frame, the metrics node once it has
written its summary) by completing its ``finished`` future; it then waits until every
reliable reader has acknowledged what it published, so nothing is lost by exiting.
Otherwise it spins until SIGINT / SIGTERM. A :class:`~multicam_common.errors.ParameterError`
or another named start-up error is printed as one line and the process exits with status 2.

The executor and the spin loop are :mod:`multicam_common.ros.executor`'s, bad input
:mod:`multicam_common.ros.input_guard`'s, the process memory :mod:`multicam_common.ros.memory`'s.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from multicam_common.errors import (
    EXIT_ERROR,
    EXIT_FAILED,
    EXIT_OK,
    MulticamError,
    StartupError,
)
from multicam_common.files import write_json_file
from multicam_common.ros.executor import make_executor, spin_until
from multicam_common.ros.memory import keep_freed_memory
from multicam_common.ros.params import warn_unknown_parameters
from multicam_common.ros.study_follower import DONE
from multicam_common.signals import stop_requested

EXIT_BAD_PARAMETER = EXIT_ERROR
ACK_TIMEOUT = Duration(seconds=5.0)
STARTUP_ERRORS: tuple[type[Exception], ...] = (StartupError,)  # ParameterError, ConfigError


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


def end_episode(
    node: Node,
    result: dict[str, Any],
    path: str = "",
    study: Any | None = None,
    exit_when_done: bool = True,
    spinning: bool = True,
) -> bool:
    """The node's part of an episode is over: ``result`` is written to ``path`` (JSON, if
    a path is given), then a study graph's episode is reported ``done`` (``study``: the
    node's :class:`~multicam_common.ros.study_follower.StudyFollower`), or else, with
    ``exit_when_done``, ``node.finished`` completes with ``result``. A failed write ends
    the node (:func:`end_with_failure`) instead. Returns whether the write succeeded."""
    if path and (problem := write_json_file(path, result)):
        end_with_failure(node, problem, spinning)
        return False
    if study is not None:
        study.report(DONE)
    elif exit_when_done:
        node.finished.set_result(result)
    return True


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
    executor = None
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
    finally:  # each entity is gone at once, not when Python collects it
        if executor is not None:
            executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
