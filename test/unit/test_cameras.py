"""Camera kinematics on the wall: start, breathing, workspace and separation clamping."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from multicam_common.units import quantise_mm
from multicam_sim.cameras import clamp_moves, start_positions
from multicam_sim.config import SceneConfig
from multicam_sim.simulation import Simulation

CONFIG = SceneConfig()


def pairwise_min(positions: np.ndarray) -> float:
    return min(np.linalg.norm(a - b) for a, b in itertools.combinations(positions, 2))


def test_start_is_an_equilateral_triangle_of_radius_15():
    start = start_positions(CONFIG)
    np.testing.assert_allclose(np.linalg.norm(start, axis=1), 15.0)
    np.testing.assert_allclose(pairwise_min(start), 15.0 * np.sqrt(3.0))


def test_breathing_moves_static_cameras_in_3d_but_not_on_the_wall():
    simulation = Simulation(CONFIG, seed=7)
    frames = [simulation.reset()] + [simulation.step(np.zeros(6, int)) for _ in range(60)]
    walls = np.array([f.camera_wall_mm for f in frames])
    heights = np.array([f.camera_position_mm[:, 2] for f in frames])
    assert np.all(walls == walls[0])
    assert np.ptp(heights[:, 0]) > 4.9  # b(t) = 5 mm sin(2 pi 0.25 t): 0 -> 5 mm in 1 s
    axes = np.array([f.camera_axis for f in frames])
    np.testing.assert_allclose(np.linalg.norm(axes, axis=-1), 1.0)
    assert np.all(axes[..., 2] < -0.99)  # looking down, along the inward normal


def test_workspace_edge_clips_the_move_per_axis():
    old = np.array([[60.0, 0.0], [0.0, -50.0], [-30.0, 20.0]])
    delta = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 0.0]])
    result = clamp_moves(old, delta, CONFIG)
    np.testing.assert_array_equal(result.positions_mm, [[60.0, 1.0], [1.0, -50.0], [-31.0, 20.0]])
    assert result.clamped.tolist() == [True, True, False]


def test_cameras_moving_towards_each_other_stop_at_the_separation():
    old = np.array([[0.0, 0.0], [12.5, 0.0], [-40.0, 40.0]])
    delta = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    result = clamp_moves(old, delta, CONFIG)
    np.testing.assert_array_equal(result.positions_mm, old)
    assert result.clamped.tolist() == [True, True, False]
    apart = clamp_moves(old, -delta, CONFIG)
    np.testing.assert_array_equal(apart.positions_mm[:2], [[-1.0, 0.0], [13.5, 0.0]])


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(st.integers(-60, 60), st.integers(-50, 50)), min_size=3, max_size=3),
    st.lists(st.integers(-1, 1), min_size=6, max_size=6),
)
def test_joint_clamping_never_breaks_separation_or_workspace(points, action):
    old = quantise_mm(np.array(points, dtype=float) * np.array([1.0, 1.0]))
    if pairwise_min(old) < CONFIG.min_separation_mm:
        return
    result = clamp_moves(old, np.array(action, dtype=float).reshape(3, 2), CONFIG)
    assert pairwise_min(result.positions_mm) >= CONFIG.min_separation_mm
    assert np.all(np.abs(result.positions_mm[:, 0]) <= CONFIG.workspace_x_mm)
    assert np.all(np.abs(result.positions_mm[:, 1]) <= CONFIG.workspace_y_mm)
    assert np.all(np.abs(result.positions_mm - old) <= 1.0)


def test_positions_survive_the_metre_round_trip_exactly():
    rng = np.random.default_rng(0)
    positions = quantise_mm(start_positions(CONFIG) + rng.integers(-40, 40, size=(3, 2)))
    back = quantise_mm((positions / 1000.0) * 1000.0)
    np.testing.assert_array_equal(back, positions)
