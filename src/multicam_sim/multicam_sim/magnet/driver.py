"""The magnet driver's state machine: one camera's lockstep / realtime protocol.

A magnet driver moves one camera's external magnet along the abdominal wall. This module
is the driver's core and has no rclpy import; ``nodes/magnet_driver_node.py`` is its thin
ROS shell. The checks it applies are :mod:`multicam_sim.magnet.limits`, the backends it
drives :mod:`multicam_sim.magnet.backends`. Docs: docs/magnet_driver.md, docs/safety.md.

:class:`MagnetDriver` is one state machine (start-up walk, lockstep and realtime
answering, e-stop, watchdog, faults), its transitions in the order a run meets them.

Safety
    The accepted steps of all three cameras go through
    :func:`multicam_sim.cameras.clamp_moves` (workspace and separation), jointly over the
    three cameras' old positions, so that the three drivers reach the same decision
    independently; whatever is then sent to the backend passes
    :func:`~multicam_sim.magnet.limits.safe_setpoint`. At start-up the driver reads the
    magnet first and walks it to the start triangle at the limit. E-stop, the watchdog
    (no command for ``watchdog_s``) and a fault (an asynchronous backend silent for
    ``feedback_timeout_s``) hold at the measured position.

Lockstep protocol (:class:`MagnetDriver`)
    For frame t the policy publishes the three cameras' steps stamped t / fps. Once a
    driver has all three commands of frame t and the three positions of frame t, it
    applies the joint clamp, commands its backend and reports its position for frame
    t + 1 (stamped (t + 1) / fps). A rejected command still gets an answer (the held
    position), so the sim never waits for ever; a command for any other frame is
    rejected (``stale`` / ``out_of_sequence``), so nothing old is ever replayed.

Realtime re-sync (docs/ros_graph.md)
    Realtime answers the newest complete frame within :data:`MAX_PENDING_FRAMES` of the
    frame it is at. Commands further ahead mean the driver fell behind the graph (the
    policy, this driver or the sim paused): they are kept as a re-sync candidate (the
    newest few frames), and once one of them holds all three cameras' commands, the
    driver jumps to that frame and answers it from the measured position, at the speed
    limit like any other frame (``resyncs``, ``resync_skipped_frames``). A lone command
    far ahead (a wrong stamp) never completes a frame, so it never moves the driver.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from multicam_common import topics
from multicam_common.units import quantise_mm
from multicam_sim.cameras import N_CAMERAS, clamp_moves, start_positions
from multicam_sim.config import SceneConfig
from multicam_sim.magnet.backends import MagnetBackend
from multicam_sim.magnet.limits import (
    DUPLICATE,
    FEEDBACK_RANGE_FACTOR,
    FEEDBACK_REJECT_REASONS,
    LIMIT_REASONS,
    MAX_PENDING_FRAMES,
    OUT_OF_SEQUENCE,
    REJECT_REASONS,
    RESEND_AFTER_S,
    RESYNC_CANDIDATES,
    STALE,
    START_TOLERANCE_MM,
    WRONG_FRAME_ID,
    check_driver_parameters,
    safe_setpoint,
    validate_step,
)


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
    inactive_frames: int = 0  # answered by holding while inactive (lifecycle)
    resyncs: int = 0  # realtime: jumps to a complete frame beyond the pending window
    resync_skipped_frames: int = 0  # frames those jumps left unanswered


@dataclass(frozen=True)
class DriverStatus:
    """The driver's state for /diagnostics: level 0 OK, 1 WARN, 2 ERROR."""

    level: int
    message: str
    values: dict[str, str]


