"""The three magnetically anchored cameras on the abdominal wall (docs/spec.md section 1).

A camera's actuated state is its wall coordinate (x, y) in mm. Its 3D position is on the
breathing wall dome and its optical axis is the inward wall normal, so static cameras
still ride the breathing wall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multicam_sim.config import SceneConfig

N_CAMERAS = 3
POSITION_QUANTUM_MM = 1e-6  # 1 nm: positions live on this grid (exact mm <-> m round trip)


def quantise_mm(positions_mm: np.ndarray) -> np.ndarray:
    """Round wall positions to the 1 nm grid, so that mm -> m -> mm through ROS is exact."""
    return np.round(np.asarray(positions_mm, dtype=np.float64), 6) + 0.0


def start_positions(config: SceneConfig) -> np.ndarray:
    """(3, 2) start wall coordinates: an equilateral triangle of radius start_radius_mm."""
    angles = np.deg2rad(config.start_angle_deg + np.array([0.0, 120.0, 240.0]))
    radius = config.start_radius_mm
    return quantise_mm(np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1))


def wall_height_mm(
    x_mm: np.ndarray, y_mm: np.ndarray, time_s: float, config: SceneConfig
) -> np.ndarray:
    """z_w(x, y, t) = H - (x^2 + y^2) / (2 R_w) + b(t), b(t) = A sin(2 pi f_b t)."""
    breathing = config.wall_breathing_mm * np.sin(2.0 * np.pi * config.breathing_hz * time_s)
    return config.wall_height_mm - (x_mm**2 + y_mm**2) / (2.0 * config.wall_radius_mm) + breathing


def camera_poses(
    wall_mm: np.ndarray, time_s: float, config: SceneConfig
) -> tuple[np.ndarray, np.ndarray]:
    """3D positions (3, 3) and unit optical axes (3, 3) (inward wall normals) at time_s."""
    x, y = wall_mm[:, 0], wall_mm[:, 1]
    positions = np.stack([x, y, wall_height_mm(x, y, time_s, config)], axis=1)
    # The wall's upward normal is (x/R, y/R, 1); the camera looks the other way.
    axes = -np.stack(
        [x / config.wall_radius_mm, y / config.wall_radius_mm, np.ones_like(x)], axis=1
    )
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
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
    old = np.asarray(old_mm, dtype=np.float64).reshape(N_CAMERAS, 2)
    delta = np.asarray(delta_mm, dtype=np.float64).reshape(N_CAMERAS, 2)
    limits = np.array([config.workspace_x_mm, config.workspace_y_mm])
    wanted = old + delta
    proposal = quantise_mm(np.clip(wanted, -limits, limits))
    clamped = np.any(np.abs(proposal - wanted) > 1e-9, axis=1)
    moves = np.any(proposal != old, axis=1)
    new = proposal.copy()
    min_sq = config.min_separation_mm**2
    for i in range(N_CAMERAS):
        if not moves[i]:
            continue
        for j in range(N_CAMERAS):
            if j == i:
                continue
            too_close_old = np.sum((proposal[i] - old[j]) ** 2) < min_sq
            too_close_new = np.sum((proposal[i] - proposal[j]) ** 2) < min_sq
            if too_close_old or too_close_new:
                new[i] = old[i]
                clamped[i] = True
                break
    return MoveResult(positions_mm=quantise_mm(new), clamped=clamped)
