"""The three magnetically anchored cameras on the abdominal wall (docs/spec.md section 1).

A camera's actuated state is its wall coordinate (x, y) in mm. Its 3D position is on the
breathing wall dome and its optical axis is the inward wall normal, so static cameras
still ride the breathing wall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from multicam_sim.config import SceneConfig

N_CAMERAS = 3
POSITION_QUANTUM_MM = 1e-6  # 1 nm: positions live on this grid (exact mm <-> m round trip)
_PER_MM = 1e6  # 1 / POSITION_QUANTUM_MM, exactly (numpy.round(x, 6) multiplies by it)


def quantise_mm(positions_mm: np.ndarray) -> np.ndarray:
    """Round wall positions to the 1 nm grid, so that mm -> m -> mm through ROS is exact."""
    return np.round(np.asarray(positions_mm, dtype=np.float64), 6) + 0.0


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
    """3D positions (3, 3) and unit optical axes (3, 3) (inward wall normals) at time_s."""
    return _poses_kernel(
        np.ascontiguousarray(wall_mm, dtype=np.float64),
        config.wall_height_mm,
        2.0 * config.wall_radius_mm,
        config.wall_radius_mm,
        wall_breathing_mm(time_s, config),
    )


@njit(cache=True)
def _poses_kernel(wall, height, two_radius, radius, breathing):  # pragma: no cover - compiled
    """wall_height_mm per camera, and the wall's upward normal (x/R, y/R, 1) turned inward
    and normalised (as numpy.linalg.norm sums the squares: in order)."""
    n = wall.shape[0]
    positions = np.empty((n, 3))
    axes = np.empty((n, 3))
    for i in range(n):
        x, y = wall[i, 0], wall[i, 1]
        positions[i, 0], positions[i, 1] = x, y
        positions[i, 2] = height - (x * x + y * y) / two_radius + breathing
        ax, ay, az = -(x / radius), -(y / radius), -1.0
        norm = np.sqrt(ax * ax + ay * ay + az * az)
        axes[i, 0], axes[i, 1], axes[i, 2] = ax / norm, ay / norm, az / norm
    return positions, axes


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
    old = np.ascontiguousarray(old_mm, dtype=np.float64).reshape(N_CAMERAS, 2)
    delta = np.ascontiguousarray(delta_mm, dtype=np.float64).reshape(N_CAMERAS, 2)
    positions, clamped = _clamp_kernel(
        old, delta, config.workspace_x_mm, config.workspace_y_mm, config.min_separation_mm**2
    )
    return MoveResult(positions_mm=positions, clamped=clamped)


@njit(cache=True)
def _quantised(value):  # pragma: no cover - compiled
    """One coordinate as quantise_mm gives it: numpy.round(value, 6) + 0.0 (that is
    rint(value * 1e6) / 1e6, and -0.0 made 0.0)."""
    return np.rint(value * _PER_MM) / _PER_MM + 0.0


@njit(cache=True)
def _clamp_kernel(old, delta, limit_x, limit_y, min_sq):  # pragma: no cover - compiled
    """clamp_moves on (n, 2) arrays: the new positions and which cameras were clamped."""
    n = old.shape[0]
    proposal = np.empty((n, 2))
    clamped = np.zeros(n, dtype=np.bool_)
    moves = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        for axis in range(2):
            limit = limit_x if axis == 0 else limit_y
            wanted = old[i, axis] + delta[i, axis]
            proposal[i, axis] = _quantised(np.minimum(np.maximum(wanted, -limit), limit))
            if abs(proposal[i, axis] - wanted) > 1e-9:
                clamped[i] = True
            if proposal[i, axis] != old[i, axis]:
                moves[i] = True
    new = proposal.copy()
    for i in range(n):
        if not moves[i]:
            continue
        for j in range(n):
            if j == i:
                continue
            to_old_x, to_old_y = proposal[i, 0] - old[j, 0], proposal[i, 1] - old[j, 1]
            to_new_x, to_new_y = proposal[i, 0] - proposal[j, 0], proposal[i, 1] - proposal[j, 1]
            too_close_old = to_old_x * to_old_x + to_old_y * to_old_y < min_sq
            too_close_new = to_new_x * to_new_x + to_new_y * to_new_y < min_sq
            if too_close_old or too_close_new:
                new[i, 0], new[i, 1] = old[i, 0], old[i, 1]
                clamped[i] = True
                break
    for i in range(n):
        for axis in range(2):
            new[i, axis] = _quantised(new[i, axis])
    return new, clamped
