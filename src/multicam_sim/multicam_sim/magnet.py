"""Magnet drivers: the backend protocol, the built-in backends and the driver's safety logic.

A magnet driver moves one camera's external magnet along the abdominal wall. This module
is the driver's core and has no rclpy import; ``nodes/magnet_driver_node.py`` is its thin
ROS shell. Docs: docs/magnet_driver.md.

Backends
    A backend is whatever moves (or pretends to move) the magnet; it implements
    :class:`MagnetBackend`. ``sim`` (:class:`SimBackend`) is an ideal kinematic magnet with
    an optional first-order lag; ``bridge`` (:class:`BridgeBackend`) sends position
    setpoints to an external actuation stack and reports its measured feedback. Backends
    are found by Python entry point in the group ``multicam.magnet_backends``; a
    third-party package registers ``name = package.module:Class`` there and the driver
    parameter ``backend:=name`` selects it (see :func:`load_backend`).

Safety (docs/safety.md, docs/spec.md sections 1 and 6)
    Every command is validated (:func:`validate_step`): a step with a NaN or infinite
    component, or larger than ``max_step_mm`` on an axis (the speed limit, 1 mm a frame),
    or in another frame than ``abdominal_wall``, is rejected with a counted reason and the
    camera holds. The accepted steps of all three cameras then go through
    :func:`multicam_sim.cameras.clamp_moves` (workspace and separation), jointly over the
    three cameras' old positions, so that the three drivers reach the same decision
    independently. Whatever is then sent to the backend passes :func:`safe_setpoint`, the
    one check of every setpoint: within ``max_step_mm`` per axis of the last *measured*
    position, inside the workspace, ``min_separation_mm`` from the peers' fresh positions
    (a stale peer: hold). At start-up the driver reads the magnet first and walks it to
    the start triangle at the limit. E-stop, the watchdog (no command for ``watchdog_s``)
    and a fault (an asynchronous backend silent for ``feedback_timeout_s``) hold at the
    measured position.

Lockstep protocol (:class:`MagnetDriver`)
    For frame t the policy publishes the three cameras' steps stamped t / fps. Once a
    driver has all three commands of frame t and the three positions of frame t, it
    applies the joint clamp, commands its backend and reports its position for frame
    t + 1 (stamped (t + 1) / fps). A rejected command still gets an answer (the held
    position), so the sim never waits for ever; a command for any other frame is
    rejected (``stale`` / ``out_of_sequence``), so nothing old is ever replayed.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

import numpy as np

from multicam_common import topics
from multicam_common.names import MODES
from multicam_common.units import MM_PER_M, quantise_mm
from multicam_sim.cameras import N_CAMERAS, clamp_moves, start_positions
from multicam_sim.config import SceneConfig

ENTRY_POINT_GROUP = "multicam.magnet_backends"

# Reasons a command is rejected; each is counted in the driver's diagnostics.
NOT_FINITE = "not_finite"  # NaN or infinite component
OVERSIZED = "oversized"  # a step beyond max_step_mm on an axis (the speed limit)
STALE = "stale"  # for a frame the driver has already answered
DUPLICATE = "duplicate"  # a second command for the same camera and frame
OUT_OF_SEQUENCE = "out_of_sequence"  # not the frame being answered (lockstep) / too far ahead
WRONG_FRAME_ID = "wrong_frame_id"  # header.frame_id is not abdominal_wall
REJECT_REASONS = (NOT_FINITE, OVERSIZED, WRONG_FRAME_ID, STALE, DUPLICATE, OUT_OF_SEQUENCE)
# Reasons a bridge feedback message is rejected (counted, ignored).
OUT_OF_RANGE = "out_of_range"  # beyond FEEDBACK_RANGE_FACTOR x the workspace (mm sent as m)
OUT_OF_ORDER = "out_of_order"  # stamped older than the newest feedback (reordered, replayed)
FEEDBACK_REJECT_REASONS = (NOT_FINITE, WRONG_FRAME_ID, OUT_OF_RANGE, OUT_OF_ORDER)
# What safe_setpoint changed in a setpoint (counted as limited_<reason>).
STEP_LIMITED = "step"
WORKSPACE_LIMITED = "workspace"
SEPARATION_LIMITED = "separation"
STALE_PEER = "stale_peer"
LIMIT_REASONS = (STEP_LIMITED, WORKSPACE_LIMITED, SEPARATION_LIMITED, STALE_PEER, NOT_FINITE)
MAX_STEP_RANGE_MM = (0.0, 10.0)  # (low, high]: the driver refuses a config outside
MIN_SEPARATION_RANGE_MM = (0.0, 100.0)
FEEDBACK_RANGE_FACTOR = 2.0
START_TOLERANCE_MM = 1e-6  # at the start corner within this: no start-up walk
RESEND_AFTER_S = 0.5  # an unanswered setpoint is published again this often

MAX_PENDING_FRAMES = 64
STAMP_TOLERANCE_S = 1e-9  # a ROS stamp is rounded to the nanosecond
STEP_TOLERANCE_MM = 1e-9


class MagnetError(Exception):
    """Base class of the magnet driver's errors."""


