"""Which publisher a magnet driver obeys: the ``command_source`` check (docs/safety.md).

With ``command_source`` set to a node's fully qualified name (the graph sets
``/multicam/policy_node``), a driver obeys the commands of that node only; those of any
other node are counted (``foreign_source``) and dropped. The check itself is
:class:`multicam_common.ros.source.PublisherCheck` (by publisher GID, cached); an empty
``command_source`` accepts any publisher (the bare ``ros2 run`` default).
"""

from __future__ import annotations

from rclpy.node import Node

from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.source import PublisherCheck, split_node_name

__all__ = ["CommandSource", "split_node_name"]


class CommandSource(PublisherCheck):
    """The command subscriptions of one driver, obeying only ``command_source``."""

    def __init__(self, node: Node, command_source: str, guard: InputGuard) -> None:
        super().__init__(node, command_source, guard, parameter="command_source")
