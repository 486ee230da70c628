"""`multicam sweep`: every model on every seed in-process, M_R against M_J over kappa_m."""

from __future__ import annotations

import json

import pytest

from multicam_bringup import cli
from multicam_metrics.summary import summarise
from multicam_policy.algorithms import make_policy
from multicam_policy.checkpoint import load_checkpoint, save_checkpoint, shipped_checkpoint_path
from multicam_sim.episode import run_episode

FRAMES = 24
SEEDS = ["900", "901"]


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """c3 and jerk as shipped, and a jerk checkpoint relabelled to kappa_m = 1.0."""
    folder = tmp_path_factory.mktemp("models")
    jerk = load_checkpoint(shipped_checkpoint_path("jerk"))
    jerk.scene_config = {**jerk.scene_config, "motion_penalty_scale": 1.0}
    relabelled = save_checkpoint(folder / "jerk-1.0.pt", jerk)
    return {
        "c3": shipped_checkpoint_path("c3"),
        "jerk": shipped_checkpoint_path("jerk"),
        "jerk-1.0": relabelled,
    }


def _sweep(out, *checkpoints, seeds=SEEDS):
    argv = ["sweep", *map(str, checkpoints), "--seeds", *seeds, "--frames", str(FRAMES)]
    return cli.main([*argv, "--out", str(out), "--quiet"])


def test_the_sweep_orders_models_by_penalty_and_matches_in_process_episodes(models, tmp_path):
    assert _sweep(tmp_path, models["jerk"], models["c3"], models["jerk-1.0"]) == 0
    document = json.loads((tmp_path / "sweep.json").read_text())
    assert [p["kappa_m"] for p in document["points"]] == [None, 5.0, 1.0]
    assert all(p["M_R"]["n"] == 2 and p["M_J"]["n"] == 2 for p in document["points"])
    assert (tmp_path / "kappa_m.png").stat().st_size > 10_000
    assert "κ_m = 5" in (tmp_path / "sweep.md").read_text()

    # The c3 point is the mean of plain in-process episodes of the same checkpoint.
    expected = []
    for seed in (900, 901):
        policy = make_policy("c3", seed, checkpoint=str(models["c3"]))
        expected.append(summarise(run_episode(policy, seed, FRAMES))["visual"]["M_R"])
    c3 = document["points"][0]
    assert c3["M_R"]["mean"] == pytest.approx(sum(expected) / 2, abs=1e-12)
    stored = json.loads((tmp_path / "runs" / "c3-seed901.json").read_text())
    assert stored["visual"]["M_R"] == pytest.approx(expected[1], abs=1e-12)


def test_a_second_sweep_reuses_finished_runs_and_runs_only_what_is_new(models, tmp_path):
    assert _sweep(tmp_path, models["c3"]) == 0
    first = tmp_path / "runs" / "c3-seed900.json"
    stamp = first.stat().st_mtime_ns
    assert _sweep(tmp_path, models["c3"], seeds=[*SEEDS, "902"]) == 0
    assert first.stat().st_mtime_ns == stamp
    assert (tmp_path / "runs" / "c3-seed902.json").exists()
    document = json.loads((tmp_path / "sweep.json").read_text())
    assert document["points"][0]["M_R"]["n"] == 3


def test_a_run_of_another_checkpoint_is_run_again(models, tmp_path):
    assert _sweep(tmp_path, models["c3"], seeds=["900"]) == 0
    path = tmp_path / "runs" / "c3-seed900.json"
    stale = json.loads(path.read_text())
    stale["checkpoint_sha256"] = "0" * 64
    stale["visual"]["M_R"] = -1.0
    path.write_text(json.dumps(stale))
    assert _sweep(tmp_path, models["c3"], seeds=["900"]) == 0
    assert json.loads(path.read_text())["visual"]["M_R"] >= 0.0


def test_a_checkpoint_that_is_not_c3_or_jerk_is_a_clear_error(tmp_path, capsys):
    assert _sweep(tmp_path, shipped_checkpoint_path("q3d")) == 2
    assert "a q3d checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_two_checkpoints_for_one_kappa_are_a_clear_error(models, tmp_path, capsys):
    assert _sweep(tmp_path, models["jerk"], models["jerk"]) == 2
    assert "two checkpoints for the same model kappa5" in capsys.readouterr().err


def test_a_missing_checkpoint_is_a_clear_error(tmp_path, capsys):
    assert _sweep(tmp_path, tmp_path / "nope.pt") == 2
    assert "nope.pt" in capsys.readouterr().err


def test_the_sweep_reports_each_models_path_per_camera(models, tmp_path):
    assert _sweep(tmp_path, models["c3"], models["jerk"]) == 0
    document = json.loads((tmp_path / "sweep.json").read_text())
    for point in document["points"]:
        assert point["model"] in ("c3", "kappa5") and point["n_seeds"] == 2
        assert point["path_mm"]["n"] == 2 and point["path_mm"]["mean"] >= 0.0
    c3 = document["points"][0]
    assert c3["path_mm"]["mean"] > 0.0  # c3 moves


def test_a_failed_run_is_reported_the_others_go_on_and_the_same_command_runs_it_again(
    models, tmp_path, monkeypatch, capsys
):
    from multicam_bringup.commands import sweep
    from multicam_bringup.studies.episodes import run_model

    def failing_on_900(model, seed, frames):
        if seed == 900:
            raise OSError("disk gone")
        return run_model(model, seed, frames)

    monkeypatch.setattr(sweep, "run_model", failing_on_900)
    assert _sweep(tmp_path, models["c3"]) == 2
    err = capsys.readouterr().err
    assert "sweep: FAILED c3-seed900: OSError: disk gone" in err
    assert "1 of 2 runs failed (c3-seed900); the same command runs them again" in err
    assert (tmp_path / "runs" / "c3-seed901.json").is_file()  # the other run went on
    assert not (tmp_path / "runs" / "c3-seed900.json").exists()
    assert not (tmp_path / "sweep.json").exists()

    monkeypatch.setattr(sweep, "run_model", run_model)
    stamp = (tmp_path / "runs" / "c3-seed901.json").stat().st_mtime_ns
    assert _sweep(tmp_path, models["c3"]) == 0
    assert (tmp_path / "runs" / "c3-seed901.json").stat().st_mtime_ns == stamp
    assert json.loads((tmp_path / "sweep.json").read_text())["points"][0]["n_seeds"] == 2