class BackendNotFoundError(MagnetError):
    """No backend of that name is registered in the entry point group."""

    def __init__(self, name: str, available: list[str]) -> None:
        super().__init__(
            f"no magnet backend {name!r} in entry point group {ENTRY_POINT_GROUP!r}; "
            f"available: {', '.join(available) or 'none'}"
        )
        self.name = name
        self.available = available


class BackendLoadError(MagnetError):
    """A registered backend could not be imported or built, or is not a MagnetBackend."""


class DriverParameterError(MagnetError, ValueError):
    """A driver parameter is out of range; the message names it and why."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(f"invalid magnet driver parameter {name}={value!r}: {reason}")
        self.name = name
        self.value = value
        self.reason = reason


# --- the backend protocol -----------------------------------------------------------------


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
        parameters: backend-specific options (third-party backends).
    """

    camera_id: int
    config: SceneConfig
    synchronous: bool = True
    lag_time_constant_s: float = 0.0
    transport: SetpointTransport | None = None
    notify: Callable[[], None] = lambda: None
    parameters: Mapping[str, Any] = field(default_factory=dict)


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


def available_backends() -> list[str]:
    """Names registered in the ``multicam.magnet_backends`` entry point group."""
    return sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def load_backend(name: str, context: BackendContext) -> MagnetBackend:
    """Build the backend registered as ``name`` in ``multicam.magnet_backends``.

    The entry point names a factory: a class with a ``from_context(context)``
    classmethod, or any callable taking the :class:`BackendContext`.

    Raises:
        BackendNotFoundError: nothing is registered under ``name``.
        BackendLoadError: the entry point does not import, its factory fails, or what it
            returns does not implement :class:`MagnetBackend`.
    """
    matches = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not matches:
        raise BackendNotFoundError(name, available_backends())
    entry_point = matches[0]
    try:
        factory = entry_point.load()
    except Exception as error:  # an import error in a third-party package
        raise BackendLoadError(
            f"magnet backend {name!r} ({entry_point.value}) failed to import: {error}"
        ) from error
    make = getattr(factory, "from_context", factory)
    try:
        backend = make(context)
    except MagnetError:
        raise
    except Exception as error:
        raise BackendLoadError(
            f"magnet backend {name!r} ({entry_point.value}) failed to start: {error}"
        ) from error
    if not isinstance(backend, MagnetBackend):
        raise BackendLoadError(
            f"magnet backend {name!r} ({entry_point.value}) returned {type(backend).__name__}, "
            "which lacks start/command/position_mm/hold/close"
        )
    return backend


# --- validation ---------------------------------------------------------------------------


def validate_step(delta_m: np.ndarray, max_step_mm: float) -> tuple[np.ndarray, str | None]:
    """Check one command (dx, dy[, dz]) in metres; return (step in mm (2,), reject reason).

    A rejected command has the zero step and a reason from :data:`REJECT_REASONS`: any
    non-finite component is ``not_finite``; |dx| or |dy| above ``max_step_mm`` (the speed
    limit, per axis) is ``oversized``. dz is ignored (the wall coordinate is 2-D).
    """
    values = np.asarray(delta_m, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(values)):
        return np.zeros(2), NOT_FINITE
    if np.any(np.abs(values[:2]) > (max_step_mm + STEP_TOLERANCE_MM) / MM_PER_M):
        return np.zeros(2), OVERSIZED
    step_mm = quantise_mm(values[:2] * MM_PER_M)
    return step_mm, None