STATE_LEVELS = {
    "fault": 2,
    "starting": 0,
    "ramping": 0,
    "estop": 1,
    "watchdog": 1,
    "measuring": 0,
    "running": 0,
    "inactive": 1,
}
"""The /diagnostics level of each driver state (0 OK, 1 WARN, 2 ERROR)."""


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

    Active or not (:attr:`active`, the managed node's lifecycle): an inactive driver sends
    nothing at all to its backend. Before its first activation it only reads the magnet
    (no walk, not ready); once it has been ready it answers every frame with the measured
    position (``inactive_frames``), so the graph goes on with this camera still.
    :meth:`deactivate` holds first; :meth:`activate` goes on from the newest measurement.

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
        active: whether it may command the backend from the start (a managed node starts
            inactive and calls :meth:`activate`).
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
        active: bool = True,
    ) -> None:
        check_driver_parameters(
            camera_id,
            mode,
            watchdog_s,
            0.0,
            feedback_timeout_s,
            config.max_step_mm,
            config.min_separation_mm,
        )
        self.camera_id = camera_id
        self.backend = backend
        self.config = config
        self.mode = mode
        self.watchdog_s = watchdog_s
        self.feedback_timeout_s = feedback_timeout_s
        self.realtime_deadline_s = 0.5 / config.fps
        # Realtime: a peer may be two checked steps past its newest report (one report in
        # transit, one setpoint in flight), so every setpoint keeps that much farther away.
        margin_mm = 2.0 * math.sqrt(2.0) * config.max_step_mm if mode == "realtime" else 0.0
        self.keep_away_mm = config.min_separation_mm + margin_mm
        self.backend_name = backend_name
        self.silent_backend = silent_backend
        self.counters = DriverCounters()
        self.estop = False
        self.watchdog_holding = False
        self.fault: str | None = None
        self.ready = False  # at the start position: commands are answered
        self.active = active  # may command the backend (lifecycle: active)
        self._asynchronous = bool(getattr(backend, "asynchronous", False))
        self._index = camera_id - 1
        self._start_mm = start_positions(config)
        self._pending: dict[int, _PendingFrame] = {}
        self._ahead: dict[int, _PendingFrame] = {}  # realtime: beyond the window (re-sync)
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
        # the last setpoint sent: a stack that answered it short of its target may still
        # be moving there, so the next setpoint keeps within the step of it as well
        self._sent_target_mm: np.ndarray | None = None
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
        far_ahead = reason == OUT_OF_SEQUENCE and self.mode == "realtime"
        if camera_id == self.camera_id and not far_ahead:
            if reason not in (STALE, DUPLICATE, OUT_OF_SEQUENCE):
                self._last_command_s = now_s
                self.watchdog_holding = False
            if reason is not None:
                self.counters.rejected[reason] += 1
        if reason == OUT_OF_SEQUENCE and self.mode == "realtime" and frame > self._next_frame:
            return self._resync_candidate(camera_id, frame, step_mm, now_s)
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

    def activate(self, now_s: float) -> list[PositionReport]:
        """Command the backend again: the start-up walk or the next frame, from the newest
        measurement (nothing that arrived while inactive is replayed)."""
        self.active = True
        return self._collect(now_s)

    def deactivate(self, now_s: float) -> list[PositionReport]:
        """Hold at the measured position, then send nothing to the backend until activated."""
        if self.active:
            self._hold()
        self.active = False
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
        """starting, ramping, fault, inactive, estop, watchdog, measuring or running (cheap)."""
        if self.fault is not None:
            return "fault"
        if not self.active:
            return "inactive"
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
        state = self.state
        level, message = (
            STATE_LEVELS[state],
            {
                "fault": f"fault: {self.fault}; holding position",
                "starting": "reading the magnet",
                "ramping": "walking to the start triangle at the speed limit",
                "estop": "e-stop: holding position",
                "watchdog": f"watchdog: no command for {self.watchdog_s:g} s, holding position",
                "measuring": "waiting for the backend's measurement",
                "running": "running",
                "inactive": "inactive: holding position, sending nothing to the backend",
            }[state],
        )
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
            "active": str(self.active).lower(),
            "inactive_frames": str(counters.inactive_frames),
            "resyncs": str(counters.resyncs),
            "resync_skipped_frames": str(counters.resync_skipped_frames),
        }
        if isinstance(feedback, Counter):
            reasons = getattr(self.backend, "feedback_reject_reasons", FEEDBACK_REJECT_REASONS)
            values.update({f"feedback_rejected_{r}": str(feedback[r]) for r in reasons})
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
        it like the setpoint in flight). An inactive driver sends nothing.
        """
        if self._measured_mm is None or not self.active:
            return
        self.counters.setpoints += 1
        self.backend.hold(self._frame_time(self._next_frame))
        self._sent_target_mm = self._measured_mm.copy()

    def _send(
        self,
        target_mm: np.ndarray,
        frame: int,
        keep_away_mm: np.ndarray | None,
        now_s: float,
    ) -> None:
        """Command the backend through :func:`safe_setpoint` (the move from ``frame`` on).

        A hold (``target_mm`` is the measured position) needs no keep-away list. An
        inactive driver sends nothing (the frame is answered with the measured position).
        """
        if not self.active:
            return
        measured = self._measured_mm if self._measured_mm is not None else target_mm
        if np.array_equal(target_mm, measured):
            keep_away_mm = np.zeros((0, 2))
        checked = safe_setpoint(
            target_mm, measured, keep_away_mm, self.config, self.keep_away_mm, self._sent_target_mm
        )
        position = checked.position_mm
        if checked.limited is not None:
            self.counters.limited[checked.limited] += 1
        step = float(np.max(np.abs(position - measured)))
        self.counters.max_setpoint_step_mm = max(self.counters.max_setpoint_step_mm, step)
        self.counters.setpoints += 1
        self.backend.command(position, self._frame_time(frame))
        self._sent_target_mm = position.copy()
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

    def _resync_candidate(
        self, camera_id: int, frame: int, step_mm: np.ndarray, now_s: float
    ) -> list[PositionReport]:
        """Realtime: keep a command beyond the window; jump to its frame once complete."""
        candidate = self._ahead.setdefault(frame, _PendingFrame(now_s))
        if camera_id in candidate.steps_mm:
            if camera_id == self.camera_id:
                self.counters.rejected[DUPLICATE] += 1
            return []
        candidate.steps_mm[camera_id] = step_mm
        for older in sorted(self._ahead)[:-RESYNC_CANDIDATES]:
            del self._ahead[older]  # only the newest few frames can be the graph's now
        complete = frame in self._ahead and len(candidate.steps_mm) == N_CAMERAS
        if not complete or self.fault is not None or not self.ready:
            return []
        self.counters.resyncs += 1
        self.counters.resync_skipped_frames += frame - self._next_frame
        self._pending = {frame: candidate}
        self._ahead = {t: p for t, p in self._ahead.items() if t > frame}
        self._next_frame = frame
        self._last_command_s = now_s
        self.watchdog_holding = False
        return self._advance(now_s)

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
        if not self.active:
            return report  # configured, not yet active: read the magnet, move nothing
        goal = self._start_mm[self._index]
        if np.all(np.abs(measured - goal) <= START_TOLERANCE_MM):
            self.ready = True
            self._positions[self._index][0] = measured
            self._last_reported_mm = measured.copy()
            return [*report, *self._advance(now_s)]
        peers = [self._positions[j].get(0) for j in range(N_CAMERAS) if j != self._index]
        keep_away = None if any(p is None for p in peers) else np.array(peers)
        checked = safe_setpoint(goal, measured, keep_away, self.config, self.keep_away_mm)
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
        elif not self.active:
            self.counters.inactive_frames += 1
        elif self.camera_id in steps:
            self.counters.commands_applied += 1
            self.counters.clamped += int(result.clamped[self._index])
        peers = [j for j in range(N_CAMERAS) if j != self._index]
        keep_away = np.concatenate([old[peers], result.positions_mm[peers]]) if fresh else None
        measured = self._measured_mm if self._measured_mm is not None else old[self._index]
        target = measured if self.estop or not self.active else result.positions_mm[self._index]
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
