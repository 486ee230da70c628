"""``multicam train-sweep``: one real (tiny) training per kappa_m, each point's snapshots
selected, the winners taken by ``multicam sweep``."""

from __future__ import annotations

import json

import pytest
import torch

from multicam_bringup import cli
from multicam_bringup.commands.train_sweep import TrainSweepError, parse_grid, point_label
from multicam_policy.checkpoint import load_checkpoint

from helpers.checkpoints import TINY_NETWORK
from helpers.commands import ANY_SMOOTH_CANDIDATE, set_flags

FRAMES = 120
SMALL = set_flags(TINY_NETWORK)


def _train_sweep(out, *extra):
    argv = [
        "train-sweep",
        "jerk",
        "--scene",
        "motion_penalty_scale=5,2",
        "--workers",
        "1",
        "--frames",
        str(FRAMES),
        "--snapshot-every",
        "60",
        *SMALL,
        "--select-seeds",
        "902",
        "--select-frames",
        "30",
        *ANY_SMOOTH_CANDIDATE,
        "--quiet",
        "--out",
        str(out),
        *extra,
    ]
    return cli.main(argv)


def test_two_kappa_values_give_two_models_that_sweep_takes(tmp_path, capsys):
    out = tmp_path / "ts"
    assert _train_sweep(out) == 0, capsys.readouterr().err[-3000:]
    models = json.loads((out / "models.json").read_text())["models"]
    assert sorted(models) == ["kappa2", "kappa5"]
    for label, kappa in (("kappa5", 5.0), ("kappa2", 2.0)):
        point = out / "points" / label
        snapshots = sorted(p.name for p in (point / "jerk_snapshots").glob("*.pt"))
        assert len(snapshots) >= 2  # the candidates: every 60 frames and the last
        ranking = json.loads((point / "select.json").read_text())
        assert ranking["rule"] == "smooth" and len(ranking["ranking"]) == len(snapshots) + 1
        model = load_checkpoint(models[label], algorithm="jerk")
        assert model.scene_config["motion_penalty_scale"] == kappa
        assert open(models[label], "rb").read() == open(ranking["best"], "rb").read()
        assert model.frames >= FRAMES
    capsys.readouterr()

    sweep_out = tmp_path / "sweep"
    argv = [
        "sweep",
        models["kappa5"],
        models["kappa2"],
        "--seeds",
        "900",
        "--frames",
        "24",
        "--quiet",
        "--out",
        str(sweep_out),
    ]
    assert cli.main(argv) == 0, capsys.readouterr().err
    points = json.loads((sweep_out / "sweep.json").read_text())["points"]
    assert sorted(p["kappa_m"] for p in points) == [2.0, 5.0]

    # the same command again: both points are trained, nothing is retrained
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("points/*/jerk.pt")}
    assert _train_sweep(out) == 0
    assert {p: p.stat().st_mtime_ns for p in out.glob("points/*/jerk.pt")} == stamps
    # other shared flags into the same folder are refused
    assert _train_sweep(out, "--seed", "3") == 2
    assert "seed: recorded 0, now 3" in capsys.readouterr().err


def test_train_sweep_on_ray_trains_the_points_as_tasks_and_selects_the_same_models(
    tmp_path, capsys
):
    plain, on_ray = tmp_path / "plain", tmp_path / "ray"
    assert _train_sweep(plain) == 0, capsys.readouterr().err[-3000:]
    assert _train_sweep(on_ray, "--ray", "local") == 0, capsys.readouterr().err[-3000:]
    for label in ("kappa5", "kappa2"):
        assert (on_ray / "points" / label / "train_task.log").is_file()
        expected = load_checkpoint(plain / "models" / f"{label}.pt")
        got = load_checkpoint(on_ray / "models" / f"{label}.pt")
        assert got.frames == expected.frames  # one worker: a training is reproducible
        assert got.model_state.keys() == expected.model_state.keys()
        for name, tensor in expected.model_state.items():
            assert torch.equal(got.model_state[name], tensor), (label, name)


def test_the_grid_is_every_combination_and_bad_grids_are_named(tmp_path):
    grid = parse_grid(["motion_penalty_scale=5,0.5", "fps=30,15"], None)
    assert grid == [
        {"motion_penalty_scale": 5, "fps": 30},
        {"motion_penalty_scale": 5, "fps": 15},
        {"motion_penalty_scale": 0.5, "fps": 30},
        {"motion_penalty_scale": 0.5, "fps": 15},
    ]
    assert point_label(grid[2]) == "kappa0.5_fps30"
    yaml_grid = tmp_path / "grid.yaml"
    yaml_grid.write_text("motion_penalty_scale: [20, 3e-1]\n")
    grid = parse_grid([], yaml_grid)
    assert grid == [{"motion_penalty_scale": 20}, {"motion_penalty_scale": 0.3}]
    with pytest.raises(TrainSweepError, match="distinct"):
        parse_grid(["motion_penalty_scale=5,5"], None)
    with pytest.raises(TrainSweepError, match="is not NAME=V1,V2"):
        parse_grid(["motion_penalty_scale"], None)
    with pytest.raises(TrainSweepError, match="--scene NAME=V1,V2,... or as --grid"):
        parse_grid(["motion_penalty_scale=5"], yaml_grid)


def test_a_bad_scene_value_is_refused_before_any_training(tmp_path, capsys):
    out = tmp_path / "ts"
    argv = ["train-sweep", "jerk", "--scene", "motion_penalty_scale=5,-1", "--out", str(out)]
    assert cli.main(argv) == 2
    assert "motion_penalty_scale" in capsys.readouterr().err
    assert not out.exists()