@dataclass(frozen=True)
class Setpoint:
    """A checked setpoint: where the magnet is sent, and what the check changed (or None)."""

    position_mm: np.ndarray
    limited: str | None = None  # one of LIMIT_REASONS


def safe_setpoint(
    target_mm: np.ndarray,
    measured_mm: np.ndarray,
    keep_away_mm: np.ndarray | None,
    config: SceneConfig,
) -> Setpoint:
    """The one check every setpoint sent to a magnet goes through (docs/safety.md).

    The result is ``measured_mm`` (hold: no motion, always allowed) or a position that is

    - within ``max_step_mm`` per axis of ``measured_mm``, the magnet's last *measured*
      position (the target is cut back to that box: ``limited = "step"``);
    - inside the workspace, or, if the magnet is measured outside it, no farther out on
      either axis than it is (``"workspace"``): a magnet outside walks back at the limit;
    - at least ``min_separation_mm`` from every position in ``keep_away_mm`` (the peers'
      fresh positions, and in the lockstep joint clamp their proposals too), or, from a
      peer that is already closer, not closer than now; else hold (``"separation"``).

    ``keep_away_mm is None`` (a peer's position is stale or unknown) or a non-finite
    target or keep-away entry also holds (``"stale_peer"``, ``"not_finite"``).
    """
    measured = quantise_mm(np.asarray(measured_mm, dtype=np.float64).reshape(2))
    if keep_away_mm is None:
        return Setpoint(measured, STALE_PEER)
    target = np.asarray(target_mm, dtype=np.float64).reshape(2)
    others = np.asarray(keep_away_mm, dtype=np.float64).reshape(-1, 2)
    if not (np.all(np.isfinite(target)) and np.all(np.isfinite(others))):
        return Setpoint(measured, NOT_FINITE)
    limits = np.array([config.workspace_x_mm, config.workspace_y_mm])
    inside = np.clip(target, -limits, limits)
    step = config.max_step_mm
    candidate = quantise_mm(np.clip(inside, measured - step, measured + step))
    limited = None
    if np.any(np.abs(candidate - inside) > STEP_TOLERANCE_MM):
        limited = STEP_LIMITED
    elif np.any(np.abs(inside - target) > STEP_TOLERANCE_MM):
        limited = WORKSPACE_LIMITED
    if len(others) and np.any(candidate != measured):
        before = np.linalg.norm(others - measured, axis=1)
        after = np.linalg.norm(others - candidate, axis=1)
        if np.any((after < config.min_separation_mm) & (after < before)):
            return Setpoint(measured, SEPARATION_LIMITED)
    return Setpoint(candidate, limited)


def check_driver_parameters(
    camera_id: int,
    mode: str,
    watchdog_s: float,
    lag_time_constant_s: float,
    feedback_timeout_s: float,
    max_step_mm: float = 1.0,
    min_separation_mm: float = 12.0,
) -> None:
    """Raise :class:`DriverParameterError` for the first out-of-range driver parameter."""
    if camera_id not in range(1, N_CAMERAS + 1):
        raise DriverParameterError("camera_id", camera_id, f"must be 1..{N_CAMERAS}")
    if mode not in MODES:
        raise DriverParameterError("mode", mode, f"must be one of {', '.join(MODES)}")
    for name, value in (("watchdog_s", watchdog_s), ("feedback_timeout_s", feedback_timeout_s)):
        if not math.isfinite(value) or value <= 0:
            raise DriverParameterError(name, value, "must be a finite number of seconds > 0")
    if not math.isfinite(lag_time_constant_s) or lag_time_constant_s < 0:
        raise DriverParameterError("lag_time_constant_s", lag_time_constant_s, "must be >= 0 s")
    for name, value, (low, high) in (
        ("max_step_mm", max_step_mm, MAX_STEP_RANGE_MM),
        ("min_separation_mm", min_separation_mm, MIN_SEPARATION_RANGE_MM),
    ):
        if not (math.isfinite(value) and low < value <= high):
            raise DriverParameterError(name, value, f"must be in ({low:g}, {high:g}] mm")


