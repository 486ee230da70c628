"""``multicam select``: ranking checkpoints by r_e off the Table I seeds."""

from __future__ import annotations

import json

from multicam_bringup import cli
from multicam_policy.checkpoint import shipped_checkpoint_path
from multicam_sim.config import SceneConfig

from helpers.checkpoints import save_untrained_checkpoint
from helpers.commands import ANY_SMOOTH_CANDIDATE


def _untrained(path, algorithm="c3", scene=None):
    return save_untrained_checkpoint(path, algorithm, scene, torch_seed=3)


def test_select_ranks_by_r_e_and_copies_the_winner(tmp_path, capsys):
    folder = tmp_path / "snapshots"
    _untrained(folder / "c3_0000000.pt")
    shipped = shipped_checkpoint_path("c3")
    out = tmp_path / "ranking.json"
    best = tmp_path / "best" / "c3.pt"
    code = cli.main(
        [
            "select",
            "c3",
            str(shipped),
            str(folder),
            "--seeds",
            "902",
            "2005",
            "--frames",
            "60",
            "--json",
            str(out),
            "--copy-best",
            str(best),
            "--quiet",
            "--plot",
            str(tmp_path / "ranking.png"),
        ]
    )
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


def test_the_smooth_rule_takes_the_best_m_r_within_the_jerk_and_path_limits():
    from multicam_bringup.studies.selection import COLUMNS, smooth_ranking

    def row(m_r, m_j, paths, late=(15, 15, 15)):
        values = [0.0] * len(COLUMNS)
        values[COLUMNS.index("M_R")], values[COLUMNS.index("M_J")] = m_r, m_j
        for index, (path, late_path) in enumerate(zip(paths, late, strict=True), start=1):
            values[COLUMNS.index(f"path_mm_camera{index}")] = path
            values[COLUMNS.index(f"late_path_mm_camera{index}")] = late_path
        return values

    rows = {
        "jerky": row(0.40, 50.0, (300, 300, 300)),  # best M_R, but M_J > 0.4 x 80 = 32
        "still": row(0.39, 0.0, (30, 30, 5)),  # one camera moves 5 mm only
        "early": row(0.385, 1.0, (30, 30, 30), (12, 0, 12)),  # camera 2 holds after frame 200
        "smooth": row(0.37, 20.0, (40, 60, 25)),
        "smoother": row(0.36, 10.0, (200, 200, 200)),
    }
    ranking, reasons = smooth_ranking(
        rows, reference_jerk=80.0, max_jerk_fraction=0.4, min_path_mm=20
    )
    assert ranking[:2] == ["smooth", "smoother"]
    assert reasons["smooth"] == "" and "M_J 50.0 > 0.4 x 80.0" in reasons["jerky"]
    assert "path 5.0 mm < 20" in reasons["still"]
    assert "path after frame 200 0.0 mm < 10" in reasons["early"]


def test_the_smooth_rule_ranks_jerk_models_of_different_kappa_m(tmp_path, capsys):
    milder = _untrained(
        tmp_path / "k1.pt", "jerk", SceneConfig().replace(motion_penalty_scale=1.0).to_dict()
    )
    harder = _untrained(tmp_path / "k02.pt", "jerk", None)
    out = tmp_path / "ranking.json"
    code = cli.main(
        [
            "select",
            "jerk",
            str(milder),
            str(harder),
            "--rule",
            "smooth",
            "--seeds",
            "902",
            "--frames",
            "60",
            "--quiet",
            "--json",
            str(out),
            *ANY_SMOOTH_CANDIDATE,
        ]
    )
    assert code == 0, capsys.readouterr().err
    ranking = json.loads(out.read_text())
    assert ranking["rule"] == "smooth" and ranking["jerk_reference_M_J"] > 0
    assert {row["kappa_m"] for row in ranking["ranking"]} == {1.0, 5.0}
    m_r = [row["M_R"] for row in ranking["ranking"]]
    assert m_r == sorted(m_r, reverse=True)
    # Limits no candidate meets: exit 1 and say why, naming no winner.
    code = cli.main(
        [
            "select",
            "jerk",
            str(milder),
            "--rule",
            "smooth",
            "--seeds",
            "902",
            "--frames",
            "60",
            "--quiet",
            "--min-path-mm",
            "1000",
        ]
    )
    assert code == 1 and "no candidate is within the limits" in capsys.readouterr().err
