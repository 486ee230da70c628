"""`multicam evaluate` on real rosbag2 / MCAP bags: offline == online, and bad bags."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from multicam_bringup.cli import main
from multicam_common import topics
from multicam_metrics.bags import BagMissingTopicError, read_run
from multicam_metrics.online import METRIC_NAMES
from multicam_metrics.summary import run_series, summarise

from helpers.commands import MULTICAM
from helpers.metrics_bag import write_run_bag
from helpers.metrics_records import same_value

FRAMES = 70  # > 60: M_S has full windows


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    return write_run_bag(tmp_path_factory.mktemp("bags") / "random_run", frames=FRAMES)


def test_offline_metrics_equal_the_online_ones_recorded_in_the_bag(run_bag):
    record = read_run(run_bag)
    assert record.complete and record.frames_present == FRAMES
    assert len(record.metrics_online) == FRAMES
    offline = run_series(record).per_frame()
    for frame, online in enumerate(record.metrics_online):
        assert tuple(online) == METRIC_NAMES
        for name in METRIC_NAMES:
            assert same_value(offline[name][frame], online[name]), (name, frame)
    assert np.any(offline["M_S_all"] > 0) and np.any(offline["M_J_all"] > 0)


def test_evaluate_writes_tables_and_figures_that_match_the_summary(run_bag, tmp_path, capsys):
    out = tmp_path / "evaluation"
    assert main(["evaluate", str(run_bag), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "reading bags" in captured.err  # the progress bar
    assert "| random (A_R) | 1 |" in captured.out
    document = json.loads((out / "table.json").read_text())
    summary = summarise(read_run(run_bag))
    row = document["rows"][0]
    assert row["algorithm"] == "random" and row["seeds"] == [1000]
    assert row["values"]["M_R"] == summary["visual"]["M_R"]
    assert row["values"]["M_S_all"] == summary["motion"]["M_S"]["all"]
    assert document["runs"][0]["source"] == str(run_bag)
    figures = sorted(path.name for path in (out / "figures").glob("*.png"))
    assert len(figures) == 6
    assert all((out / "figures" / name).stat().st_size > 5000 for name in figures)


def test_a_bag_left_unclosed_and_truncated_is_read_and_flagged_partial(run_bag, tmp_path, capsys):
    broken = tmp_path / "killed"
    shutil.copytree(run_bag, broken)
    (broken / "metadata.yaml").unlink()  # what a SIGKILLed recorder leaves
    mcap = next(broken.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size * 2 // 3])
    record = read_run(broken)
    assert not record.complete and 0 < record.frames_present < FRAMES
    out = tmp_path / "evaluation"
    assert main(["evaluate", str(broken), "--out", str(out), "--no-figures"]) == 0
    captured = capsys.readouterr()
    assert "bag was not closed" in captured.err and "PARTIAL" in captured.err
    assert json.loads((out / "table.json").read_text())["rows"][0]["partial"] is True


def test_a_closed_bag_with_a_truncated_file_is_evaluated_as_partial(run_bag, tmp_path, capsys):
    broken = tmp_path / "cut"
    shutil.copytree(run_bag, broken)
    mcap = next(broken.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    assert main(["evaluate", str(broken), "--out", str(tmp_path / "out"), "--no-figures"]) == 0
    captured = capsys.readouterr()
    assert f"{broken} is PARTIAL" in captured.err and "bag was not closed" in captured.err
    assert " PARTIAL" in captured.out and "Traceback" not in captured.err


def test_a_bag_without_the_tissue_cloud_names_the_missing_topic(tmp_path, capsys):
    bag = write_run_bag(tmp_path / "no_cloud", frames=5, skip_topics=(topics.TISSUE_POINTS,))
    with pytest.raises(BagMissingTopicError, match=topics.TISSUE_POINTS):
        read_run(bag)
    assert main(["evaluate", str(bag), "--out", str(tmp_path / "out")]) == 2
    assert f"no {topics.TISSUE_POINTS}" in capsys.readouterr().err


def test_evaluate_of_a_missing_bag_exits_2_without_a_traceback(tmp_path):
    result = subprocess.run(
        [*MULTICAM, "evaluate", str(tmp_path / "nothing"), "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "multicam evaluate: error:" in result.stderr and "no such bag" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("text", ["abc", "M_X=3", "M_J=", "M_J=1,M_S"])
def test_a_malformed_comfort_threshold_is_an_argument_error(text, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["evaluate", "bag", "--out", "out", "--comfort-threshold", text])
    assert exit_info.value.code == 2
    assert "--comfort-threshold" in capsys.readouterr().err
