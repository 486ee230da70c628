"""``multicam lifecycle NODE [ACTION ...]``: a managed node's lifecycle from the command line.

For users with ROS from PyPI only (no ``ros2 lifecycle``); it calls the node's standard
``~/get_state``, ``~/get_available_transitions`` and ``~/change_state`` services::

    multicam lifecycle /multicam/magnet_driver_2 get
    multicam lifecycle magnet_driver_2 deactivate          # a bare name is under /multicam
    multicam lifecycle magnet_driver_2 activate get        # several actions, in order

``get`` prints the state and the transitions available from it; ``configure``,
``activate``, ``deactivate``, ``cleanup`` and ``shutdown`` request that transition and print
the state it ended in. The domain: ``--domain-id``, else ``ROS_DOMAIN_ID``; DDS on this host
unless ``ROS_AUTOMATIC_DISCOVERY_RANGE`` says otherwise. Exit status 0; 1 if the node
refused a transition; 2 if it is not reached within ``--timeout``.
"""

from __future__ import annotations

import argparse
import os
import sys

from multicam_bringup.errors import MulticamBringupError
from multicam_common.errors import EXIT_FAILED

ACTIONS = ("get", "configure", "activate", "deactivate", "cleanup", "shutdown")


class LifecycleCommandError(MulticamBringupError, RuntimeError):
    """An unknown action, or a node that is not reached or does not answer in time."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "lifecycle",
        help="get or change the lifecycle state of a managed node (the magnet drivers)",
        description="Call a managed node's standard lifecycle services (what `ros2 lifecycle` "
        "does, for installs without the ros2 command line).",
    )
    parser.add_argument("node", help="node name, e.g. /multicam/magnet_driver_1 or magnet_driver_1")
    parser.add_argument(
        "actions",
        nargs="*",
        metavar="ACTION",
        help=f"one or more of {', '.join(ACTIONS)}, done in order (default: get)",
    )
    parser.add_argument(
        "--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID)"
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="wait this long for the node and each answer (default: 10)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from multicam_common import topics

    target = args.node if args.node.startswith("/") else f"{topics.NAMESPACE}/{args.node}"
    actions = args.actions or ["get"]
    unknown = [action for action in actions if action not in ACTIONS]
    if unknown:
        raise LifecycleCommandError(f"unknown action {unknown[0]!r}; one of {', '.join(ACTIONS)}")
    from multicam_bringup.launcher import (
        SMALL_SEGMENT_MB,
        fastdds_profile,
        this_process_on_the_graph_s_dds,
    )

    with this_process_on_the_graph_s_dds(fastdds_profile(SMALL_SEGMENT_MB), args.domain_id):
        return call_the_services(target, actions, args.timeout)


def call_the_services(target: str, actions: list[str], timeout: float) -> int:
    """Do ``actions`` on ``target``'s lifecycle services; print each state reached.

    Returns EXIT_FAILED when the node refuses a transition.

    Raises:
        LifecycleCommandError: the node is not reached, or does not answer, in ``timeout``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from multicam_common.ros.lifecycle import LifecycleClient, wait_for

    context = Context()
    rclpy.init(context=context)
    node = Node(f"multicam_lifecycle_{os.getpid()}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        client = LifecycleClient(node, target)
        if not wait_for(executor, client.ready, timeout):
            domain = os.environ.get("ROS_DOMAIN_ID", "0")
            raise LifecycleCommandError(
                f"{target} has no lifecycle services on domain {domain} (waited {timeout:g} s)"
            )
        for action in actions:
            answer = client.get_state() if action == "get" else client.change_state(action)
            if not wait_for(executor, answer.done, timeout):
                raise LifecycleCommandError(f"{target} did not answer {action}")
            if action != "get" and not answer.result().success:
                print(
                    f"multicam lifecycle: {target} refused {action} (see its diagnostics)",
                    file=sys.stderr,
                )
                return EXIT_FAILED
            state, transitions = client.get_state(), client.available_transitions()
            done = (state, transitions)
            wait_for(executor, lambda done=done: all(f.done() for f in done), timeout)
            current = state.result().current_state
            possible = sorted(
                {t.transition.label for t in transitions.result().available_transitions}
            )
            print(f"{target}: {current.label} [{current.id}]; transitions: {', '.join(possible)}")
        return 0
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
