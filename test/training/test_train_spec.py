"""The training supervisor's config (``TrainSpec``) and the command line the CLI records."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from multicam_bringup import cli
from multicam_bringup.commands.train import command_line, configs_from_args
from multicam_policy.checkpoint import load_checkpoint
from multicam_policy.config import default_config
from multicam_policy.train import TrainSpec, default_scene_config
from multicam_sim.config import SceneConfig

from helpers.checkpoints import toy_train
from helpers.commands import set_flags

pytestmark = pytest.mark.one_core  # one worker process, one thread (helpers/workers.py)

SMALL = {"hidden_units": 32, "icm_feature_units": 32, "conv_channels": 8, "episode_frames": 60}
SMALL_FLAGS = set_flags(SMALL)


def test_a_spec_formats_as_the_command_that_reproduces_it():
    config = default_config("jerk").replace(learning_rate=1e-4, repeat_move_logit=3)
    scene = {**default_scene_config(), "motion_penalty_scale": 0.5}
    spec = TrainSpec(
        algorithm="jerk",
        workers=2,
        frames=200_000,
        seed=1,
        out_dir=Path("runs/c5"),
        resume=False,
        config=config,
        scene_config=scene,
        init_from=Path("runs/k5/jerk.pt"),
        snapshot_every=20_000,
    )
    assert command_line(spec) == (
        "multicam train jerk --workers 2 --frames 200000 --seed 1 --snapshot-every 20000 "
        "--init-from runs/k5/jerk.pt --set learning_rate=0.0001 --set repeat_move_logit=3.0 "
        "--scene motion_penalty_scale=0.5"
    )
    resumed = TrainSpec("c3", 2, 900_000, 0, Path("runs/r4"), True, config, scene)
    # a resume continues with the checkpoint's configs: no overrides to repeat
    expected = "multicam train c3 --workers 2 --frames 900000 --seed 0 --resume"
    assert command_line(resumed) == expected


def test_multicam_train_records_a_command_that_parses_back_to_its_configs(tmp_path, capsys):
    argv = ["train", "c2", "--workers", "1", "--frames", "40", "--seed", "2", *SMALL_FLAGS]
    argv += ["--scene", "staleness_tau_frames=20", "--quiet", "--out", str(tmp_path)]
    assert cli.main(argv) == 0, capsys.readouterr().err[-2000:]
    checkpoint = load_checkpoint(tmp_path / "c2.pt", algorithm="c2")
    words = shlex.split(checkpoint.run["command"])
    assert words[:3] == ["multicam", "train", "c2"]
    args = cli.build_parser().parse_args(words[1:])
    assert (args.workers, args.frames, args.seed) == (1, 40, 2)
    config, scene = configs_from_args(args)
    assert config == checkpoint.training_config
    assert SceneConfig.from_dict(scene) == SceneConfig.from_dict(checkpoint.scene_config)


def test_a_library_run_records_a_command_only_when_given_one(tmp_path):
    config = default_config("q3d").replace(**SMALL, action_repeat=1)
    plain = toy_train("q3d", tmp_path / "plain", 40, config=config)
    assert "command" not in load_checkpoint(plain.checkpoint).run
    first = toy_train("q3d", tmp_path / "cli", 40, config=config, command_line=command_line)
    first_command = load_checkpoint(first.checkpoint).run["command"]
    assert first_command.startswith("multicam train q3d --workers 1 --frames 40 --seed 0")
    resumed = toy_train("q3d", tmp_path / "cli", 80, resume=True, command_line=command_line)
    run = load_checkpoint(resumed.checkpoint).run
    assert run["command"] == "multicam train q3d --workers 1 --frames 80 --seed 0 --resume"
    assert run["previous_commands"] == [first_command]
