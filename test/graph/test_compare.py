"""``multicam compare`` through the real ROS graph: table with CIs, resume, errors, Ctrl-C.

The graph runs are small (static and random, two seeds, 60 frames) and run once for the
module; the resume test then breaks one run and compares again.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest

from multicam_bringup import cli
from multicam_bringup.commands.compare import CompareError, PlannedRun, check_settings, plan_runs
from multicam_bringup.studies.graph_runs import finished_record

from helpers.commands import MULTICAM, compare_argv
from helpers.processes import processes_naming, wait_until_recorded

# The tests share one compare (``compared``): under workers they go to one (helpers.workers).
pytestmark = pytest.mark.xdist_group("test_compare")

FRAMES = 60
SEEDS = ("1000", "1001")
ALGORITHMS = ("static", "random")
RUN_NAMES = [f"{a}-seed{s}" for s in SEEDS for a in ALGORITHMS]
_COMPARED: dict[str, Path] = {}


def _compare(out: Path, domain_id: int, *extra: str) -> int:
    argv = compare_argv(out, ALGORITHMS, *extra, seeds=SEEDS, frames=FRAMES, domain_id=domain_id)
    return cli.main(argv)


@pytest.fixture
def compared(tmp_path_factory, ros_domain_id, capsys) -> Path:
    """The folder of one compare (made by the first test that asks, then shared)."""
    if "out" not in _COMPARED:
        out = tmp_path_factory.mktemp("compare")
        status = _compare(out, ros_domain_id)
        captured = capsys.readouterr()
        logs = {
            p.parent.parent.name + "/" + p.name: p.read_text()[-300:]
            for p in out.glob("runs/*/logs/*.log")
        }
        assert status == 0, (captured.err[-2000:], logs)
        _COMPARED["out"] = out
    return _COMPARED["out"]


def _summary(out: Path, name: str) -> dict:
    return json.loads((out / "runs" / name / "summary.json").read_text())


def test_compare_writes_one_bag_and_summary_per_algorithm_and_seed(compared):
    assert sorted(p.name for p in (compared / "runs").iterdir()) == sorted(RUN_NAMES)
    for name in RUN_NAMES:
        summary = _summary(compared, name)
        assert f"{summary['algorithm']}-seed{summary['seed']}" == name
        assert summary["frames"] == FRAMES
        assert (compared / "runs" / name / "bag" / "metadata.yaml").is_file()
    # one started graph ran the four episodes, in plan order
    graphs = [p.name for p in (compared / "graph_logs").iterdir()]
    assert graphs == [f"0-{RUN_NAMES[0]}"]
    order = [
        json.loads((compared / "runs" / name / "run.json").read_text())["episode_in_graph"]
        for name in RUN_NAMES
    ]
    assert order == [0, 1, 2, 3]


def test_compare_table_holds_both_algorithms_with_mean_and_ci_columns(compared):
    with (compared / "table.csv").open() as handle:
        rows = {row["algorithm"]: row for row in csv.DictReader(handle) if row["row"] == "mean"}
    assert set(rows) == set(ALGORITHMS)
    for algorithm, row in rows.items():
        values = [_summary(compared, f"{algorithm}-seed{s}")["visual"]["M_R"] for s in SEEDS]
        assert float(row["M_R"]) == pytest.approx(np.mean(values))
        assert row["runs"] == "2"
        low, high = float(row["M_R_ci95_low"]), float(row["M_R_ci95_high"])
        assert low <= float(row["M_R"]) <= high
        assert low < high  # the two seeds differ, so the interval has a width
    document = json.loads((compared / "table.json").read_text())
    assert document["confidence"] == 0.95
    assert {run["source"] for run in document["runs"]} == {
        str(compared / "runs" / name / "bag") for name in RUN_NAMES
    }
    markdown = (compared / "table.md").read_text()
    assert "95% confidence interval" in markdown and "| random (A_R) | 2 |" in markdown


def test_compare_draws_the_papers_figures_for_each_seed(compared):
    for seed in SEEDS:
        figures = sorted(p.name for p in (compared / "figures" / f"seed{seed}").glob("*.png"))
        assert len(figures) == 6 and figures[0].startswith("fig1")


def test_second_compare_skips_finished_runs_and_redoes_a_half_written_one(
    compared, ros_domain_id, capsys
):
    stamps = {
        name: (compared / "runs" / name / "summary.json").stat().st_mtime_ns for name in RUN_NAMES
    }
    broken = "random-seed1001"
    before = _summary(compared, broken)
    (compared / "runs" / broken / "bag" / "metadata.yaml").unlink()  # as if killed mid-run
    table_stamp = (compared / "table.json").stat().st_mtime_ns

    # Redone with a process per node (the first compare was composed, lockstep's default):
    # lockstep, so the same run.
    status = _compare(compared, ros_domain_id, "--no-figures", "--processes")
    err = capsys.readouterr().err
    assert status == 0, err[-2000:]
    assert "4 runs, 3 finished before (skipped), 1 to run" in err
    assert "ran 1, skipped 3" in err
    for name in RUN_NAMES:
        now = (compared / "runs" / name / "summary.json").stat().st_mtime_ns
        assert (now != stamps[name]) == (name == broken), name
    assert (compared / "runs" / broken / "bag" / "metadata.yaml").is_file()
    assert (compared / "table.json").stat().st_mtime_ns > table_stamp
    run_info = json.loads((compared / "runs" / broken / "run.json").read_text())
    logs = {p.stem for p in Path(run_info["graph_logs"]).glob("*.log")}  # its graph's
    assert "sim_node" in logs and "core" not in logs, logs
    assert run_info["episode_in_graph"] == 0
    after = _summary(compared, broken)
    assert (after["visual"], after["motion"]) == (before["visual"], before["motion"])


def test_compare_into_a_folder_made_with_other_frames_is_refused(compared, ros_domain_id, capsys):
    argv = compare_argv(compared, ["static"], seeds=["1000"], frames=80, domain_id=ros_domain_id)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "other settings" in err and "frames: recorded 60, now 80" in err
    assert sorted(p.name for p in (compared / "runs").iterdir()) == sorted(RUN_NAMES)


def test_a_retrained_checkpoint_is_refused_and_a_new_algorithm_is_added(tmp_path):
    settings = {
        "frames": 60,
        "mode": "lockstep",
        "config_sha256": None,
        "checkpoints": {"c3": "aaa"},
    }
    check_settings(tmp_path, settings)
    with pytest.raises(CompareError, match="checkpoint of c3: recorded aaa, now bbb"):
        check_settings(tmp_path, {**settings, "checkpoints": {"c3": "bbb"}})
    check_settings(tmp_path, {**settings, "checkpoints": {"jerk": "ccc"}})
    recorded = json.loads((tmp_path / "compare.json").read_text())
    assert recorded["checkpoints"] == {"c3": "aaa", "jerk": "ccc"}


def test_missing_checkpoint_is_named_before_any_run(tmp_path, ros_domain_id, capsys):
    checkpoints = tmp_path / "checkpoints"
    checkpoints.mkdir()
    out = tmp_path / "out"
    argv = compare_argv(
        out,
        ["static", "c3", "jerk"],
        frames=FRAMES,
        checkpoint_dir=checkpoints,
        domain_id=ros_domain_id,
    )
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert str(checkpoints / "c3.pt") in err and str(checkpoints / "jerk.pt") in err
    assert "no checkpoint in --checkpoint-dir" in err
    assert not out.exists()  # not even the static run was started


def test_a_file_that_is_no_checkpoint_is_named_before_any_run(tmp_path, ros_domain_id, capsys):
    (tmp_path / "c1.pt").write_bytes(b"not a checkpoint")
    out = tmp_path / "out"
    argv = compare_argv(out, ["static", "c1"], checkpoint_dir=tmp_path, domain_id=ros_domain_id)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "checkpoint for c1" in err and str(tmp_path / "c1.pt") in err
    assert not out.exists()


def test_more_frames_than_the_sequence_is_refused_before_any_run(tmp_path, ros_domain_id, capsys):
    out = tmp_path / "out"
    argv = compare_argv(out, ["static"], frames=1001, domain_id=ros_domain_id)
    assert cli.main(argv) == 2
    assert "--frames 1001 exceeds the sequence's 1000 frames" in capsys.readouterr().err
    assert not out.exists()


def test_ctrl_c_stops_the_graph_and_the_interrupted_run_is_not_counted(tmp_path, ros_domain_id):
    out = tmp_path / "out"
    env = {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(ros_domain_id),
    }
    argv = [
        *MULTICAM,
        *compare_argv(out, ["static"], seeds=["1000"], frames=1000, domain_id=ros_domain_id),
    ]
    mcap = out / "runs" / "static-seed1000" / "bag" / "bag.mcap"
    with subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        wait_until_recorded(mcap, proc)  # a few frames in
        assert processes_naming(str(out)), "the graph never started"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()[-2000:]
    assert "interrupted" in err.decode()
    assert processes_naming(str(out)) == []  # every node process is gone
    (plan,) = plan_runs(["static"], [1000], out, 1000, "lockstep", {})
    assert isinstance(plan, PlannedRun) and finished_record(plan.options) is None
