"""Several multicam nodes in one process, one executor (``multicam run --compose``).

    python -m multicam_bringup.container '[{"module": "multicam_sim.nodes.sim_node",
                                            "ros_args": ["--ros-args", "-r", "__node:=sim_node"]}]'

Each member is the node class its module defines, built with its own ``--ros-args`` (name
and parameters; the process's global arguments are not used), so it behaves as it does in a
process of its own: the same topics and QoS over DDS, the same results. What changes is
cost: messages between members stay in one process, and one thread runs them all, so the
lockstep frame (sim -> policy -> drivers -> sim) crosses no process boundary
(docs/performance.md). The container exits once every member with work that ends (the sim)
has finished, with :func:`multicam_common.ros.runtime.run_nodes`'s exit statuses.
"""

from __future__ import annotations

import importlib
import json
import sys
from collections.abc import Callable

from multicam_bringup.errors import MulticamBringupError
from multicam_common.ros.runtime import EXIT_BAD_PARAMETER, run_nodes


class ContainerError(MulticamBringupError, ValueError):
    """The member list is malformed or names a module without exactly one node class."""


def node_class(module_name: str) -> type:
    """The one rclpy ``Node`` subclass that ``module_name`` defines."""
    from rclpy.node import Node

    module = importlib.import_module(module_name)
    classes = [
        value
        for value in vars(module).values()
        if isinstance(value, type) and issubclass(value, Node) and value.__module__ == module_name
    ]
    if len(classes) != 1:
        raise ContainerError(f"module {module_name} defines {len(classes)} node classes, not 1")
    return classes[0]


def makers(members_json: str) -> list[Callable[[], object]]:
    """One constructor per member of the JSON list ``[{"module", "ros_args"}, ...]``."""
    try:
        members = json.loads(members_json)
        specs = [(str(m["module"]), [str(a) for a in m["ros_args"]]) for m in members]
    except (ValueError, KeyError, TypeError) as error:
        message = f"members must be a JSON list of {{module, ros_args}}: {error}"
        raise ContainerError(message) from None
    if not specs:
        raise ContainerError("a container needs at least one member")

    def maker(cls: type, ros_args: list[str]) -> Callable[[], object]:
        return lambda: cls(cli_args=ros_args, use_global_arguments=False)

    return [maker(node_class(module), ros_args) for module, ros_args in specs]


def main(args: list[str] | None = None) -> int:
    """``python -m multicam_bringup.container MEMBERS_JSON``."""
    argv = sys.argv[1:] if args is None else args
    try:
        if len(argv) != 1:
            raise ContainerError("usage: python -m multicam_bringup.container MEMBERS_JSON")
        constructors = makers(argv[0])
    except ContainerError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_PARAMETER
    return run_nodes(constructors, args=[])


if __name__ == "__main__":
    raise SystemExit(main())
