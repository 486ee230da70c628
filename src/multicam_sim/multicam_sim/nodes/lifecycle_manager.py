"""lifecycle_manager: brings managed nodes (the magnet drivers) through their transitions.

Every starter of the graph (``multicam run``, ``--compose``, the launch file and
docker/compose.yaml) starts the drivers with ``autostart:=false`` and this node with their
names: it takes every node through ``configure``, then every node through ``activate``
(``transitions``), over the standard ``~/get_state`` and ``~/change_state`` services, each
once the node's services are up. A node already in a transition's goal state is left as it
is. Then it stays up, idle, until stopped. A node that refuses a transition, or whose
services are not up within ``service_timeout_s``, ends the manager with status 1 and the
node's reason (its last error on /rosout).
"""

from __future__ import annotations

import time
from typing import Any

from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.task import Future

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros.lifecycle import GOALS, TRANSITIONS, LifecycleClient
from multicam_common.ros.params import Param, declare_table
from multicam_common.ros.runtime import NodeFailure, run_node

PARAMETERS = (
    Param("node_names", [""], "managed nodes, fully qualified, in order"),
    Param("transitions", ["configure", "activate"], "what each node goes through, in order"),
    Param("service_timeout_s", 30.0, "wait this long for a node", (0.1, 3600.0), read_only=False),
)
# A node in one of these states needs no such transition any more.
DONE_IN = {
    "configure": {"inactive", "active"},
    "activate": {"active"},
    "deactivate": {"inactive", "unconfigured"},
    "cleanup": {"unconfigured"},
    "shutdown": {"finalized"},
}
REASON_WAIT_S = 2.0  # how long a refusal waits for the node's reason on /rosout
# A request unanswered this long is asked again, by the state first: a node's answer is lost
# when it goes out before the node has discovered the manager's reader (rmw times it out).
ANSWER_TIMEOUT_S = 3.0


class LifecycleManager(Node):
    """Takes ``node_names`` through ``transitions``, in order (module docstring)."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__("lifecycle_manager", namespace=topics.NAMESPACE, **node_options)
        parameters = declare_table(self, PARAMETERS)
        names, transitions = parameters["node_names"], parameters["transitions"]
        self.timeout_s = parameters["service_timeout_s"]
        self.names = [name for name in names if name]
        if not self.names or not all(name.startswith("/") for name in self.names):
            raise ParameterError(f"parameter node_names={names!r}: fully qualified node names")
        if not set(transitions) <= set(TRANSITIONS):
            raise ParameterError(
                f"parameter transitions={transitions!r}: each one of " + ", ".join(TRANSITIONS)
            )
        self.plan = [(label, name) for label in transitions for name in self.names]
        self.lifecycle_clients = {name: LifecycleClient(self, name) for name in self.names}
        self.errors: dict[str, str] = {}  # logger name -> its newest error
        self.create_subscription(Log, "/rosout", self.on_log, 100)
        self.finished = Future()  # done only if a node refuses (success: stay up)
        self.pending: tuple[str, Future, float] | None = None  # ("get" | "change", request, sent)
        self.since = time.monotonic()
        self.refused: tuple[str, float] | None = None  # (what, when)
        self.timer = self.create_timer(0.05, self.advance)

    def on_log(self, message: Log) -> None:
        if message.level >= Log.ERROR:
            self.errors[message.name] = message.msg

    def advance(self) -> None:
        """One step of the plan: wait for the services, ask the state, request the change."""
        if self.refused is not None:
            self.give_up()
            return
        if not self.plan:
            self.timer.cancel()
            self.get_logger().info(f"brought up {', '.join(self.names)}")
            return
        label, name = self.plan[0]
        client = self.lifecycle_clients[name]
        now = time.monotonic()
        if self.pending is None:
            if client.ready():
                self.send("get", client.get_state(), now)
            elif now - self.since > self.timeout_s:
                self.fail(f"{name}: no lifecycle services within {self.timeout_s:g} s")
            return
        kind, future, sent = self.pending
        if not future.done():
            if now - sent > ANSWER_TIMEOUT_S:
                self.get_logger().warning(f"{name}: no answer to {kind} in {ANSWER_TIMEOUT_S:g} s")
                self.pending = None  # the next tick asks the state again
            if now - self.since > self.timeout_s:
                self.fail(f"{name}: no answer to {label} within {self.timeout_s:g} s")
            return
        self.pending = None
        state = future.result().current_state.label if kind == "get" else ""
        if kind == "get" and state.endswith("ing"):  # a transition still running: ask again
            return
        if kind == "get" and state not in DONE_IN[label]:
            self.send("change", client.change_state(label), now)
        elif kind == "change" and not future.result().success:
            self.refused = (f"{name} refused {label}", time.monotonic())
        else:
            self.plan.pop(0)
            self.since = time.monotonic()
            self.get_logger().info(f"{name}: {GOALS[label]}")
            self.advance()  # the next step now, not at the next tick

    def send(self, kind: str, request: Future, now: float) -> None:
        """Wait for ``request``; its answer takes the next step at once (the timer's
        ticks, 50 ms apart, are for what has no answer to wait for: services, timeouts)."""
        self.pending = (kind, request, now)
        request.add_done_callback(lambda done: self.advance() if self.pending else None)

    def give_up(self) -> None:
        """End with the refusal and the node's reason, once /rosout has it (or soon)."""
        what, when = self.refused
        name = self.plan[0][1]
        reason = self.errors.get(name.strip("/").replace("/", "."))
        if reason is None and time.monotonic() - when < REASON_WAIT_S:
            return
        self.fail(f"{what}: {reason or 'no reason on /rosout'}")

    def fail(self, message: str) -> None:
        self.timer.cancel()
        if not self.finished.done():
            self.finished.set_exception(NodeFailure(message))


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_sim lifecycle_manager --ros-args -p node_names:=[...]``."""
    return run_node(LifecycleManager, args)


if __name__ == "__main__":
    raise SystemExit(main())
