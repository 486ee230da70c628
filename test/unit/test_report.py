"""Offline evaluation: Table I layout, percentage differences, comfort thresholds, figures."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from matplotlib.image import imread

from multicam_metrics.errors import MetricsError
from multicam_metrics.reports.figures import FIGURES, write_figure_sets, write_figures
from multicam_metrics.reports.table import (
    TABLE_COLUMNS,
    evaluate_records,
    markdown_table,
    percent_difference,
    table_rows,
    write_tables,
)
from multicam_metrics.summary import summarise

from helpers.metrics_records import make_record

FRAMES = 75


@pytest.fixture(scope="module")
def evaluation():
    records = [
        make_record("jerk", 1, FRAMES, step_probability=0.2),
        make_record("random", 2, FRAMES),
        make_record("static", 3, FRAMES, step_probability=0.0),
        make_record("q3d", 4, FRAMES, step_probability=0.5),
        make_record("random", 5, FRAMES),
    ]
    return evaluate_records(records)


def test_rows_follow_the_papers_algorithm_order_one_per_algorithm(evaluation):
    rows = table_rows(evaluation)
    assert [row["algorithm"] for row in rows] == ["static", "random", "q3d", "jerk"]
    assert [row["symbol"] for row in rows] == ["A_S", "A_R", "A_Q", "A_J"]
    random_row = rows[1]
    assert random_row["runs"] == 2 and random_row["seeds"] == [2, 5]


def test_a_row_holds_the_mean_over_the_algorithms_runs(evaluation):
    random_runs = evaluation.runs_of("random")
    random_row = table_rows(evaluation)[1]
    for metric in ("M_J", "M_S"):
        expected = np.mean([run.summary["motion"][metric]["camera2"] for run in random_runs])
        assert random_row["values"][f"{metric}_camera2"] == pytest.approx(expected)
    expected = np.mean([run.summary["visual"]["M_AR"] for run in random_runs])
    assert random_row["values"]["M_AR"] == pytest.approx(expected)


def test_differences_are_percentages_against_the_jerk_row(evaluation):
    rows = {row["algorithm"]: row for row in table_rows(evaluation)}
    jerk = rows["jerk"]["values"]
    assert all(value == 0.0 for value in rows["jerk"]["difference_vs_reference_percent"].values())
    for name in TABLE_COLUMNS:
        expected = 100.0 * (rows["random"]["values"][name] - jerk[name]) / abs(jerk[name])
        assert rows["random"]["difference_vs_reference_percent"][name] == pytest.approx(expected)
    # static cameras score 0 motion: -100 % against jerk
    assert rows["static"]["difference_vs_reference_percent"]["M_J_all"] == pytest.approx(-100.0)


def test_percent_difference_reproduces_the_papers_grey_row_and_refuses_a_zero_reference():
    assert percent_difference(48.655, 29.564) == pytest.approx(64.58, abs=0.01)  # A_S M_J all
    assert percent_difference(0.640, 0.647) == pytest.approx(-1.08, abs=0.01)  # A_S M_V
    assert percent_difference(1.0, 0.0) is None


def test_without_a_jerk_run_there_are_no_difference_rows():
    evaluation = evaluate_records([make_record("c1", 1, 70), make_record("c2", 2, 70)])
    assert evaluation.reference is None
    assert all(row["difference_vs_reference_percent"] is None for row in table_rows(evaluation))
    assert "no difference rows" in markdown_table(evaluation)


def test_comfort_threshold_comes_from_the_q3d_run(evaluation):
    q3d = evaluation.runs_of("q3d")[0]
    for metric in ("M_J", "M_S"):
        value, source = evaluation.thresholds[metric]
        assert source == "q3d mean"
        assert value == q3d.summary["motion"][metric]["all"]
        for run in evaluation.runs:
            assert run.summary["comfort"][metric]["threshold"] == value
            assert run.summary["comfort"][metric]["threshold_source"] == "q3d mean"


def test_a_given_comfort_threshold_overrides_q3d_and_matches_summarise():
    records = [make_record("q3d", 1, 70), make_record("jerk", 2, 70, step_probability=0.3)]
    evaluation = evaluate_records(records, comfort_threshold={"M_J": 100.0})
    assert evaluation.thresholds["M_J"] == (100.0, "given")
    assert evaluation.thresholds["M_S"][1] == "q3d mean"
    jerk_comfort = evaluation.runs_of("jerk")[0].summary["comfort"]["M_J"]
    direct = summarise(records[1], comfort_threshold=100.0)["comfort"]["M_J"]
    assert jerk_comfort["fraction_under_threshold"] == direct["fraction_under_threshold"]


def test_without_q3d_or_a_given_threshold_each_run_uses_its_own_mean():
    evaluation = evaluate_records([make_record("c3", 1, 70)])
    assert evaluation.thresholds == {"M_J": None, "M_S": None}
    assert evaluation.runs[0].summary["comfort"]["M_J"]["threshold_source"] == "run mean"
    assert "own mean" in markdown_table(evaluation)


def test_tables_are_written_in_the_table_i_layout(evaluation, tmp_path):
    paths = write_tables(evaluation, tmp_path)
    assert sorted(p.name for p in paths) == ["table.csv", "table.json", "table.md"]
    with (tmp_path / "table.csv").open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == ["algorithm", "row", "runs", *TABLE_COLUMNS]
    assert [r[:2] for r in rows[1:3]] == [
        ["static", "mean"],
        ["static", "difference_vs_jerk_percent"],
    ]
    assert len(rows) == 1 + 2 * 4
    document = json.loads((tmp_path / "table.json").read_text())
    assert document["reference"] == "jerk" and document["columns"] == list(TABLE_COLUMNS)
    assert len(document["runs"]) == 5
    random_mean = next(r for r in rows if r[:2] == ["random", "mean"])
    assert (
        float(random_mean[3 + TABLE_COLUMNS.index("M_V")]) == document["rows"][1]["values"]["M_V"]
    )
    markdown = (tmp_path / "table.md").read_text()
    assert "| algorithm | runs | M_V | M_R | M_T-R | M_A-R | M_J camera1 |" in markdown
    assert markdown.count("| vs jerk |") == 4


def test_a_partial_run_is_flagged_in_the_table():
    record = make_record("c1", 1, 70)
    record.partial = True
    evaluation = evaluate_records([record])
    assert table_rows(evaluation)[0]["partial"] is True
    assert "PARTIAL" in markdown_table(evaluation)


def test_every_figure_is_written_and_not_blank(evaluation, tmp_path):
    paths = write_figures(evaluation, tmp_path / "figures")
    assert sorted(p.name for p in paths) == sorted(FIGURES)
    for path in paths:
        image = imread(path)
        assert image.shape[0] > 100 and image.shape[1] > 100, path.name
        assert float(np.std(image[..., :3])) > 0.01, f"{path.name} is blank"


def test_figure_sets_drawn_by_two_workers_are_the_files_drawn_here(evaluation, tmp_path):
    halves = [
        type(evaluation)(runs=evaluation.runs[:2], thresholds=evaluation.thresholds),
        type(evaluation)(runs=evaluation.runs[2:], thresholds=evaluation.thresholds),
    ]
    here = [write_figures(half, tmp_path / "here" / str(i)) for i, half in enumerate(halves)]
    sets = [(half, tmp_path / "pool" / str(i)) for i, half in enumerate(halves)]
    pooled = write_figure_sets(sets, workers=2, quiet=True)
    assert [p.relative_to(tmp_path / "pool") for p in pooled] == [
        p.relative_to(tmp_path / "here") for paths in here for p in paths
    ]
    for drawn_here, drawn_by_a_worker in zip(sum(here, []), pooled, strict=True):
        assert drawn_by_a_worker.read_bytes() == drawn_here.read_bytes(), drawn_here.name


def test_figures_of_a_bag_without_commands_reward_or_tool_pose_still_render(tmp_path):
    record = make_record("c2", 1, 70)  # filled as read_run fills what a bag lacks
    record.actions = np.zeros_like(record.actions)
    record.reward = np.full_like(record.reward, np.nan)
    record.tool_tip_mm = np.full_like(record.tool_tip_mm, np.nan)
    paths = write_figures(evaluate_records([record]), tmp_path)
    assert all(path.stat().st_size > 1000 for path in paths)


def test_no_runs_is_a_named_error():
    with pytest.raises(MetricsError, match="no runs"):
        evaluate_records([])