# --- the driver ---------------------------------------------------------------------------


@dataclass(frozen=True)
class PositionReport:
    """A position to publish: the magnet's wall position (mm) for ``frame``."""

    frame: int
    position_mm: np.ndarray


@dataclass
class DriverCounters:
    """What the driver counts (all reported on /diagnostics)."""

    commands_applied: int = 0
    rejected: Counter = field(default_factory=Counter)
    clamped: int = 0
    limited: Counter = field(default_factory=Counter)  # safe_setpoint changed a setpoint
    setpoints: int = 0
    max_setpoint_step_mm: float = 0.0  # largest |setpoint - measured| on an axis
    peer_rejected: int = 0  # non-finite or implausible peer positions
    estop_frames: int = 0
    watchdog_trips: int = 0
    feedback_timeouts: int = 0
    faults: int = 0
    late_frames: int = 0  # realtime: answered with a command missing
    skipped_frames: int = 0  # realtime: never answered because a newer frame was


@dataclass(frozen=True)
class DriverStatus:
    """The driver's state for /diagnostics: level 0 OK, 1 WARN, 2 ERROR."""

    level: int
    message: str
    values: dict[str, str]


@dataclass
class _PendingFrame:
    first_seen_s: float
    steps_mm: dict[int, np.ndarray] = field(default_factory=dict)


