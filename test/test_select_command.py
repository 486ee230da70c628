"""``multicam select``: ranking checkpoints by r_e off the Table I seeds."""

from __future__ import annotations

import json

import torch

from multicam_bringup import cli
from multicam_policy.checkpoint import Checkpoint, save_checkpoint, shipped_checkpoint_path
from multicam_policy.config import default_config
from multicam_policy.icm import CuriosityAgent
from multicam_policy.models import observation_layout
from multicam_sim.config import SceneConfig

SMALL = {"hidden_units": 32, "icm_feature_units": 32, "conv_channels": 8}


def _untrained(path, algorithm="c3", scene=None):
    torch.manual_seed(3)
    config = default_config(algorithm).replace(**SMALL)
    agent = CuriosityAgent(observation_layout(algorithm), config)
    return save_checkpoint(path, Checkpoint(algorithm, config, scene, 0, agent.state_dict()))


def test_select_ranks_by_r_e_and_copies_the_winner(tmp_path, capsys):
    folder = tmp_path / "snapshots"
    _untrained(folder / "c3_0000000.pt")
    shipped = shipped_checkpoint_path("c3")
    out = tmp_path / "ranking.json"
    best = tmp_path / "best" / "c3.pt"
    code = cli.main([
        "select", "c3", str(shipped), str(folder), "--seeds", "902", "2005",
        "--frames", "60", "--json", str(out), "--copy-best", str(best), "--quiet",
        "--plot", str(tmp_path / "ranking.png"),
    ])  # fmt: skip
    assert code == 0
    ranking = json.loads(out.read_text())
    names = [row["checkpoint"] for row in ranking["ranking"]]
    assert sorted(names) == sorted([str(shipped), str(folder / "c3_0000000.pt")])
    values = [row["r_e"] for row in ranking["ranking"]]
    assert values == sorted(values, reverse=True) and values[0] > values[1]
    assert ranking["best"] == names[0] and ranking["seeds"] == [902, 2005]
    frames = {row["checkpoint"]: row["frames"] for row in ranking["ranking"]}
    assert frames[str(folder / "c3_0000000.pt")] == 0 and frames[str(shipped)] > 100_000
    assert (tmp_path / "ranking.png").stat().st_size > 10_000
    assert best.read_bytes() == open(names[0], "rb").read()
    printed = capsys.readouterr().out
    assert f"best: {names[0]}" in printed and printed.index(names[0]) < printed.index(names[1])


def test_select_refuses_the_table_seeds_and_wrong_checkpoints_before_running(tmp_path, capsys):
    shipped = str(shipped_checkpoint_path("c3"))
    assert cli.main(["select", "c3", shipped, "--seeds", "902", "1000", "--quiet"]) == 2
    assert "seeds [1000] are Table I sequences" in capsys.readouterr().err
    assert cli.main(["select", "c3", shipped, "--seeds", "1007", "--quiet"]) == 2
    assert "[1007]" in capsys.readouterr().err
    q3d = _untrained(tmp_path / "q3d.pt", "q3d")
    assert cli.main(["select", "c3", shipped, str(q3d), "--quiet"]) == 2
    assert "algorithm 'q3d', not 'c3'" in capsys.readouterr().err
    assert cli.main(["select", "c3", str(tmp_path / "missing.pt"), "--quiet"]) == 2
    assert "no checkpoint at" in capsys.readouterr().err
    milder = _untrained(
        tmp_path / "jerk.pt", "jerk", SceneConfig().replace(motion_penalty_scale=1.0).to_dict()
    )
    shipped_jerk = str(shipped_checkpoint_path("jerk"))
    assert cli.main(["select", "jerk", shipped_jerk, str(milder), "--quiet"]) == 2
    assert "trained on another scene config" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert cli.main(["select", "c3", str(tmp_path / "empty"), "--quiet"]) == 2
    assert "holds no .pt checkpoint" in capsys.readouterr().err
