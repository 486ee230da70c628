"""State channels (SPEC 2) and the extrinsic reward terms (SPEC 3) on hand-made inputs."""

from __future__ import annotations

import numpy as np
import pytest

from multicam_sim.config import SceneConfig
from multicam_sim.reward import extrinsic_reward, jerk_penalty
from multicam_sim.simulation import Simulation
from multicam_sim.state import StalenessTracker, compose_state, red_channel, tool_weight_channel

CONFIG = SceneConfig()
SHAPE = (CONFIG.grid_rows, CONFIG.grid_cols)


def test_red_channel_steps_by_fifty_per_camera():
    n_views = np.array([[0, 1], [2, 3]], dtype=np.uint8)
    assert red_channel(n_views, CONFIG).tolist() == [[0, 50], [100, 150]]


def test_green_channel_is_staleness_since_last_reconstruction():
    tracker = StalenessTracker((1, 3), CONFIG)
    seen = np.array([[True, False, False]])
    green = tracker.update(seen)
    assert green.tolist() == [[0, 255, 255]]  # never-seen points are maximally stale
    for k in range(1, 31):
        green = tracker.update(np.array([[False, False, k == 30]]))
    expected = round(255 * (1 - np.exp(-30 / 30.0)))
    assert green.tolist() == [[expected, 255, 0]]


def test_blue_channel_weights_points_by_distance_to_the_tool_tip():
    points = np.array([[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 0.0, 30.0]]])
    blue = tool_weight_channel(points, np.zeros(3), CONFIG)
    assert blue.tolist() == [[255, round(255 * np.exp(-0.5)), round(255 * np.exp(-4.5))]]


def test_simulated_state_channels_take_their_documented_values():
    simulation = Simulation(CONFIG, 1000)
    frame = simulation.reset()
    for _ in range(5):
        frame = simulation.step(np.array([1, 0, -1, 0, 0, 1]))
    red = frame.state[..., 0]
    assert set(np.unique(red)) <= {0, 50, 100, 150}
    np.testing.assert_array_equal(red, 50 * frame.n_views)
    green = frame.state[..., 1]
    assert np.all(green[frame.n_views >= 2] == 0)
    assert green.max() == 255


def full_state(red: int, blue: int) -> np.ndarray:
    return compose_state(
        np.full(SHAPE, red, np.uint8), np.zeros(SHAPE, np.uint8), np.full(SHAPE, blue, np.uint8)
    )


def test_reward_of_a_fully_reconstructed_stale_scene_near_the_tool_is_one():
    terms = extrinsic_reward(
        full_state(100, 255), np.full(SHAPE, 255, np.uint8), 0.0, False, CONFIG
    )
    assert terms.coverage == pytest.approx(0.5)
    assert terms.staleness == pytest.approx(0.25)
    assert terms.tool == pytest.approx(0.25)
    assert terms.total == pytest.approx(1.0)


def test_reward_terms_on_a_half_covered_scene():
    state = full_state(0, 0)
    state[:60, :, 0] = 150  # top half seen by three cameras
    state[:60, :, 2] = 51
    previous_green = np.zeros(SHAPE, np.uint8)
    previous_green[:30] = 255  # a quarter of the scene was stale
    terms = extrinsic_reward(state, previous_green, 0.0, False, CONFIG)
    assert terms.coverage == pytest.approx(0.5 * 0.5)  # min(R, 100) over half the points
    assert terms.staleness == pytest.approx(0.25 * 0.5)  # stale & covered / visible
    assert terms.tool == pytest.approx(0.25 * 0.5 * 51 / 255)


def test_no_visible_point_gives_zero_normalised_terms():
    terms = extrinsic_reward(full_state(0, 255), np.full(SHAPE, 255, np.uint8), 0.0, False, CONFIG)
    assert (terms.coverage, terms.staleness, terms.tool) == (0.0, 0.0, 0.0)


def test_jerk_penalty_of_a_start_from_rest():
    history = np.zeros((7, 3, 2))
    history[-1, 0, 0] = 1.0  # camera 1 takes one 1 mm step from rest
    # third difference 1 mm/frame^3 in the last frame, averaged over 4 -> 0.25; / (3 kappa_m)
    assert jerk_penalty(history, CONFIG) == pytest.approx(0.25 / (3 * CONFIG.motion_penalty_scale))
    paper = CONFIG.replace(motion_penalty_scale=0.2)  # the paper's value, 25x as harsh
    assert jerk_penalty(history, paper) == pytest.approx(0.25 / 0.6)
    constant_velocity = np.arange(7)[:, None, None] * np.ones((7, 3, 2))
    assert jerk_penalty(constant_velocity, CONFIG) == pytest.approx(0.0)


def test_jerk_penalty_is_subtracted_only_for_the_jerk_algorithm():
    plain, penalised = Simulation(CONFIG, 3), Simulation(CONFIG, 3, motion_penalty=True)
    plain.reset(), penalised.reset()
    for action in ([1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]):
        a, b = plain.step(np.array(action)), penalised.step(np.array(action))
    assert a.reward.jerk_penalty == b.reward.jerk_penalty > 0
    assert a.reward.total - b.reward.total == pytest.approx(a.reward.jerk_penalty)
