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

Safety (docs/spec.md sections 1 and 6)
    Every command is validated (:func:`validate_step`): a step with a NaN or infinite
    component, or larger than ``max_step_mm`` on an axis (the speed limit, 1 mm a frame),
    is rejected with a counted reason and the camera holds. The accepted steps of all
    three cameras then go through :func:`multicam_sim.cameras.clamp_moves` (workspace and
    separation), jointly over the three cameras' old positions, so that the three drivers
    reach the same decision independently. E-stop and the watchdog (no command for
    ``watchdog_s``) hold position.

Lockstep protocol (:class:`MagnetDriver`)
    For frame t the policy publishes the three cameras' steps stamped t / fps. Once a
    driver has all three commands of frame t and the three positions of frame t, it
    applies the joint clamp, commands its backend and reports its position for frame
    t + 1 (stamped (t + 1) / fps). A rejected command still gets an answer (the held
    position), so the sim never waits for ever.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Protocol, runtime_checkable

import numpy as np

from multicam_sim.cameras import N_CAMERAS, clamp_moves, quantise_mm, start_positions
from multicam_sim.config import SceneConfig
from multicam_sim.names import MODES

ENTRY_POINT_GROUP = "multicam.magnet_backends"
MM_PER_M = 1000.0

# Reasons a command is rejected; each is counted in the driver's diagnostics.
NOT_FINITE = "not_finite"  # NaN or infinite component
OVERSIZED = "oversized"  # a step beyond max_step_mm on an axis (the speed limit)
STALE = "stale"  # for a frame the driver has already answered
DUPLICATE = "duplicate"  # a second command for the same camera and frame
OUT_OF_SEQUENCE = "out_of_sequence"  # too far ahead of the frame being answered
REJECT_REASONS = (NOT_FINITE, OVERSIZED, STALE, DUPLICATE, OUT_OF_SEQUENCE)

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
    - ``hold(time_s)``: stop where the magnet is at ``time_s`` (e-stop, watchdog).
    - ``close()``: release the hardware or transport; no call follows.
    """

    def start(self, initial_mm: np.ndarray, time_s: float) -> None: ...

    def command(self, target_mm: np.ndarray, time_s: float) -> None: ...

    def position_mm(self, time_s: float) -> np.ndarray | None: ...

    def hold(self, time_s: float) -> None: ...

    def close(self) -> None: ...


class SetpointTransport(Protocol):
    """How a backend talks to an external actuation stack (the node provides it over ROS).

    ``publish_setpoint(target_mm, time_s)`` sends a position setpoint;
    ``subscribe_feedback(handler)`` registers ``handler(position_mm, stamp_s)`` for every
    measured position the stack reports.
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

    ``command`` publishes the target as a setpoint (``camera_i/magnet/setpoint``, stamped
    with the command's sim time); the stack answers on ``camera_i/magnet/feedback`` with
    the measured position. In lockstep (``synchronous``) ``position_mm`` waits for the
    first feedback received after the last setpoint whose stamp is not older than that
    setpoint, so an ideal stack that echoes each setpoint reproduces the sim backend
    exactly; in realtime it returns the newest feedback. The ROS side (publisher and
    subscription) is the node's :class:`SetpointTransport`; this class has no rclpy.
    """

    def __init__(
        self,
        transport: SetpointTransport,
        synchronous: bool = True,
        notify: Callable[[], None] | None = None,
    ) -> None:
        self._transport = transport
        self._synchronous = synchronous
        self._notify = notify or (lambda: None)
        self._latest_mm: np.ndarray | None = None
        self._answered = True  # the newest feedback answers the newest setpoint
        self._setpoint_time_s = -math.inf
        self.feedback_count = 0
        self.rejected_feedback = 0  # non-finite feedback (counted, ignored)
        transport.subscribe_feedback(self.on_feedback)

    @classmethod
    def from_context(cls, context: BackendContext) -> BridgeBackend:
        """The entry point factory: needs ``context.transport``."""
        if context.transport is None:
            raise BackendLoadError(
                "the bridge magnet backend needs a setpoint/feedback transport (run it in "
                "magnet_driver_node, which provides one over ROS topics)"
            )
        return cls(context.transport, context.synchronous, context.notify)

    def on_feedback(self, position_mm: np.ndarray, stamp_s: float) -> None:
        """A measured position from the stack (called by the transport)."""
        position = np.asarray(position_mm, dtype=np.float64).reshape(-1)[:2]
        if position.shape != (2,) or not np.all(np.isfinite(position)):
            self.rejected_feedback += 1
            return
        self._latest_mm = quantise_mm(position)
        self.feedback_count += 1
        # Stamps cross the wire as integer nanoseconds: compare them as such.
        if stamp_s >= self._setpoint_time_s - STAMP_TOLERANCE_S:
            self._answered = True
        self._notify()

    def start(self, initial_mm: np.ndarray, time_s: float) -> None:
        """Send the stack to the start position."""
        self.command(initial_mm, time_s)

    def command(self, target_mm: np.ndarray, time_s: float) -> None:
        """Publish ``target_mm`` as the setpoint; wait for its feedback in lockstep."""
        target = _as_position(target_mm, "target")
        self._answered = False
        self._setpoint_time_s = float(time_s)
        self._transport.publish_setpoint(target, float(time_s))

    def position_mm(self, time_s: float) -> np.ndarray | None:
        """The measured position, or ``None`` while (lockstep) the last setpoint is unanswered."""
        if self._latest_mm is None or (self._synchronous and not self._answered):
            return None
        return self._latest_mm.copy()

    def hold(self, time_s: float) -> None:
        """Send the last measured position as the setpoint (the stack stops there)."""
        if self._latest_mm is not None:
            self.command(self._latest_mm, time_s)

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


def check_driver_parameters(
    camera_id: int,
    mode: str,
    watchdog_s: float,
    lag_time_constant_s: float,
    feedback_timeout_s: float,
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
    estop_frames: int = 0
    watchdog_trips: int = 0
    feedback_timeouts: int = 0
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
    deadlines, timeouts); frame indices carry sim time.

    Args:
        camera_id: 1..3.
        backend: the :class:`MagnetBackend` that moves this camera's magnet.
        config: the scene (fps, max_step_mm, workspace, separation, start triangle).
        mode: ``lockstep`` (answer frame t once all three commands and all three
            positions of frame t are in) or ``realtime`` (answer the newest complete frame
            at once, or the newest incomplete one half a frame after its first command,
            a missing command counting as a hold).
        watchdog_s: hold position when no own command arrived for this long (armed by
            the first command).
        feedback_timeout_s: stop waiting for an asynchronous backend's measurement after
            this long and report the last known position (counted as an error).
        backend_name: for diagnostics.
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
    ) -> None:
        check_driver_parameters(camera_id, mode, watchdog_s, 0.0, feedback_timeout_s)
        self.camera_id = camera_id
        self.backend = backend
        self.config = config
        self.mode = mode
        self.watchdog_s = watchdog_s
        self.feedback_timeout_s = feedback_timeout_s
        self.realtime_deadline_s = 0.5 / config.fps
        self.backend_name = backend_name
        self.counters = DriverCounters()
        self.estop = False
        self.watchdog_holding = False
        self._index = camera_id - 1
        self._start_mm = start_positions(config)
        self._pending: dict[int, _PendingFrame] = {}
        # _positions[j][t]: camera j+1's position at frame t (own: reported; peers: received)
        self._positions: list[dict[int, np.ndarray]] = [{} for _ in range(N_CAMERAS)]
        self._next_frame = 0  # the frame whose commands are answered next
        self._awaiting: tuple[int, float] | None = None  # (frame, since_s): measurement due
        self._last_command_s: float | None = None
        self._last_reported_mm = self._start_mm[self._index].copy()

    # ---- inputs ------------------------------------------------------------------------
    def start(self, now_s: float) -> list[PositionReport]:
        """Put the magnet at its start position; report it (frame 0) once measured."""
        self.backend.start(self._start_mm[self._index], 0.0)
        self._awaiting = (0, now_s)
        return self._collect(now_s)

    def on_command(
        self, camera_id: int, frame: int, delta_m: np.ndarray, now_s: float
    ) -> list[PositionReport]:
        """A ``camera_<camera_id>/cmd`` step (metres) for ``frame`` arrived."""
        step_mm, reason = validate_step(delta_m, self.config.max_step_mm)
        reason = reason or self._sequence_problem(camera_id, frame)
        if camera_id == self.camera_id:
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
        self, camera_id: int, frame: int, position_mm: np.ndarray, now_s: float
    ) -> list[PositionReport]:
        """Another driver reported camera ``camera_id``'s position for ``frame``."""
        position = np.asarray(position_mm, dtype=np.float64).reshape(-1)[:2]
        if camera_id == self.camera_id or not np.all(np.isfinite(position)):
            return []
        self._positions[camera_id - 1][frame] = quantise_mm(position)
        return self._advance(now_s)

    def on_measurement(self, now_s: float) -> list[PositionReport]:
        """The backend has a new measurement (asynchronous backends call this via notify)."""
        return self._collect(now_s)

    def set_estop(self, active: bool, now_s: float) -> list[PositionReport]:
        """E-stop on: hold at once; every frame is then answered with the held position."""
        if active and not self.estop:
            self.backend.hold(self._frame_time(self._next_frame))
        self.estop = bool(active)
        return self._collect(now_s)

    def tick(self, now_s: float) -> list[PositionReport]:
        """Periodic: the watchdog, realtime deadlines and the feedback timeout."""
        if (
            not self.watchdog_holding
            and self._last_command_s is not None
            and now_s - self._last_command_s > self.watchdog_s
        ):
            self.watchdog_holding = True
            self.counters.watchdog_trips += 1
            self.backend.hold(self._frame_time(self._next_frame))
        if self._awaiting is not None and now_s - self._awaiting[1] > self.feedback_timeout_s:
            self.counters.feedback_timeouts += 1
            return self._report(self._awaiting[0], self._last_reported_mm, now_s)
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

    def status(self) -> DriverStatus:
        """State, counters and position for /diagnostics."""
        counters = self.counters
        if self.estop:
            level, state, message = 1, "estop", "e-stop: holding position"
        elif self.watchdog_holding:
            level, state = 1, "watchdog"
            message = f"watchdog: no command for {self.watchdog_s:g} s, holding position"
        elif self._awaiting is not None:
            level, state, message = 0, "measuring", "waiting for the backend's measurement"
        else:
            level, state, message = 0, "running", "running"
        if counters.feedback_timeouts:
            level = 2
            message = f"{message}; {counters.feedback_timeouts} backend feedback timeouts"
        values = {
            "state": state,
            "backend": self.backend_name,
            "mode": self.mode,
            "frame": str(self._next_frame),
            "x_mm": f"{self._last_reported_mm[0]:.6f}",
            "y_mm": f"{self._last_reported_mm[1]:.6f}",
            "commands_applied": str(counters.commands_applied),
            "rejected_total": str(sum(counters.rejected.values())),
            **{f"rejected_{reason}": str(counters.rejected[reason]) for reason in REJECT_REASONS},
            "clamped": str(counters.clamped),
            "estop": str(self.estop).lower(),
            "estop_frames": str(counters.estop_frames),
            "watchdog": str(self.watchdog_holding).lower(),
            "watchdog_trips": str(counters.watchdog_trips),
            "feedback_timeouts": str(counters.feedback_timeouts),
            "late_frames": str(counters.late_frames),
            "skipped_frames": str(counters.skipped_frames),
        }
        return DriverStatus(level, message, values)

    # ---- internals ---------------------------------------------------------------------
    def _frame_time(self, frame: int) -> float:
        return frame / self.config.fps

    def _sequence_problem(self, camera_id: int, frame: int) -> str | None:
        if frame < self._next_frame:
            return STALE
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

    def _old_positions(self, frame: int) -> np.ndarray | None:
        """The three positions of ``frame`` (realtime: the newest known), or None."""
        old = np.empty((N_CAMERAS, 2))
        for j, known in enumerate(self._positions):
            if frame in known:
                old[j] = known[frame]
            elif frame == 0 or (self.mode == "realtime" and not known):
                old[j] = self._start_mm[j]  # frame 0 is the start triangle (the contract)
            elif self.mode == "realtime":
                old[j] = known[max(known)]
            else:
                return None
        return old

    def _advance(self, now_s: float, deadline_check: bool = False) -> list[PositionReport]:
        """Answer a frame if everything it needs is in; then report its position."""
        if self._awaiting is not None:
            return []
        frame = self._frame_to_answer(now_s, deadline_check)
        old = None if frame is None else self._old_positions(frame)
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
        self.backend.command(result.positions_mm[self._index], self._frame_time(frame))
        self._pending = {t: p for t, p in self._pending.items() if t > frame}
        self._awaiting = (frame + 1, now_s)
        return self._collect(now_s)

    def _collect(self, now_s: float, deadline_check: bool = False) -> list[PositionReport]:
        """Report the awaited frame's position once the backend has it, else go on."""
        if self._awaiting is None:
            return self._advance(now_s, deadline_check)
        measured = self.backend.position_mm(self._frame_time(self._awaiting[0]))
        if measured is None:
            return []
        return self._report(self._awaiting[0], measured, now_s)

    def _report(self, frame: int, position_mm: np.ndarray, now_s: float) -> list[PositionReport]:
        position = quantise_mm(np.asarray(position_mm, dtype=np.float64).reshape(2))
        self._awaiting = None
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
