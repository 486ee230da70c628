"""Behaviour cloning: `multicam train jerk --imitate planner` fits jerk's network to the
planner's moves (worker processes, real torch), and a clone can be cloned on (DAgger)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from multicam_bringup import cli
from multicam_policy.algorithms import make_policy
from multicam_policy.checkpoint import load_checkpoint
from multicam_policy.config import default_config
from multicam_policy.imitation import ImitationConfig, ImitationError, collect, discounted_returns
from multicam_sim.config import SceneConfig
from multicam_sim.episode import run_episode

pytestmark = pytest.mark.one_core  # one worker process, one thread (helpers/workers.py)

SHORT = ["--set", "episode_frames=60", "--set", "position_input=true"]


def test_returns_are_discounted_to_the_end_with_the_tail_bootstrapped():
    returns = discounted_returns(np.array([1.0, 0.0, 2.0]), 0.5)
    tail = 2.0 / (1 - 0.5)  # the last reward as if it went on
    assert returns.tolist() == [
        1.0 + 0.25 * (2.0 + 0.5 * tail) - 0.0,
        0.5 * (2.0 + 0.5 * tail),
        2.0 + 0.5 * tail,
    ]


def test_demonstrations_hold_the_learners_inputs_and_the_planners_moves():
    config = default_config("jerk").replace(episode_frames=60, position_input=True)
    scene = SceneConfig().to_dict()
    data = collect(
        "jerk",
        2,
        run_seed=3,
        config=config,
        scene_config=scene,
        planner_settings={},
        noise=0.0,
        workers=1,
        progress=False,
    )
    assert len(data) == 2 * 15  # a decision every 4 frames of 60
    assert data.images.shape == (30, 3, 120, 160) and data.images.dtype == np.uint8
    assert data.motion.shape == (30, 42)  # 36 moves, then the 6 wall coordinates / 50 mm
    assert set(np.unique(data.actions)) <= {0, 1, 2}
    assert (data.actions != 1).any()  # the planner moves from the start triangle


def test_a_clone_is_an_inference_checkpoint_that_acts_and_records_how_it_was_made(tmp_path):
    out = tmp_path / "clone"
    clone = ["train", "jerk", "--imitate", "planner", "--workers", "1", "--quiet", *SHORT]
    status = cli.main([*clone, "--frames", "120", "--out", str(out), "--imitate-set", "epochs=2"])
    assert status == 0
    checkpoint = load_checkpoint(out / "jerk.pt", algorithm="jerk")
    assert checkpoint.inference_only and checkpoint.frames == 0
    imitation = checkpoint.run["imitation"]
    assert imitation["teacher"] == "planner" and imitation["episodes"] == 2
    assert len(imitation["epochs"]) == 2
    assert imitation["epochs"][1]["cross_entropy"] < imitation["epochs"][0]["cross_entropy"]
    assert "--imitate planner" in checkpoint.run["command"]
    policy = make_policy("jerk", 1, checkpoint=str(out / "jerk.pt"))
    record = run_episode(policy, 2003, 40)
    assert set(np.unique(record.actions)) <= {-1, 0, 1}
    # DAgger: the clone acts on part of the decisions and starts the next fit.
    again = tmp_path / "again"
    student = ["--init-from", str(out / "jerk.pt"), "--imitate-set", "epochs=1"]
    status = cli.main([*clone, "--frames", "60", "--out", str(again), *student])
    assert status == 0
    second = load_checkpoint(again / "jerk.pt", algorithm="jerk")
    assert second.run["init_from"]["path"] == str(out / "jerk.pt")
    changed = [
        k
        for k in checkpoint.model_state
        if not torch.equal(second.model_state[k], checkpoint.model_state[k])
    ]
    assert changed


def test_bad_imitation_settings_are_named(tmp_path, capsys):
    with pytest.raises(ImitationError, match="noise"):
        ImitationConfig(noise=2.0)
    with pytest.raises(ImitationError, match="unknown imitation setting 'speed'"):
        ImitationConfig().replace(speed=1)
    argv = ["train", "jerk", "--frames", "60", "--out", str(tmp_path / "x"), "--quiet"]
    status = cli.main([*argv, "--imitate", "teacher"])
    assert status == 2 and "unknown teacher 'teacher'" in capsys.readouterr().err
    status = cli.main(["train", "jerk", "--imitate", "planner", "--out", str(tmp_path / "y")])
    assert status == 2 and "--frames" in capsys.readouterr().err
