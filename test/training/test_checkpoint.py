"""Checkpoints: round trip, mismatch errors, resume, Ctrl-C, reproducible evaluation."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from multicam_policy.algorithms.learned import LearnedPolicy
from multicam_policy.checkpoint import (
    MAX_BYTES,
    Checkpoint,
    CheckpointError,
    agent_from_checkpoint,
    load_checkpoint,
    save_checkpoint,
    shipped_checkpoint_path,
    warm_start,
)
from multicam_policy.config import default_config
from multicam_policy.icm import CuriosityAgent
from multicam_policy.models import MOTION_SHAPE, observation_layout
from multicam_policy.toy_env import MatchTargetEnv
from multicam_policy.train import TrainingError, read_log, snapshot_path, train

from helpers.checkpoints import toy_train, untrained_checkpoint

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

SMALL = {
    "hidden_units": 32,
    "icm_feature_units": 32,
    "conv_channels": 8,
    "log_every_frames": 200,
    "checkpoint_every_frames": 400,
    "episode_frames": 100,
    "action_repeat": 1,
}
SCENE = {"view_intensity": 50, "staleness_tau_frames": 30.0, "frames": 1000}


def _checkpoint(algorithm: str, config=None, scene=SCENE, frames: int = 123) -> Checkpoint:
    config = config or default_config(algorithm).replace(**SMALL)
    return untrained_checkpoint(algorithm, config, scene_config=dict(scene), frames=frames)


def test_checkpoint_round_trips(tmp_path):
    original = _checkpoint("jerk")
    path = save_checkpoint(tmp_path / "jerk.pt", original)
    loaded = load_checkpoint(
        path, algorithm="jerk", scene_config=SCENE, training_config=original.training_config
    )
    assert loaded.frames == 123
    assert loaded.training_config == original.training_config
    assert loaded.scene_config == SCENE
    assert loaded.observation_layout == observation_layout("jerk").to_dict()
    agent = agent_from_checkpoint(loaded)
    for name, tensor in agent.state_dict().items():
        assert torch.equal(tensor, original.model_state[name]), name


def test_a_full_size_checkpoint_fits_in_20_mb(tmp_path):
    config = default_config("jerk")
    agent = CuriosityAgent(observation_layout("jerk"), config)
    from multicam_policy.a3c import SharedAdam

    optimizer = SharedAdam(agent.parameters(), lr=config.learning_rate)
    checkpoint = Checkpoint(
        "jerk", config, dict(SCENE), 0, agent.state_dict(), optimizer.state_dict()
    )
    path = save_checkpoint(tmp_path / "jerk.pt", checkpoint)
    assert path.stat().st_size <= MAX_BYTES


def test_a_checkpoint_of_one_algorithm_loaded_as_another_fails_clearly(tmp_path):
    path = save_checkpoint(tmp_path / "c2.pt", _checkpoint("c2"))
    with pytest.raises(CheckpointError, match="algorithm 'c2', not 'c3'"):
        load_checkpoint(path, algorithm="c3")
    with pytest.raises(CheckpointError, match="algorithm 'c2', not 'jerk'"):
        LearnedPolicy("jerk", seed=0, checkpoint=path)


def test_a_checkpoint_with_another_training_config_fails_naming_the_parameter(tmp_path):
    path = save_checkpoint(tmp_path / "c1.pt", _checkpoint("c1"))
    other = default_config("c1").replace(**SMALL, entropy_coef=0.05)
    with pytest.raises(CheckpointError, match="entropy_coef"):
        load_checkpoint(path, algorithm="c1", training_config=other)


def test_a_checkpoint_from_another_scene_config_fails_naming_the_parameter(tmp_path):
    path = save_checkpoint(tmp_path / "c3.pt", _checkpoint("c3"))
    with pytest.raises(CheckpointError, match="staleness_tau_frames"):
        LearnedPolicy("c3", seed=0, checkpoint=path, config={**SCENE, "staleness_tau_frames": 10.0})
    # The episode length does not change what the policy sees: it is not checked.
    LearnedPolicy("c3", seed=0, checkpoint=path, config={**SCENE, "frames": 300})


def test_a_tampered_layout_or_foreign_file_is_a_checkpoint_error(tmp_path):
    checkpoint = _checkpoint("c3")
    checkpoint.observation_layout = {**checkpoint.observation_layout, "image_channels": [0]}
    path = save_checkpoint(tmp_path / "c3.pt", checkpoint)
    with pytest.raises(CheckpointError, match="observation layout differs: image_channels"):
        load_checkpoint(path, algorithm="c3")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(junk)
    torch.save({"weights": torch.zeros(2)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a multicam policy checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="no checkpoint at"):
        load_checkpoint(tmp_path / "missing.pt")


def test_weights_that_do_not_fit_the_config_are_a_checkpoint_error(tmp_path):
    checkpoint = _checkpoint("q3d")
    checkpoint.training_config = checkpoint.training_config.replace(hidden_units=48)
    path = save_checkpoint(tmp_path / "q3d.pt", checkpoint)
    with pytest.raises(CheckpointError, match="do not fit its network"):
        LearnedPolicy("q3d", seed=0, checkpoint=path)


def test_resume_continues_the_frame_count(tmp_path):
    config = default_config("c1").replace(**SMALL)
    first = toy_train("c1", tmp_path, 600, config=config)
    assert 600 <= first.frames < 700
    with pytest.raises(TrainingError, match="--resume"):
        toy_train("c1", tmp_path, 1200, config=config)
    second = toy_train("c1", tmp_path, 1200, resume=True)
    assert 1200 <= second.frames < 1300
    assert load_checkpoint(second.checkpoint).frames == second.frames
    frames_logged = [row["frames"] for row in read_log(second.log)]
    assert frames_logged == sorted(frames_logged) and frames_logged[-1] >= 1200
    assert any(600 <= f < 700 for f in frames_logged)  # the first run's rows are kept
    assert second.curve.exists()


def test_resume_of_another_algorithm_fails_clearly(tmp_path):
    config = default_config("c2").replace(**SMALL)
    toy_train("c2", tmp_path, 200, config=config)
    (tmp_path / "c2.pt").rename(tmp_path / "c3.pt")
    with pytest.raises(CheckpointError, match="algorithm 'c2', not 'c3'"):
        toy_train("c3", tmp_path, 400, resume=True)


_INTERRUPTIBLE = """
import sys
from multicam_policy.config import default_config
from multicam_policy.toy_env import make_match_target_env
from multicam_policy.train import train
config = default_config("c3").replace(hidden_units=32, conv_channels=8, log_every_frames=100,
                                      checkpoint_every_frames=10_000_000)
