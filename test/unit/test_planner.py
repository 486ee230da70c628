"""The planner: model-based, from what the graph publishes, within every motion limit."""

from __future__ import annotations

import numpy as np
import pytest

from multicam_common.names import OBSERVATION_KIND
from multicam_policy.algorithms import make_policy
from multicam_policy.observation_builder import ObservationBuilder
from multicam_policy.planner import ScenePlanner, normals_from_grid
from multicam_policy.planner_config import PlannerConfig, PlannerConfigError, parse_settings
from multicam_sim.config import SceneConfig
from multicam_sim.episode import run_episode
from multicam_sim.scene import Scene
from multicam_sim.simulation import Simulation

SEED = 2003  # a training sequence: never tune or test the planner on Table I's seeds
FRAMES = 240


@pytest.fixture(scope="module")
def planner_run():
    return run_episode(make_policy("planner", SEED), SEED, FRAMES)


@pytest.fixture(scope="module")
def static_run():
    return run_episode(make_policy("static", SEED), SEED, FRAMES)


def test_settings_are_validated_and_parsed_from_text():
    assert parse_settings("reconstruct_weight=2, dwell_frames=15") == {
        "reconstruct_weight": 2.0,
        "dwell_frames": 15,
    }
    assert parse_settings("") == {}
    with pytest.raises(PlannerConfigError, match="unknown setting"):
        PlannerConfig().with_overrides({"speed": 3})
    with pytest.raises(PlannerConfigError, match="reconstruct_weight"):
        PlannerConfig(reconstruct_weight=float("nan"))
    with pytest.raises(PlannerConfigError, match="grid_stride"):
        PlannerConfig(grid_stride=0)
    with pytest.raises(PlannerConfigError, match="NAME=VALUE"):
        parse_settings("reconstruct_weight")
    with pytest.raises(ValueError, match="takes no planner settings"):
        make_policy("c3", 1, planner_settings={"dwell_frames": 3})


def test_normals_from_the_cloud_are_the_scene_normals():
    frame = Scene(SceneConfig(), SEED).frame(17)
    np.testing.assert_allclose(normals_from_grid(frame.points_mm), frame.normals, atol=1e-12)


def test_every_step_is_one_of_the_algorithms_moves_and_the_clamp_holds(planner_run):
    moves = np.diff(planner_run.camera_wall_mm, axis=0)
    assert set(np.unique(np.round(moves, 9))) <= {-1.0, 0.0, 1.0}
    assert set(np.unique(planner_run.actions)) <= {-1, 0, 1}
    wall = planner_run.camera_wall_mm
    assert np.all(np.abs(wall[..., 0]) <= 60.0) and np.all(np.abs(wall[..., 1]) <= 50.0)
    for i, j in ((0, 1), (0, 2), (1, 2)):
        assert np.min(np.linalg.norm(wall[:, i] - wall[:, j], axis=1)) >= 12.0


def test_it_sees_more_than_static_cameras_and_settles(planner_run, static_run):
    def fractions(record):
        views = record.n_views.reshape(len(record.n_views), -1)
        return (views >= 1).mean(), (views >= 2).mean()

    planned, static = fractions(planner_run), fractions(static_run)
    assert planned[0] > static[0] + 0.05 and planned[1] > static[1]
    moves = np.diff(planner_run.camera_wall_mm, axis=0)
    assert np.count_nonzero(np.abs(moves).sum(axis=2)) < 0.5 * moves.shape[0] * 3  # mostly held
    # Moves start on decision frames (every 4) and last whole decision intervals.
    starts = [t for t in range(1, len(moves)) if (moves[t] != moves[t - 1]).any()]
    assert all(t % 4 == 0 for t in starts)


def test_it_plans_from_the_graphs_messages_alone():
    """The observation the policy node rebuilds from the topics gives the same moves as the
    in-process one: the planner reads nothing the graph does not publish."""
    config = SceneConfig()
    simulation = Simulation(config, SEED)
    builder = ObservationBuilder(OBSERVATION_KIND["planner"], config)
    in_process, graph = ScenePlanner(0, config), ScenePlanner(0, config)
    frame = simulation.reset()
    for _ in range(80):
        observation = simulation.observation("scene", frame)
        rebuilt = builder.build(
            frame.index,
            cameras_m=frame.camera_position_mm / 1000.0,
            tool_tip_m=frame.tool_tip_mm / 1000.0,
            tissue_m=(frame.tissue_points_mm / 1000.0).astype(np.float32),
        )
        for name, value in observation.items():
            np.testing.assert_array_equal(rebuilt[name], value, err_msg=name)
        action = in_process.act(observation)
        np.testing.assert_array_equal(graph.act(rebuilt), action)
        frame = simulation.step(action)
    assert in_process.moves >= 1


def test_a_higher_reconstruct_weight_trades_visibility_for_reconstructability():
    def fractions(weight):
        policy = make_policy("planner", SEED, planner_settings={"reconstruct_weight": weight})
        views = run_episode(policy, SEED, FRAMES).n_views.reshape(FRAMES, -1)
        return (views >= 1).mean(), (views >= 2).mean()

    wide, narrow = fractions(0.5), fractions(4.0)
    assert wide[0] > narrow[0] and narrow[1] > wide[1]
