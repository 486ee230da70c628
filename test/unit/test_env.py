"""MulticamEnv: Gymnasium's checker, observations per algorithm, truncation, info."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from multicam_common.names import ALGORITHMS
from multicam_sim.env import MulticamEnv


@pytest.mark.parametrize("algorithm", ["c1", "jerk", "q3d"])
def test_env_passes_the_gymnasium_checker(algorithm):
    check_env(MulticamEnv(algorithm, seed=5, frames=30), skip_render_check=True)


def test_image_observations_hide_the_channels_an_algorithm_does_not_see():
    observations = {}
    for algorithm in ("c1", "c2", "c3"):
        env = MulticamEnv(algorithm, seed=4, frames=10)
        env.reset()
        for _ in range(3):
            observation, *_ = env.step(np.array([2, 1, 0, 1, 1, 2]))
        observations[algorithm] = observation
    c1, c2, c3 = observations["c1"], observations["c2"], observations["c3"]
    assert not c1[..., 1:].any() and c1[..., 0].any()
    assert not c2[..., 2].any() and np.array_equal(c2[..., :2], c3[..., :2])
    assert c3[..., 2].any()


def test_jerk_observation_carries_the_last_six_applied_moves():
    env = MulticamEnv("jerk", seed=4, frames=20)
    env.reset()
    actions = [np.array([2, 1, 1, 0, 1, 1]), np.array([1, 1, 1, 1, 0, 2])]
    for action in actions:
        observation, *_ = env.step(action)
    motion = observation["motion"]
    assert motion.shape == (6, 6) and motion.dtype == np.float32
    np.testing.assert_array_equal(motion[-2], actions[0] - 1)
    np.testing.assert_array_equal(motion[-1], actions[1] - 1)
    assert not motion[:-2].any()


def test_keypoints_are_metres_with_cameras_first():
    env = MulticamEnv("q3d", seed=4, frames=10)
    observation, _ = env.reset()
    frame = env.frame
    np.testing.assert_allclose(
        observation[:9], (frame.camera_position_mm / 1000.0).ravel().astype(np.float32)
    )
    np.testing.assert_allclose(observation[9:12], frame.tool_tip_mm / 1000.0, rtol=1e-6)


def test_episode_truncates_after_the_requested_frames():
    env = MulticamEnv("c3", seed=2, frames=12)
    env.reset()
    flags = [env.step(np.ones(6, dtype=int))[3] for _ in range(11)]
    assert flags == [False] * 10 + [True]


def test_info_reports_view_statistics():
    env = MulticamEnv("c3", seed=2, frames=12)
    _, info = env.reset()
    counts = info["n_views_counts"]
    assert counts.sum() == 19200
    assert info["M_V"] == pytest.approx(counts[1:].sum() / 19200)
    assert info["M_R"] <= info["M_V"]


def test_invalid_action_and_algorithm_are_refused():
    env = MulticamEnv("c3", seed=2, frames=12)
    env.reset()
    with pytest.raises(ValueError, match="6 integers"):
        env.step(np.array([3, 0, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="unknown algorithm"):
        MulticamEnv("c4")
    assert set(ALGORITHMS) == {"static", "random", "q3d", "c1", "c2", "c3", "jerk", "planner"}