result = train("c3", workers=2, frames=10_000_000, out_dir=sys.argv[1], config=config,
               env_factory=make_match_target_env, progress=False)
print("interrupted" if result.interrupted else "finished", result.frames)
"""


def test_ctrl_c_stops_training_and_leaves_a_usable_checkpoint(tmp_path):
    environment = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    process = subprocess.Popen(
        [sys.executable, "-c", _INTERRUPTIBLE, str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=environment,
    )
    log = tmp_path / "c3_log.csv"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and (
            not log.exists() or len(log.read_text().splitlines()) < 3
        ):
            time.sleep(0.2)
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=60)
    finally:  # a trainer that did not stop must not outlive the test (its workers exit with it)
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 0, stderr
    assert stdout.startswith("interrupted")
    frames = int(stdout.split()[1])
    policy = LearnedPolicy("c3", seed=0, checkpoint=tmp_path / "c3.pt")
    assert policy.checkpoint.frames == frames > 0
    observation, _ = MatchTargetEnv("c3", seed=0).reset(seed=0)
    assert policy.act(observation).shape == (6,)


def test_evaluation_with_the_same_seed_reproduces_the_same_actions(tmp_path):
    path = save_checkpoint(tmp_path / "jerk.pt", _checkpoint("jerk"))
    env = MatchTargetEnv("jerk", seed=11, frames=50)

    def run(seed: int) -> np.ndarray:
        policy = LearnedPolicy("jerk", seed=seed, checkpoint=path)
        observation, _ = env.reset(seed=11)
        actions = []
        for _ in range(50):
            action = policy.act(observation)
            actions.append(action)
            observation, *_ = env.step(action.astype(np.int64) + 1)
        return np.array(actions)

    first, again, other = run(7), run(7), run(8)
    assert first.dtype == np.int8 and set(np.unique(first)) <= {-1, 0, 1}
    assert np.array_equal(first, again)
    assert not np.array_equal(first, other)


def test_reset_restarts_the_seeded_sampler(tmp_path):
    path = save_checkpoint(tmp_path / "q3d.pt", _checkpoint("q3d"))
    policy = LearnedPolicy("q3d", seed=3, checkpoint=path)
    observation, _ = MatchTargetEnv("q3d", seed=0).reset(seed=0)
    first = [policy.act(observation) for _ in range(20)]
    policy.reset()
    assert np.array_equal(first, [policy.act(observation) for _ in range(20)])


def test_a_learned_policy_holds_each_action_for_its_action_repeat(tmp_path):
    config = default_config("c3").replace(**{**SMALL, "action_repeat": 3})
    path = save_checkpoint(tmp_path / "c3.pt", _checkpoint("c3", config=config))
    policy = LearnedPolicy("c3", seed=1, checkpoint=path)
    env = MatchTargetEnv("c3", seed=0)
    observation, _ = env.reset(seed=0)
    actions = []
    for _ in range(12):
        actions.append(policy.act(observation))
        observation, *_ = env.step(actions[-1].astype(np.int64) + 1)
    blocks = np.array(actions).reshape(4, 3, 6)
    assert (blocks == blocks[:, :1]).all()
    assert len({block[0].tobytes() for block in blocks}) > 1


def test_a_checkpoint_from_before_the_entropy_anneal_keeps_its_constant_entropy():
    from multicam_policy.config import config_from_dict

    old = default_config("c1").to_dict()
    for name in ("entropy_coef_final", "entropy_anneal_frames", "initial_hold_logit"):
        del old[name]  # a first-session checkpoint's training config
    old["learning_rate"] = 1e-4
    config = config_from_dict("c1", old)
    assert config.entropy_anneal_frames == 0
    assert config.entropy_coef_at(10**6) == config.entropy_coef == 0.02
    assert default_config("c1").entropy_anneal_frames == 400_000


# --- warm starts across algorithms (jerk from c3) and training snapshots ---------------


def _trained_checkpoint(algorithm: str, **changes) -> Checkpoint:
    """A checkpoint whose weights are random but not the init (so copying is visible)."""
    config = default_config(algorithm).replace(**{**SMALL, **changes})
    torch.manual_seed(1)
    agent = CuriosityAgent(observation_layout(algorithm), config)
    with torch.no_grad():
        for parameter in agent.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.1)
    return Checkpoint(algorithm, config, None, 5000, agent.state_dict(), run={"command": "x"})


def _fresh(algorithm: str, **changes) -> CuriosityAgent:
    torch.manual_seed(2)
    config = default_config(algorithm).replace(**{**SMALL, **changes})
    return CuriosityAgent(observation_layout(algorithm), config)


def test_jerk_warm_started_from_c3_acts_as_c3_whatever_its_move_history():
    source = _trained_checkpoint("c3")
    c3 = _fresh("c3")
    c3.load_state_dict(source.model_state)
    jerk = _fresh("jerk")
    assert warm_start(jerk, source) == ["policy.body.0.weight"]
    image = torch.randint(0, 256, (4, 3, 120, 160), dtype=torch.uint8)
    moves = torch.randn(4, MOTION_SHAPE[0] * MOTION_SHAPE[1])
    with torch.no_grad():
        c3_logits, c3_value, _ = c3.policy(image)
        jerk_logits, jerk_value, _ = jerk.policy(image, moves)
        jerk_logits_still, _, _ = jerk.policy(image, torch.zeros_like(moves))
    torch.testing.assert_close(jerk_logits, c3_logits)
    torch.testing.assert_close(jerk_value, c3_value)
    torch.testing.assert_close(jerk_logits_still, c3_logits)
    # the ICM (images only for both) is carried over unchanged
    for name, tensor in jerk.icm.state_dict().items():
        torch.testing.assert_close(tensor, source.model_state[f"icm.{name}"])


def test_a_warm_start_whose_weights_cannot_carry_over_names_them():
    with pytest.raises(CheckpointError, match="cannot warm-start c3 from the q3d checkpoint"):
        warm_start(_fresh("c3"), _trained_checkpoint("q3d"))
    with pytest.raises(CheckpointError, match=r"policy.body.0.weight: \(32, .*\) does not fit"):
        warm_start(_fresh("jerk", hidden_units=48), _trained_checkpoint("c3"))
    # c3 (three channels) into c1 (one) would drop inputs: refused, not truncated
    with pytest.raises(CheckpointError, match="encoder"):
        warm_start(_fresh("c1"), _trained_checkpoint("c3"))


def test_a_warm_started_run_counts_from_zero_and_records_its_source(tmp_path):
    from multicam_bringup.commands.train import command_line

    source_path = save_checkpoint(tmp_path / "c3.pt", _trained_checkpoint("c3"))
    config = default_config("jerk").replace(**SMALL)
    result = toy_train(
        "jerk",
        tmp_path / "run",
        300,
        config=config,
        init_from=source_path,
        command_line=command_line,
    )
    assert 300 <= result.frames < 400
    loaded = load_checkpoint(result.checkpoint, algorithm="jerk")
    assert loaded.frames == result.frames
    source = loaded.run["init_from"]
    assert source["algorithm"] == "c3" and source["frames"] == 5000
    assert len(source["sha256"]) == 64 and source["commands"][-1] == "x"
    assert f"--init-from {source_path}" in loaded.run["command"]
    # resuming the warm-started run keeps the record of where it began
    resumed = toy_train("jerk", tmp_path / "run", 500, resume=True)
    assert load_checkpoint(resumed.checkpoint).run["init_from"] == source
    with pytest.raises(TrainingError, match="cannot be combined with --resume"):
        toy_train("jerk", tmp_path / "run", 700, resume=True, init_from=source_path)


def test_snapshots_are_kept_at_each_multiple_and_are_loadable(tmp_path):
    config = default_config("c2").replace(**SMALL)
    result = toy_train("c2", tmp_path, 1000, config=config, snapshot_every=300)
    snapshots = sorted((tmp_path / "c2_snapshots").glob("*.pt"))
    frames = [load_checkpoint(path, algorithm="c2").frames for path in snapshots]
    # one per crossing of 300, 600, 900, then the final state
    assert len(frames) == 4 and frames == sorted(frames)
    assert [f // 300 for f in frames[:3]] == [1, 2, 3]
    assert frames[-1] == result.frames
    assert snapshots[-1] == snapshot_path(tmp_path, "c2", result.frames)
    final = load_checkpoint(result.checkpoint)
    last = load_checkpoint(snapshots[-1])
    for name, tensor in final.model_state.items():
        torch.testing.assert_close(last.model_state[name], tensor)
    assert not (tmp_path / "c2_snapshots" / "c2_0000000.pt").exists()


def test_a_negative_snapshot_interval_is_refused(tmp_path):
    with pytest.raises(TrainingError, match="snapshot_every must be >= 0"):
        train("c2", frames=10, out_dir=tmp_path, snapshot_every=-5, progress=False)


def test_the_shipped_jerk_checkpoints_recorded_command_reproduces_its_configs():
    import shlex

    from multicam_bringup.cli import build_parser
    from multicam_bringup.commands.train import configs_from_args
    from multicam_sim.config import SceneConfig

    shipped = load_checkpoint(shipped_checkpoint_path("jerk"), algorithm="jerk")
    words = shlex.split(shipped.run["command"])
    assert words[:3] == ["multicam", "train", "jerk"] and "--resume" not in words
    args = build_parser().parse_args(words[1:])
    config, scene = configs_from_args(args)
    assert (config or default_config("jerk")) == shipped.training_config
    assert SceneConfig.from_dict(scene or {}) == SceneConfig.from_dict(shipped.scene_config or {})
    source = shipped.run["exported_from"]["path"]
    if "_snapshots/" in source:  # a snapshot the run wrote on its way (round 6: 30051 frames)
        assert int(Path(source).stem.rsplit("_", 1)[1]) == shipped.frames <= args.frames
    else:
        assert args.frames <= shipped.frames + 2 * 4 * shipped.training_config.n_steps
    # the warm start it came from is recorded with the command that made it
    if args.init_from is not None:
        assert shipped.run["init_from"]["path"] == str(args.init_from)
        assert shipped.run["init_from"]["commands"][-1].startswith("multicam train jerk ")
