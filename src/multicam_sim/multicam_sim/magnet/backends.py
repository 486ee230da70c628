"""Magnet backends: what moves (or pretends to move) a magnet, behind :class:`MagnetBackend`.

``sim`` (:class:`SimBackend`) is an ideal kinematic magnet with an optional first-order
lag; ``bridge`` (:class:`BridgeBackend`) sends position setpoints to an external actuation
stack and reports its measured feedback. Both are registered as entry points (setup.py)
and found by :mod:`multicam_sim.magnet.plugins`. No rclpy import: the ROS side of the
bridge is the node's :class:`SetpointTransport`. Docs: docs/magnet_driver.md.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from multicam_common import topics
from multicam_common.units import quantise_mm
from multicam_sim.config import SceneConfig
from multicam_sim.magnet.limits import (
    FEEDBACK_RANGE_FACTOR,
    NOT_FINITE,
    OUT_OF_ORDER,
    OUT_OF_RANGE,
    STAMP_TOLERANCE_S,
    WRONG_FRAME_ID,
    BackendLoadError,
    DriverParameterError,
)


@runtime_checkable
class MagnetBackend(Protocol):
    """What a magnet backend does. Positions are wall coordinates (x, y) in mm, shape (2,).

    Times are sim time in seconds (frame / fps), so a backend with dynamics is as
    deterministic as the lockstep graph. The driver calls, in this order:

    - ``start(initial_mm, time_s)`` once, before anything else: the magnet is (or is
      sent) at ``initial_mm`` at ``time_s``.
    - ``command(target_mm, time_s)``: move towards ``target_mm`` from ``time_s`` on. The
      target has already passed the driver's validation, speed limit, workspace and
      separation checks; a backend must not move anywhere else.
    - ``position_mm(time_s)``: the measured position at ``time_s``, or ``None`` if the
      backend has no measurement for it yet (an asynchronous backend waiting for
      feedback); the driver asks again when :meth:`BackendContext.notify` is called or
      gives up after its feedback timeout.
    - ``hold(time_s)``: stop where the magnet is at ``time_s`` (e-stop, watchdog,
      fault); it must not move the magnet anywhere else.
    - ``close()``: release the hardware or transport; no call follows.

    ``start`` must not move a real magnet: the driver reads ``position_mm`` first and, if
    the magnet is not at its start corner, walks it there with checked ``command`` calls
    (stamped before frame 0, at -1 / fps). A backend whose measurements arrive on their
    own sets the class attribute ``asynchronous = True``; the driver then treats a
    measurement older than ``feedback_timeout_s`` as a fault. It may offer ``resend()``
    (publish the unanswered setpoint again), which the driver calls every 0.5 s while it
    waits.
    """

    def start(self, initial_mm: np.ndarray, time_s: float) -> None: ...

    def command(self, target_mm: np.ndarray, time_s: float) -> None: ...

    def position_mm(self, time_s: float) -> np.ndarray | None: ...

    def hold(self, time_s: float) -> None: ...

    def close(self) -> None: ...


class SetpointTransport(Protocol):
    """How a backend talks to an external actuation stack (the node provides it over ROS).

    ``publish_setpoint(target_mm, time_s)`` sends a position setpoint stamped ``time_s``;
    ``subscribe_feedback(handler)`` registers ``handler(position_mm, stamp_s, frame_id)``
    for every measured position the stack reports.
    """

    def publish_setpoint(self, target_mm: np.ndarray, time_s: float) -> None: ...

    def subscribe_feedback(self, handler: Callable[[np.ndarray, float], None]) -> None: ...


@dataclass(frozen=True)
class BackendContext:
    """Everything a backend factory may use; a backend takes only what it needs.

    Attributes:
        camera_id: 1..3.
        config: the scene (fps, workspace, ...).
        synchronous: lockstep mode: ``position_mm(t)`` must be the position *at* t, so an
            asynchronous backend waits for the measurement answering the last command.
        lag_time_constant_s: first-order lag of the sim backend (0 = ideal).
        transport: ROS setpoint / feedback topics (``None`` where no node provides one).
        notify: call when a new measurement arrived (the driver then retries its answer).
        parameters: backend-specific options (``ros2_control``: its ``ros2_control.*``
            parameters without the prefix; third-party backends).
        joint_transport: ``joint_transport(settings)`` connects the ros2_control backend
            to its controller and ``/joint_states`` (``None`` where no node provides it).
    """

    camera_id: int
    config: SceneConfig
    synchronous: bool = True
    lag_time_constant_s: float = 0.0
    transport: SetpointTransport | None = None
    notify: Callable[[], None] = lambda: None
    parameters: Mapping[str, Any] = field(default_factory=dict)
    joint_transport: Callable[[Any], Any] | None = None


def _as_position(values: np.ndarray, what: str) -> np.ndarray:
    position = np.asarray(values, dtype=np.float64).reshape(-1)
    if position.shape != (2,) or not np.all(np.isfinite(position)):
        raise ValueError(f"{what} must be a finite (x, y) in mm, got {values!r}")
    return quantise_mm(position)


class SimBackend:
    """Ideal kinematic magnet, optionally with a first-order lag.

    With ``lag_time_constant_s = 0`` the magnet is at its target from the moment it is
    commanded (the in-process episode's kinematics). With a time constant tau > 0, after
    ``command(target, t0)`` the position is ``target + (p(t0) - target) exp(-(t - t0) /
    tau)``: it never overshoots, so it stays on the segment the driver checked.
    """

    def __init__(self, lag_time_constant_s: float = 0.0) -> None:
        if not math.isfinite(lag_time_constant_s) or lag_time_constant_s < 0:
            raise DriverParameterError(
                "lag_time_constant_s", lag_time_constant_s, "must be a finite number >= 0"
            )
        self.lag_time_constant_s = float(lag_time_constant_s)
        self._anchor_mm = np.zeros(2)
        self._anchor_time_s = 0.0
        self._target_mm = np.zeros(2)

    @classmethod
    def from_context(cls, context: BackendContext) -> SimBackend:
        """The entry point factory: uses ``context.lag_time_constant_s``."""
        return cls(context.lag_time_constant_s)

    def start(self, initial_mm: np.ndarray, time_s: float) -> None:
        """Place the magnet at ``initial_mm``."""
        self._anchor_mm = self._target_mm = _as_position(initial_mm, "initial position")
        self._anchor_time_s = float(time_s)

    def command(self, target_mm: np.ndarray, time_s: float) -> None:
        """Head for ``target_mm`` from wherever the magnet is at ``time_s``."""
        self._anchor_mm = self._evaluate(time_s)
        self._anchor_time_s = float(time_s)
        self._target_mm = _as_position(target_mm, "target")

    def position_mm(self, time_s: float) -> np.ndarray:
        """The position at ``time_s`` (always available)."""
        return self._evaluate(time_s)

    def hold(self, time_s: float) -> None:
        """Stop at the position reached at ``time_s``."""
        self._anchor_mm = self._target_mm = self._evaluate(time_s)
        self._anchor_time_s = float(time_s)

    def close(self) -> None:
        """Nothing to release."""

    def _evaluate(self, time_s: float) -> np.ndarray:
        tau = self.lag_time_constant_s
        if tau == 0.0:
            return self._target_mm.copy()
        elapsed = max(0.0, float(time_s) - self._anchor_time_s)
        remaining = math.exp(-elapsed / tau)
        return quantise_mm(self._target_mm + (self._anchor_mm - self._target_mm) * remaining)


class BridgeBackend:
    """A real actuation stack behind ROS topics: setpoints out, measured feedback in.

    ``command(target, time_s)`` publishes the target as a setpoint on
    ``camera_i/magnet/setpoint`` stamped with the sim time at which the magnet should be
    there (``time_s`` + one frame: the command of frame t is stamped t + 1; start-up moves,
    commanded at -1 frame, are stamped 0). The stack publishes its measured position on
    ``camera_i/magnet/feedback`` after each setpoint *and* periodically (at least every
    ``feedback_timeout_s``), stamped with the newest setpoint it has received (0 before
    any). ``position_mm`` is ``None`` until a feedback stamped no older than the last
    setpoint has arrived (in both modes: at most one setpoint is ever in flight, so the next
    one is computed from where the magnet was measured after the last). Feedback that is
    non-finite, in another frame, implausibly far out (beyond twice the workspace: e.g. mm
    sent as m) or older than the newest one is counted in :attr:`rejected_feedback` and
    ignored. The ROS side is the node's :class:`SetpointTransport`; this class has no rclpy.
    """

    asynchronous = True  # measurements arrive on their own: the driver watches their age

    def __init__(
        self,
        transport: SetpointTransport,
        synchronous: bool = True,
        notify: Callable[[], None] | None = None,
        config: SceneConfig | None = None,
    ) -> None:
        config = config or SceneConfig()
        self._transport = transport
        self._synchronous = synchronous
        self._notify = notify or (lambda: None)
        self._period_s = 1.0 / config.fps
        self._plausible_mm = FEEDBACK_RANGE_FACTOR * np.array(
            [config.workspace_x_mm, config.workspace_y_mm]
        )
        self._latest_mm: np.ndarray | None = None
        self._latest_stamp_s = -math.inf
        self._answered = True  # the newest feedback answers the newest setpoint
        self._setpoint_stamp_s = -math.inf
        self._setpoint_mm: np.ndarray | None = None
        self.feedback_count = 0
        self.rejected_feedback: Counter = Counter()
        transport.subscribe_feedback(self.on_feedback)

    @classmethod
    def from_context(cls, context: BackendContext) -> BridgeBackend:
        """The entry point factory: needs ``context.transport``."""
        if context.transport is None:
            raise BackendLoadError(
                "the bridge magnet backend needs a setpoint/feedback transport (run it in "
                "magnet_driver_node, which provides one over ROS topics)"
            )
        return cls(context.transport, context.synchronous, context.notify, context.config)

    def on_feedback(
        self, position_mm: np.ndarray, stamp_s: float, frame_id: str = topics.WALL_FRAME
    ) -> None:
        """A measured position from the stack (called by the transport)."""
        position = np.asarray(position_mm, dtype=np.float64).reshape(-1)[:2]
        reason = None
        if frame_id != topics.WALL_FRAME:
            reason = WRONG_FRAME_ID
        elif position.shape != (2,) or not np.all(np.isfinite(position)):
            reason = NOT_FINITE
        elif np.any(np.abs(position) > self._plausible_mm):
            reason = OUT_OF_RANGE
        elif stamp_s < self._latest_stamp_s - STAMP_TOLERANCE_S:
            reason = OUT_OF_ORDER
        if reason is not None:
            self.rejected_feedback[reason] += 1
            return
        self._latest_mm = quantise_mm(position)
        self._latest_stamp_s = max(self._latest_stamp_s, float(stamp_s))
        self.feedback_count += 1
        # Stamps cross the wire as integer nanoseconds: compare them as such.
        if stamp_s >= self._setpoint_stamp_s - STAMP_TOLERANCE_S:
            self._answered = True
        self._notify()

    def start(self, initial_mm: np.ndarray, time_s: float) -> None:
        """Nothing is sent: the driver first reads where the magnet is (the first feedback)."""

    def command(self, target_mm: np.ndarray, time_s: float) -> None:
        """Publish ``target_mm`` as the setpoint due one frame after ``time_s``."""
        target = _as_position(target_mm, "target")
        self._answered = False
        self._setpoint_stamp_s = max(0.0, float(time_s) + self._period_s)
        self._setpoint_mm = target
        self._transport.publish_setpoint(target, self._setpoint_stamp_s)

    def resend(self) -> None:
        """Publish the unanswered setpoint again (a stack that restarted lost it)."""
        if not self._answered and self._setpoint_mm is not None:
            self._transport.publish_setpoint(self._setpoint_mm, self._setpoint_stamp_s)

    def position_mm(self, time_s: float) -> np.ndarray | None:
        """The newest measured position, or ``None`` while the last setpoint is unanswered."""
        if self._latest_mm is None or not self._answered:
            return None
        return self._latest_mm.copy()

    def hold(self, time_s: float) -> None:
        """Send the newest measured position as the setpoint (the stack stops there).

        It is stamped like the last setpoint, so it starts no new exchange: a measurement
        still due answers it as well, and nothing answers the next setpoint early.
        """
        if self._latest_mm is not None:
            self._setpoint_mm = self._latest_mm.copy()
            self._transport.publish_setpoint(self._setpoint_mm, max(0.0, self._setpoint_stamp_s))

    def close(self) -> None:
        """The transport belongs to the node; nothing to release here."""