class MagnetDriver:
    """One camera's driver: validates commands, applies the joint clamp, drives its backend.

    Every ``on_*`` method and :meth:`tick` return the :class:`PositionReport` s to
    publish (usually none or one). ``now_s`` is a monotonic wall clock (watchdog,
    deadlines, timeouts); frame indices carry sim time. Every target sent to the backend
    goes through :func:`safe_setpoint` (:meth:`_send`), including holds.

    Start-up (:meth:`start`): the driver reads the magnet first. If it is at its corner of
    the start triangle it is ready at once (the sim backend always is); otherwise it walks
    there at the speed limit, one checked setpoint per measurement, reporting each measured
    position as frame 0 so the peers can keep their distance. Commands are answered only
    once it is there (:attr:`ready`).

    Args:
        camera_id: 1..3.
        backend: the :class:`MagnetBackend` that moves this camera's magnet.
        config: the scene (fps, max_step_mm, workspace, separation, start triangle).
        mode: ``lockstep`` (answer frame t once all three commands and all three
            positions of frame t are in; commands for any other frame are rejected) or
            ``realtime`` (answer the newest complete frame at once, or the newest
            incomplete one half a frame after its first command, a missing command
            counting as a hold).
        watchdog_s: hold position when no own command arrived for this long (armed by
            the first command).
        feedback_timeout_s: an asynchronous backend whose measurement is this late (or
            which sent none for this long) is a fault: the driver holds and stops
            answering until it is measured again.
        backend_name: for diagnostics.
        silent_backend: what the fault message says when the backend never answered
            (the node names the setpoint topic and the domain).
    """

    def __init__(
        self,
        camera_id: int,
        backend: MagnetBackend,
        config: SceneConfig,
        *,
        mode: str = "lockstep",
        watchdog_s: float = 1.0,
        feedback_timeout_s: float = 5.0,
        backend_name: str = "sim",
        silent_backend: str = "the backend does not answer",
    ) -> None:
        check_driver_parameters(camera_id, mode, watchdog_s, 0.0, feedback_timeout_s,
                                config.max_step_mm, config.min_separation_mm)  # fmt: skip
        self.camera_id = camera_id
        self.backend = backend
        self.config = config
        self.mode = mode
        self.watchdog_s = watchdog_s
        self.feedback_timeout_s = feedback_timeout_s
        self.realtime_deadline_s = 0.5 / config.fps
        self.backend_name = backend_name
        self.silent_backend = silent_backend
        self.counters = DriverCounters()
        self.estop = False
        self.watchdog_holding = False
        self.fault: str | None = None
        self.ready = False  # at the start position: commands are answered
        self._asynchronous = bool(getattr(backend, "asynchronous", False))
        self._index = camera_id - 1
        self._start_mm = start_positions(config)
        self._pending: dict[int, _PendingFrame] = {}
        # _positions[j][t]: camera j+1's position at frame t (own: reported; peers: received)
        self._positions: list[dict[int, np.ndarray]] = [{} for _ in range(N_CAMERAS)]
        self._peer_seen_s: list[float | None] = [None] * N_CAMERAS
        self._next_frame = 0  # the frame whose commands are answered next
        self._awaiting: tuple[int, float] | None = None  # (frame, since_s): measurement due
        self._sent_s = 0.0  # when the unanswered setpoint was (re)sent
        self._started_s = 0.0
        self._last_command_s: float | None = None
        self._last_measurement_s: float | None = None
        self._measured_mm: np.ndarray | None = None  # the newest measured position
        self._last_reported_mm = self._start_mm[self._index].copy()

    # ---- inputs ------------------------------------------------------------------------
    def start(self, now_s: float) -> list[PositionReport]:
        """Read the magnet; report it (frame 0) once measured and walk it to its start."""
        self.backend.start(self._start_mm[self._index], 0.0)
        self._started_s = now_s
        self._awaiting = (0, now_s)
        return self._collect(now_s)

    def on_command(
        self,
        camera_id: int,
        frame: int,
        delta_m: np.ndarray,
        now_s: float,
        frame_id: str = topics.WALL_FRAME,
    ) -> list[PositionReport]:
        """A ``camera_<camera_id>/cmd`` step (metres) for ``frame`` arrived."""
        step_mm, reason = validate_step(delta_m, self.config.max_step_mm)
        if frame_id != topics.WALL_FRAME:
            step_mm, reason = np.zeros(2), WRONG_FRAME_ID
        reason = self._sequence_problem(camera_id, frame) or reason
        if camera_id == self.camera_id:
            if reason not in (STALE, DUPLICATE, OUT_OF_SEQUENCE):
                self._last_command_s = now_s
                self.watchdog_holding = False
            if reason is not None:
                self.counters.rejected[reason] += 1
        if reason in (STALE, DUPLICATE, OUT_OF_SEQUENCE):
            return []
        # A rejected step still fills its slot (as a hold) so that the frame is answered.
        self._pending.setdefault(frame, _PendingFrame(now_s)).steps_mm[camera_id] = step_mm
        return self._advance(now_s)

    def on_peer_position(
        self,
        camera_id: int,
        frame: int,
        position_mm: np.ndarray,
        now_s: float,
        frame_id: str = topics.WALL_FRAME,
    ) -> list[PositionReport]:
        """Another driver reported camera ``camera_id``'s position for ``frame``."""
        if camera_id == self.camera_id:
            return []
        position = np.asarray(position_mm, dtype=np.float64).reshape(-1)[:2]
        plausible = FEEDBACK_RANGE_FACTOR * np.array(
            [self.config.workspace_x_mm, self.config.workspace_y_mm]
        )
        if (
            frame_id != topics.WALL_FRAME
            or position.shape != (2,)
            or not np.all(np.isfinite(position))
            or np.any(np.abs(position) > plausible)
            or frame < 0
        ):
            self.counters.peer_rejected += 1
            return []
        self._positions[camera_id - 1][frame] = quantise_mm(position)
        self._peer_seen_s[camera_id - 1] = now_s
        if not self.ready:
            return self._collect(now_s)  # a blocked start-up walk may go on now
        return self._advance(now_s)

    def on_measurement(self, now_s: float) -> list[PositionReport]:
        """The backend has a new measurement (asynchronous backends call this via notify)."""
        self._last_measurement_s = now_s
        if self._awaiting is None:
            measured = self.backend.position_mm(self._frame_time(self._next_frame))
            if measured is not None:
                self._measured_mm = quantise_mm(np.asarray(measured, dtype=np.float64))
        return self._collect(now_s)

    def set_estop(self, active: bool, now_s: float) -> list[PositionReport]:
        """E-stop on: hold at once (no motion at all) and answer every frame by holding."""
        if active and not self.estop:
            self._hold()
        self.estop = bool(active)
        return self._collect(now_s)

    def tick(self, now_s: float) -> list[PositionReport]:
        """Periodic: start-up, the watchdog, realtime deadlines and the feedback timeout."""
        if self._awaiting is not None:
            waited = now_s - self._awaiting[1]
            if waited > self.feedback_timeout_s:
                if self.fault is None:
                    self.counters.feedback_timeouts += 1
                    reason = (
                        self.silent_backend
                        if self._measured_mm is None
                        else f"no measurement within {self.feedback_timeout_s:g} s of the "
                        f"setpoint for frame {self._awaiting[0]}"
                    )
                    self._raise_fault(reason + self._rejected_feedback_note(), now_s)
            elif now_s - self._sent_s > RESEND_AFTER_S and hasattr(self.backend, "resend"):
                self.backend.resend()
                self._sent_s = now_s
            return self._collect(now_s)
        if (
            self._asynchronous
            and self.fault is None
            and self._last_measurement_s is not None
            and now_s - self._last_measurement_s > self.feedback_timeout_s
        ):
            self.counters.feedback_timeouts += 1
            self._raise_fault(
                f"no measurement for {self.feedback_timeout_s:g} s (the stack went silent)"
                + self._rejected_feedback_note(),
                now_s,
            )
        if (
            self.ready
            and not self.watchdog_holding
            and self._last_command_s is not None
            and now_s - self._last_command_s > self.watchdog_s
        ):
            self.watchdog_holding = True
            self.counters.watchdog_trips += 1
            self._hold()
        return self._collect(now_s, deadline_check=True)

    # ---- status ------------------------------------------------------------------------
    @property
    def position_mm(self) -> np.ndarray:
        """The last reported position (mm)."""
        return self._last_reported_mm.copy()

    @property
    def next_frame(self) -> int:
        """The frame whose commands the driver answers next."""
        return self._next_frame

    @property
    def state(self) -> str:
        """starting, ramping, fault, estop, watchdog, measuring or running (cheap)."""
        if self.fault is not None:
            return "fault"
        if not self.ready:
            return "starting" if self._measured_mm is None else "ramping"
        if self.estop:
            return "estop"
        if self.watchdog_holding:
            return "watchdog"
        return "measuring" if self._awaiting is not None else "running"

    def status(self) -> DriverStatus:
        """State, counters and position for /diagnostics."""
        counters = self.counters
        if self.fault is not None:
            level, state, message = 2, "fault", f"fault: {self.fault}; holding position"
        elif not self.ready:
            level, state = 0, "starting" if self._measured_mm is None else "ramping"
            message = (
                "reading the magnet" if state == "starting"
                else "walking to the start triangle at the speed limit"
            )  # fmt: skip
        elif self.estop:
            level, state, message = 1, "estop", "e-stop: holding position"
        elif self.watchdog_holding:
            level, state = 1, "watchdog"
            message = f"watchdog: no command for {self.watchdog_s:g} s, holding position"
        elif self._awaiting is not None:
            level, state, message = 0, "measuring", "waiting for the backend's measurement"
        else:
            level, state, message = 0, "running", "running"
        if counters.feedback_timeouts and self.fault is None:
            level = 2
            message = f"{message}; {counters.feedback_timeouts} backend feedback timeouts"
        measured = self._measured_mm if self._measured_mm is not None else [math.nan] * 2
        feedback = getattr(self.backend, "rejected_feedback", None)
        values = {
            "state": state,
            "ready": str(self.ready).lower(),
            "fault": self.fault or "",
            "backend": self.backend_name,
            "mode": self.mode,
            "frame": str(self._next_frame),
            "x_mm": f"{self._last_reported_mm[0]:.6f}",
            "y_mm": f"{self._last_reported_mm[1]:.6f}",
            "measured_x_mm": f"{measured[0]:.6f}",
            "measured_y_mm": f"{measured[1]:.6f}",
            "commands_applied": str(counters.commands_applied),
            "rejected_total": str(sum(counters.rejected.values())),
            **{f"rejected_{reason}": str(counters.rejected[reason]) for reason in REJECT_REASONS},
            "clamped": str(counters.clamped),
            "setpoints": str(counters.setpoints),
            "max_setpoint_step_mm": f"{counters.max_setpoint_step_mm:.6f}",
            **{f"limited_{reason}": str(counters.limited[reason]) for reason in LIMIT_REASONS},
            "peer_rejected": str(counters.peer_rejected),
            "estop": str(self.estop).lower(),
            "estop_frames": str(counters.estop_frames),
            "watchdog": str(self.watchdog_holding).lower(),
            "watchdog_trips": str(counters.watchdog_trips),
            "feedback_timeouts": str(counters.feedback_timeouts),
            "faults": str(counters.faults),
            "late_frames": str(counters.late_frames),
            "skipped_frames": str(counters.skipped_frames),
        }
        if isinstance(feedback, Counter):
            values.update(
                {f"feedback_rejected_{r}": str(feedback[r]) for r in FEEDBACK_REJECT_REASONS}
            )
        return DriverStatus(level, message, values)

    # ---- internals ---------------------------------------------------------------------
    def _frame_time(self, frame: int) -> float:
        return frame / self.config.fps

    def _rejected_feedback_note(self) -> str:
        rejected = getattr(self.backend, "rejected_feedback", None)
        if not rejected:
            return ""
        counts = ", ".join(f"{reason} {n}" for reason, n in sorted(rejected.items()))
        return f" (feedback rejected: {counts})"

    def _raise_fault(self, reason: str, now_s: float) -> None:
        """Hold where the magnet was last measured and stop answering until measured again."""
        self.fault = reason
        self.counters.faults += 1
        self._hold()

    def _hold(self) -> None:
        """Stop where the magnet was last measured (e-stop, watchdog, fault).

        The hold target is the measured position, which :func:`safe_setpoint` always
        allows; ``backend.hold`` sends it without starting a new setpoint exchange, so a
        measurement still in flight is not confused with the hold's (the bridge stamps
        it like the setpoint in flight).
        """
        if self._measured_mm is None:
            return
        self.counters.setpoints += 1
        self.backend.hold(self._frame_time(self._next_frame))

    def _send(
        self,
        target_mm: np.ndarray,
        frame: int,
        keep_away_mm: np.ndarray | None,
        now_s: float,
    ) -> None:
        """Command the backend through :func:`safe_setpoint` (the move from ``frame`` on).

        A hold (``target_mm`` is the measured position) needs no keep-away list.
        """
        measured = self._measured_mm if self._measured_mm is not None else target_mm
        if np.array_equal(target_mm, measured):
            keep_away_mm = np.zeros((0, 2))
        checked = safe_setpoint(target_mm, measured, keep_away_mm, self.config)
        if checked.limited is not None:
            self.counters.limited[checked.limited] += 1
        step = float(np.max(np.abs(checked.position_mm - measured)))
        self.counters.max_setpoint_step_mm = max(self.counters.max_setpoint_step_mm, step)
        self.counters.setpoints += 1
        self.backend.command(checked.position_mm, self._frame_time(frame))
        self._sent_s = now_s

    def _sequence_problem(self, camera_id: int, frame: int) -> str | None:
        if frame < self._next_frame:
            return STALE
        if self.mode == "lockstep" and frame > self._next_frame:
            return OUT_OF_SEQUENCE  # lockstep acts only on the frame it is at
        if frame >= self._next_frame + MAX_PENDING_FRAMES:
            return OUT_OF_SEQUENCE
        pending = self._pending.get(frame)
        if pending is not None and camera_id in pending.steps_mm:
            return DUPLICATE
        return None

    def _frame_to_answer(self, now_s: float, deadline_check: bool) -> int | None:
        complete = [t for t, p in self._pending.items() if len(p.steps_mm) == N_CAMERAS]
        if self.mode == "lockstep":
            return self._next_frame if self._next_frame in complete else None
        if complete:
            return max(complete)
        if deadline_check:
            due = [
                t
                for t, p in self._pending.items()
                if now_s - p.first_seen_s > self.realtime_deadline_s
            ]
            return max(due) if due else None
        return None

    def _old_positions(self, frame: int, now_s: float) -> tuple[np.ndarray | None, bool]:
        """The three positions of ``frame`` (realtime: the newest known) and whether the
        peers' are fresh; (None, False) while lockstep still waits for one."""
        old = np.empty((N_CAMERAS, 2))
        fresh = True
        for j, known in enumerate(self._positions):
            if frame in known and (j == self._index or frame > 0):
                old[j] = known[frame]
            elif frame == 0:
                old[j] = self._start_mm[j]  # frame 0 is the start triangle (the contract)
            elif self.mode == "realtime" and known:
                old[j] = known[max(known)]
                seen = self._peer_seen_s[j]
                if j != self._index and (seen is None or now_s - seen > self.feedback_timeout_s):
                    fresh = False
            elif self.mode == "realtime":
                old[j] = self._start_mm[j]
                fresh = fresh and j == self._index
            else:
                return None, False
        return old, fresh

    def _startup_walk(self, now_s: float, measured_now: bool) -> list[PositionReport]:
        """Start-up: report a new measurement as frame 0; walk to the start if needed."""
        measured = self._measured_mm
        report = [PositionReport(0, measured.copy())] if measured_now else []
        goal = self._start_mm[self._index]
        if np.all(np.abs(measured - goal) <= START_TOLERANCE_MM):
            self.ready = True
            self._positions[self._index][0] = measured
            self._last_reported_mm = measured.copy()
            return [*report, *self._advance(now_s)]
        peers = [self._positions[j].get(0) for j in range(N_CAMERAS) if j != self._index]
        keep_away = None if any(p is None for p in peers) else np.array(peers)
        checked = safe_setpoint(goal, measured, keep_away, self.config)
        if not np.array_equal(checked.position_mm, measured):
            self._send(goal, -1, keep_away, now_s)
            self._awaiting = (0, now_s)
        return report

    def _advance(self, now_s: float, deadline_check: bool = False) -> list[PositionReport]:
        """Answer a frame if everything it needs is in; then report its position."""
        if self._awaiting is not None or not self.ready or self.fault is not None:
            return []
        frame = self._frame_to_answer(now_s, deadline_check)
        old, fresh = (None, False) if frame is None else self._old_positions(frame, now_s)
        if frame is None or old is None:
            return []
        steps = self._pending[frame].steps_mm
        self.counters.skipped_frames += sum(1 for t in self._pending if t < frame)
        self.counters.late_frames += int(len(steps) < N_CAMERAS)
        delta = np.zeros((N_CAMERAS, 2))
        if not self.estop:
            for camera_id, step_mm in steps.items():
                delta[camera_id - 1] = step_mm
        result = clamp_moves(old, delta, self.config)
        if self.estop:
            self.counters.estop_frames += 1
        elif self.camera_id in steps:
            self.counters.commands_applied += 1
            self.counters.clamped += int(result.clamped[self._index])
        peers = [j for j in range(N_CAMERAS) if j != self._index]
        keep_away = np.concatenate([old[peers], result.positions_mm[peers]]) if fresh else None
        measured = self._measured_mm if self._measured_mm is not None else old[self._index]
        target = measured if self.estop else result.positions_mm[self._index]
        self._send(target, frame, keep_away, now_s)
        self._pending = {t: p for t, p in self._pending.items() if t > frame}
        self._awaiting = (frame + 1, now_s)
        return self._collect(now_s)

    def _collect(self, now_s: float, deadline_check: bool = False) -> list[PositionReport]:
        """Report the awaited frame's position once the backend has it, else go on."""
        if self._awaiting is None:
            if self.ready or self._measured_mm is None:
                return self._advance(now_s, deadline_check)
            return self._startup_walk(now_s, measured_now=False)  # blocked by a peer
        measured = self.backend.position_mm(self._frame_time(self._awaiting[0]))
        if measured is None:
            return []
        self._measured_mm = quantise_mm(np.asarray(measured, dtype=np.float64).reshape(2))
        self.fault = None
        frame = self._awaiting[0]
        self._awaiting = None
        if not self.ready:
            return self._startup_walk(now_s, measured_now=True)
        return self._report(frame, self._measured_mm, now_s)

    def _report(self, frame: int, position_mm: np.ndarray, now_s: float) -> list[PositionReport]:
        position = quantise_mm(np.asarray(position_mm, dtype=np.float64).reshape(2))
        self._last_reported_mm = position
        self._positions[self._index][frame] = position
        self._next_frame = max(self._next_frame, frame)
        self._forget_before(frame)
        return [PositionReport(frame, position.copy()), *self._advance(now_s)]

    def _forget_before(self, frame: int) -> None:
        """Drop positions no frame will need again (keeping each camera's newest)."""
        for known in self._positions:
            newest = max(known, default=None)
            for t in [t for t in known if t < frame and t != newest]:
                del known[t]
