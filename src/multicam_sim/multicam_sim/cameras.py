"""The three magnetically anchored cameras on the abdominal wall (docs/spec.md section 1).

A camera's actuated state is its wall coordinate (x, y) in mm. Its 3D position is on the
breathing wall dome and its optical axis is the inward wall normal, so static cameras
still ride the breathing wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from multicam_common.units import quantise_mm
from multicam_sim.config import SceneConfig

N_CAMERAS = 3
POSITION_QUANTUM_MM = 1e-6  # 1 nm: positions live on this grid (exact mm <-> m round trip)
_PER_MM = 1e6  # 1 / POSITION_QUANTUM_MM, exactly (numpy.round(x, 6) multiplies by it)


def start_positions(config: SceneConfig) -> np.ndarray:
    """(3, 2) start wall coordinates: an equilateral triangle of radius start_radius_mm."""
    angles = np.deg2rad(config.start_angle_deg + np.array([0.0, 120.0, 240.0]))
    radius = config.start_radius_mm
    return quantise_mm(np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1))


def wall_breathing_mm(time_s: float, config: SceneConfig) -> float:
    """b(t) = A sin(2 pi f_b t), the wall's breathing offset."""
    return config.wall_breathing_mm * np.sin(2.0 * np.pi * config.breathing_hz * time_s)


def wall_height_mm(
    x_mm: np.ndarray, y_mm: np.ndarray, time_s: float, config: SceneConfig
) -> np.ndarray:
    """z_w(x, y, t) = H - (x^2 + y^2) / (2 R_w) + b(t), b(t) = A sin(2 pi f_b t)."""
    breathing = wall_breathing_mm(time_s, config)
    return config.wall_height_mm - (x_mm**2 + y_mm**2) / (2.0 * config.wall_radius_mm) + breathing


def camera_poses(
    wall_mm: np.ndarray, time_s: float, config: SceneConfig
) -> tuple[np.ndarray, np.ndarray]:
    """3D positions (3, 3) and unit optical axes (3, 3) (inward wall normals) at time_s.

    Plain float arithmetic in numpy's order (x**2 is x * x, the norm sums the squares in
    order): for three cameras that is several times cheaper than numpy's calls.
    """
    breathing = float(wall_breathing_mm(time_s, config))
    height, radius = config.wall_height_mm, config.wall_radius_mm
    two_radius = 2.0 * radius
    positions, axes = [], []
    for x, y in np.asarray(wall_mm, dtype=np.float64).tolist():
        positions.append((x, y, height - (x * x + y * y) / two_radius + breathing))
        # The wall's upward normal is (x/R, y/R, 1); the camera looks the other way.
        ax, ay, az = -(x / radius), -(y / radius), -1.0
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        axes.append((ax / norm, ay / norm, az / norm))
    return np.array(positions), np.array(axes)


@dataclass(frozen=True)
class MoveResult:
    """Outcome of one frame's joint move: new positions and which cameras were clamped."""

    positions_mm: np.ndarray  # (3, 2)
    clamped: np.ndarray  # (3,) bool: the command was altered (workspace) or dropped (separation)


def action_to_delta_mm(action: np.ndarray, config: SceneConfig) -> np.ndarray:
    """(6,) action in {-1, 0, +1} (dx1, dy1, dx2, dy2, dx3, dy3) -> (3, 2) steps in mm."""
    action = np.asarray(action)
    if action.shape not in ((6,), (3, 2)):
        raise ValueError(
            f"an action has 6 components (dx1, dy1, ..., dy3), got shape {action.shape}"
        )
    return action.reshape(N_CAMERAS, 2).astype(np.float64) * config.max_step_mm


def clamp_moves(old_mm: np.ndarray, delta_mm: np.ndarray, config: SceneConfig) -> MoveResult:
    """Apply one frame's steps jointly, keeping the workspace and the separation.

    1. Each camera's proposal is clipped per axis to |x| <= workspace_x_mm,
       |y| <= workspace_y_mm.
    2. Camera i's move is dropped (it holds position) if its clipped proposal comes closer
       than min_separation_mm to another camera's old position or clipped proposal.

    Whatever the outcome, no two cameras end closer than min_separation_mm if they started
    at least that far apart: a moving camera keeps the distance to the other's old *and*
    proposed position, and a holding camera is covered by the other's check. Only old
    positions and all three commands are needed, so each magnet driver can evaluate this
    on its own and the three agree.
    """
    old = np.asarray(old_mm, dtype=np.float64).reshape(N_CAMERAS, 2).tolist()
    delta = np.asarray(delta_mm, dtype=np.float64).reshape(N_CAMERAS, 2).tolist()
    limit_x, limit_y = config.workspace_x_mm, config.workspace_y_mm
    # Plain floats, the same operations as numpy's clip, round(x, 6) and sums of squares:
    # for three cameras several times cheaper than numpy's calls (and the magnet drivers
    # need no compiler).
    proposal, clamped = [], []
    for (old_x, old_y), (step_x, step_y) in zip(old, delta, strict=True):
        wanted_x, wanted_y = old_x + step_x, old_y + step_y
        x = _quantised(min(max(wanted_x, -limit_x), limit_x))
        y = _quantised(min(max(wanted_y, -limit_y), limit_y))
        proposal.append((x, y))
        clamped.append(abs(x - wanted_x) > 1e-9 or abs(y - wanted_y) > 1e-9)
    new = list(proposal)
    min_sq = config.min_separation_mm**2
    for i, (x, y) in enumerate(proposal):
        if x == old[i][0] and y == old[i][1]:  # does not move
            continue
        for j in range(N_CAMERAS):
            if j == i:
                continue
            too_close_old = _distance_sq(x, y, *old[j]) < min_sq
            too_close_new = _distance_sq(x, y, *proposal[j]) < min_sq
            if too_close_old or too_close_new:
                new[i] = old[i]
                clamped[i] = True
                break
    positions = np.array([(_quantised(x), _quantised(y)) for x, y in new])
    return MoveResult(positions_mm=positions, clamped=np.array(clamped))


def _quantised(value: float) -> float:
    """One coordinate as quantise_mm gives it: numpy.round(value, 6) + 0.0, that is
    rint(value * 1e6) / 1e6 (round() rounds half to even, as rint), -0.0 made 0.0."""
    scaled = value * _PER_MM
    if not math.isfinite(scaled):
        return scaled / _PER_MM + 0.0  # rint keeps inf and nan
    return round(scaled) / _PER_MM + 0.0


def _distance_sq(ax: float, ay: float, bx: float, by: float) -> float:
    dx, dy = ax - bx, ay - by
    return dx * dx + dy * dy
