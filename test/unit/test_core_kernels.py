"""Issue 13's rewrites (numba kernels, plain-float code) against the numpy code they
replaced, on random inputs: equal to the last bit (the magnet drivers and the sim must
keep agreeing, and the jerk reward of the shipped checkpoints must not move)."""

from __future__ import annotations

import numpy as np
import pytest

from multicam_common.units import quantise_mm
from multicam_sim.cameras import camera_poses, clamp_moves
from multicam_sim.config import SceneConfig
from multicam_sim.reward import history_length, jerk_penalty
from multicam_sim.state import StalenessTracker, tool_weight_channel
from multicam_sim.visibility import _bin

CONFIG = SceneConfig()


def numpy_clamp_moves(old_mm, delta_mm, config):
    """cameras.clamp_moves as it was at a5a3dd1."""
    old = np.asarray(old_mm, dtype=np.float64).reshape(3, 2)
    delta = np.asarray(delta_mm, dtype=np.float64).reshape(3, 2)
    limits = np.array([config.workspace_x_mm, config.workspace_y_mm])
    wanted = old + delta
    proposal = quantise_mm(np.clip(wanted, -limits, limits))
    clamped = np.any(np.abs(proposal - wanted) > 1e-9, axis=1)
    moves = np.any(proposal != old, axis=1)
    new = proposal.copy()
    min_sq = config.min_separation_mm**2
    for i in range(3):
        if not moves[i]:
            continue
        for j in range(3):
            if j == i:
                continue
            too_close_old = np.sum((proposal[i] - old[j]) ** 2) < min_sq
            too_close_new = np.sum((proposal[i] - proposal[j]) ** 2) < min_sq
            if too_close_old or too_close_new:
                new[i] = old[i]
                clamped[i] = True
                break
    return quantise_mm(new), clamped


def numpy_jerk_penalty(history, config):
    """reward.jerk_penalty as it was at a5a3dd1."""
    recent = np.asarray(history, dtype=np.float64)[-history_length(config) :]
    jerk = recent[3:] - 3 * recent[2:-1] + 3 * recent[1:-2] - recent[:-3]
    smoothed = jerk.mean(axis=0)
    return float(np.linalg.norm(smoothed, axis=1).sum() / (3.0 * config.motion_penalty_scale))


@pytest.mark.parametrize("seed", range(4))
def test_clamp_moves_equals_the_numpy_version(seed):
    rng = np.random.default_rng(seed)
    limits = np.array([CONFIG.workspace_x_mm, CONFIG.workspace_y_mm])
    for _ in range(3000):
        # Positions off the 1 nm grid, at and beyond the workspace, and close together.
        old = rng.uniform(-1.1, 1.1, (3, 2)) * limits
        if rng.random() < 0.5:
            old = quantise_mm(old)
        if rng.random() < 0.3:
            old[1] = old[0] + rng.uniform(-13.0, 13.0, 2)
        delta = rng.integers(-1, 2, (3, 2)) * rng.choice([1.0, 0.3, 1e-7])
        result = clamp_moves(old, delta, CONFIG)
        positions, clamped = numpy_clamp_moves(old, delta, CONFIG)
        assert result.positions_mm.tobytes() == positions.tobytes(), (old, delta)
        assert result.clamped.tolist() == clamped.tolist(), (old, delta)


@pytest.mark.parametrize("kappa_m", [5.0, 0.2, 0.37])
def test_jerk_penalty_equals_the_numpy_version(kappa_m):
    config = SceneConfig(motion_penalty_scale=kappa_m)
    rng = np.random.default_rng(1)
    for _ in range(3000):
        start = rng.uniform(-50.0, 50.0, (3, 2))
        steps = rng.integers(-1, 2, (history_length(config), 3, 2)) * rng.choice([1.0, 0.7])
        history = quantise_mm(start + np.cumsum(steps, axis=0))
        assert jerk_penalty(history, config) == numpy_jerk_penalty(history, config)


