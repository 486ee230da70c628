"""The magnet driver's limits: every command and every setpoint is checked here.

No rclpy import. Docs: docs/safety.md, docs/magnet_driver.md.

Every command is validated (:func:`validate_step`): a step with a NaN or infinite
component, or larger than ``max_step_mm`` on an axis (the speed limit, 1 mm a frame), or
in another frame than ``abdominal_wall``, is rejected with a counted reason and the camera
holds. Whatever is sent to a backend passes :func:`safe_setpoint`, the one check of every
setpoint: within ``max_step_mm`` per axis of the last *measured* position, inside the
workspace, ``min_separation_mm`` from the peers' fresh positions (a stale peer: hold).
:func:`check_driver_parameters` refuses a driver configured outside the ranges below.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from multicam_common.names import MODES
from multicam_common.units import MM_PER_M, quantise_mm
from multicam_sim.cameras import N_CAMERAS
from multicam_sim.config import SceneConfig
from multicam_sim.errors import MulticamSimError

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
# Reasons a ros2_control joint state is rejected (counted as feedback_rejected_<reason>).
MISSING_JOINT = "missing_joint"  # some of the camera's joints are in the message, not all
MALFORMED = "malformed"  # names and positions differ in length, or a name repeats
JOINT_STATE_REJECT_REASONS = (NOT_FINITE, OUT_OF_RANGE, OUT_OF_ORDER, MISSING_JOINT, MALFORMED)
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

MAX_PENDING_FRAMES = 64  # realtime: frames ahead a command may be for (else: re-sync)
RESYNC_CANDIDATES = 4  # realtime: frames beyond that window kept as re-sync candidates
STAMP_TOLERANCE_S = 1e-9  # a ROS stamp is rounded to the nanosecond
STEP_TOLERANCE_MM = 1e-9


class MagnetError(MulticamSimError):
    """Base class of the magnet driver's errors."""


class BackendLoadError(MagnetError):
    """A registered backend could not be imported or built, or is not a MagnetBackend."""


class DriverParameterError(MagnetError, ValueError):
    """A driver parameter is out of range; the message names it and why."""

    def __init__(self, name: str, value: Any, reason: str) -> None:
        super().__init__(f"invalid magnet driver parameter {name}={value!r}: {reason}")
        self.name = name
        self.value = value
        self.reason = reason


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
    separation_mm: float | None = None,
    previous_mm: np.ndarray | None = None,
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
    ``separation_mm`` (default ``min_separation_mm``) is the distance kept: a realtime
    driver adds what its peers may have moved since their newest report. ``previous_mm``,
    the setpoint sent before (a stack that answered it short of the target may still be
    going there), holds a candidate more than ``max_step_mm`` from it too (``"step"``).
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
    if previous_mm is not None and np.any(
        np.abs(candidate - previous_mm) > step + STEP_TOLERANCE_MM
    ):
        return Setpoint(measured, STEP_LIMITED)
    if np.any(np.abs(candidate - inside) > STEP_TOLERANCE_MM):
        limited = STEP_LIMITED
    elif np.any(np.abs(inside - target) > STEP_TOLERANCE_MM):
        limited = WORKSPACE_LIMITED
    if len(others) and np.any(candidate != measured):
        before = np.linalg.norm(others - measured, axis=1)
        after = np.linalg.norm(others - candidate, axis=1)
        keep_mm = config.min_separation_mm if separation_mm is None else separation_mm
        if np.any((after < keep_mm) & (after < before)):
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
