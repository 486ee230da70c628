"""Managed (lifecycle) nodes: guarded transitions, bring-up, and a client of their services.

A :class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode``: it serves the standard
``~/change_state``, ``~/get_state``, ``~/get_available_states`` and
``~/get_available_transitions`` services and publishes ``~/transition_event``, so any
lifecycle tool (``ros2 lifecycle``, nav2's lifecycle manager, ``multicam lifecycle``)
drives it. On top of rclpy it makes sure no transition fails silently:

- a named start-up error (:class:`~multicam_common.errors.StartupError`: a bad parameter,
  a bad config file) fails the transition (FAILURE: the node stays where it was) with
  the reason in :attr:`ManagedNode.problem`, logged and reported;
- any other exception is an error (ERROR): rclpy goes to ErrorProcessing and
  :meth:`ManagedNode.on_error` releases what the node holds and reports the cause; the
  node ends unconfigured;
- an error outside a transition (:meth:`ManagedNode.fail`) takes the same way: the
  node runs the transition out of its state (active: deactivate, inactive: cleanup)
  and fails it into ErrorProcessing.

:class:`LifecycleClient` calls those services of another node (asynchronously, so it works
inside any executor); :func:`wait_for` turns its futures into results for a command line.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rclpy.executors import Executor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.task import Future

from multicam_common.errors import StartupError

TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")
STATES = ("unconfigured", "inactive", "active", "finalized")
# The primary state each transition ends in when it succeeds.
GOALS = {
    "configure": "inactive",
    "activate": "active",
    "deactivate": "inactive",
    "cleanup": "unconfigured",
    "shutdown": "finalized",
}
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR


class TransitionError(StartupError):
    """A managed node refused a transition (the message says which and why)."""


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions cannot fail silently (module docstring).

    Subclasses implement :meth:`configure`, :meth:`activate`, :meth:`deactivate` and
    :meth:`release` (free what configure made; on ``hold=True`` first make the hardware
    hold), and :meth:`report` (publish the state; called after every transition).

    Attributes:
        lifecycle: the primary state the node is in (``unconfigured`` ... ``finalized``).
        problem: why the last transition failed or errored (``None`` once configured).
    """

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.lifecycle = "unconfigured"
        self.problem: str | None = None
        self._error: str | None = None  # an error that the running transition must report
        self._cause: str | None = None  # why the last transition did not succeed, as raised

    # ---- what a subclass implements ----------------------------------------------------
    def configure(self) -> None:
        """Read and check parameters, connect (raise a StartupError for bad input)."""

    def activate(self) -> None:
        """Start the node's work."""

    def deactivate(self) -> None:
        """Stop the node's work (keep what configure made)."""

    def release(self, hold: bool = False) -> None:
        """Free what configure made."""

    def report(self) -> None:
        """Publish the node's state (after every transition)."""

    # ---- the lifecycle callbacks -------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("configure", self.configure)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("activate", self.activate)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("deactivate", self.deactivate)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("cleanup", self.release)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("shutdown", lambda: self.release(hold=True))

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """ErrorProcessing: hold, free everything, report the cause; end unconfigured."""
        try:
            self.release(hold=True)
        except Exception as error:  # what could not be freed is reported, not raised
            self.problem = f"{self.problem}; then releasing failed: {error}"
        self._error = None
        self.lifecycle = "unconfigured"
        self.report()
        return SUCCESS

    def _run(self, label: str, action: Callable[[], None]) -> TransitionCallbackReturn:
        try:
            action()
        except StartupError as error:
            self._cause = str(error)
            self.problem = f"{label} failed: {error}"
            self.get_logger().error(self.problem)
            self.report()
            return FAILURE
        except Exception as error:
            self._error = self._error or f"{label}: {type(error).__name__}: {error}"
        if self._error is not None:
            self._cause = self._error
            self.problem = f"error: {self._error}"
            self.get_logger().error(self.problem)
            return ERROR
        self.lifecycle = GOALS[label]
        if label == "configure":
            self.problem = None
        self.report()
        return SUCCESS

    # ---- outside the transitions -------------------------------------------------------
    def fail(self, cause: str) -> None:
        """An error outside a transition: through ErrorProcessing to unconfigured (hold)."""
        self._error = cause
        if self.lifecycle == "active":
            self.trigger_deactivate()
        elif self.lifecycle == "inactive":
            self.trigger_cleanup()
        else:
            self.problem, self._error = f"error: {cause}", None
            self.get_logger().error(self.problem)
            self.report()

    def bring_up(self) -> None:
        """configure, then activate (the ``autostart`` of ``ros2 run`` users).

        Raises:
            TransitionError: a transition failed; the message is its reason as raised (e.g.
                the bad parameter), the one line a node that is not managed would print.
        """
        for label, trigger in (
            ("configure", self.trigger_configure),
            ("activate", self.trigger_activate),
        ):
            self._cause = None
            if trigger() != SUCCESS:
                raise TransitionError(self._cause or self.problem or f"{label} failed")


class LifecycleClient:
    """The standard lifecycle services of the node ``target`` (fully qualified name)."""

    def __init__(self, node: Node, target: str) -> None:
        self.target = target
        self._change = node.create_client(ChangeState, f"{target}/change_state")
        self._get = node.create_client(GetState, f"{target}/get_state")
        self._transitions = node.create_client(
            GetAvailableTransitions, f"{target}/get_available_transitions"
        )

    def ready(self) -> bool:
        """Whether the node's lifecycle services are up."""
        return all(c.service_is_ready() for c in (self._change, self._get, self._transitions))

    def change_state(self, label: str) -> Future:
        """Request the transition ``label`` (a :data:`TRANSITIONS` name); result ``.success``."""
        if label not in TRANSITIONS:
            raise ValueError(f"transition must be one of {', '.join(TRANSITIONS)}, got {label!r}")
        return self._change.call_async(ChangeState.Request(transition=Transition(label=label)))

    def get_state(self) -> Future:
        """Request the current state; result ``.current_state.label``."""
        return self._get.call_async(GetState.Request())

    def available_transitions(self) -> Future:
        """Request the transitions possible now; result ``.available_transitions``."""
        return self._transitions.call_async(GetAvailableTransitions.Request())


def wait_for(executor: Executor, done: Callable[[], bool], timeout_s: float) -> bool:
    """Spin ``executor`` until ``done()`` or ``timeout_s`` passed; ``done()`` at the end."""
    deadline = time.monotonic() + timeout_s
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()