def test_depth_buffer_bin_equals_the_divisions_also_at_bin_edges():
    rng = np.random.default_rng(2)
    extent, bin_rad, bins = 0.2682, 0.008, 69
    # Numerators whose quotient lands on, or a few ulps off, a bin edge, and random ones.
    depth = rng.uniform(10.0, 250.0, 40000)
    edges = rng.integers(0, bins, 40000) * bin_rad - extent
    numerator = edges * depth
    numerator[::2] = np.nextafter(numerator[::2], np.inf * rng.choice([-1, 1], 20000))
    numerator[::5] = rng.uniform(-extent, extent, 8000) * depth[::5]
    near_edge = 0
    for n, d in zip(numerator, depth, strict=True):
        exact = min(max(int((n / d + extent) / bin_rad), 0), bins - 1)
        assert _bin(n, d, 1.0 / d, extent, bin_rad, 1.0 / bin_rad, bins) == exact, (n, d)
        q = (n * (1.0 / d) + extent) * (1.0 / bin_rad)
        near_edge += abs(q - np.rint(q)) < 1e-6
    assert near_edge > 10000  # the division path was taken


def numpy_camera_poses(wall_mm, time_s, config):
    """cameras.camera_poses as it was at a5a3dd1."""
    x, y = wall_mm[:, 0], wall_mm[:, 1]
    breathing = config.wall_breathing_mm * np.sin(2.0 * np.pi * config.breathing_hz * time_s)
    z = config.wall_height_mm - (x**2 + y**2) / (2.0 * config.wall_radius_mm) + breathing
    positions = np.stack([x, y, z], axis=1)
    axes = -np.stack(
        [x / config.wall_radius_mm, y / config.wall_radius_mm, np.ones_like(x)], axis=1
    )
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return positions, axes


def test_camera_poses_equal_the_numpy_version():
    rng = np.random.default_rng(3)
    for _ in range(3000):
        wall = quantise_mm(rng.uniform(-60.0, 60.0, (3, 2)))
        time_s = rng.integers(0, 1000) / CONFIG.fps
        positions, axes = camera_poses(wall, time_s, CONFIG)
        old_positions, old_axes = numpy_camera_poses(wall, time_s, CONFIG)
        assert positions.tobytes() == old_positions.tobytes(), wall
        assert axes.tobytes() == old_axes.tobytes(), wall


def test_tool_weight_of_the_state_pass_equals_exp_at_every_rounding_edge():
    """B from the state pass's table equals round(255 exp(-d^2 / 2 sigma^2)) evaluated
    directly, also for distances on the edges where B steps (255 exp(-x) = k + 1/2)."""
    rng = np.random.default_rng(4)
    two_sigma_sq = 2.0 * CONFIG.tool_weight_sigma_mm**2
    edges = -np.log((np.arange(255) + 0.5) / 255.0) * two_sigma_sq  # d^2 at each step
    d_sq = np.concatenate(
        [
            np.repeat(edges, 40) * (1.0 + rng.normal(0.0, 1e-12, 255 * 40)),
            rng.uniform(0.0, 1600.0, 60000),
        ]
    )
    d_sq = d_sq[: (len(d_sq) // 160) * 160]
    direction = rng.normal(size=(len(d_sq), 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    tip = np.array([1.0, -2.0, 3.0])
    points = (tip + direction * np.sqrt(d_sq)[:, None]).reshape(-1, 160, 3)
    tracker = StalenessTracker(points.shape[:2], CONFIG)
    visible = np.zeros((3, *points.shape[:2]), dtype=bool)
    previous_green = np.zeros(points.shape[:2], dtype=np.uint8)
    blue = tracker.advance(visible, points, tip, previous_green).state[..., 2]
    np.testing.assert_array_equal(blue, tool_weight_channel(points, tip, CONFIG))
