"""Statistics over seeds: mean and Student-t interval, Table I over seeds, the kappa_m sweep."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from multicam_metrics.reports.over_seeds import (
    comparison_rows,
    markdown_comparison,
    write_comparison,
)
from multicam_metrics.reports.table import TABLE_COLUMNS, evaluate_records, table_rows
from multicam_metrics.reports.tradeoff import (
    SweepError,
    compare_summaries,
    plot_sweep,
    sweep_points,
)
from multicam_metrics.statistics import (
    MeanInterval,
    StatisticsError,
    format_interval,
    mean_interval,
)

from helpers.metrics_records import make_record

SMALL_GRID = (12, 16)

# --- mean and confidence interval ----------------------------------------------------------


def test_interval_of_one_to_five_is_the_textbook_t_interval():
    # mean 3, s = sqrt(2.5), t(0.975, 4) = 2.7764451..., half-width = t * s / sqrt(5)
    interval = mean_interval([1, 2, 3, 4, 5])
    assert interval.mean == 3.0 and interval.n == 5
    assert interval.half_width == pytest.approx(2.7764451052 * math.sqrt(2.5) / math.sqrt(5))
    assert (interval.low, interval.high) == pytest.approx((1.036757, 4.963243), abs=1e-6)


def test_two_seeds_use_the_one_degree_of_freedom_quantile():
    interval = mean_interval([0.40, 0.44])
    # t(0.975, 1) = 12.7062047...; s / sqrt(2) = 0.02
    assert interval.half_width == pytest.approx(12.7062047362 * 0.02)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=2, max_size=12),
    st.sampled_from([0.8, 0.9, 0.95, 0.99]),
)
def test_interval_equals_scipy_t_interval(values, confidence):
    interval = mean_interval(values, confidence)
    array = np.asarray(values)
    scale = stats.sem(array)
    if scale == 0.0:
        assert interval.half_width == 0.0
        return
    low, high = stats.t.interval(confidence, len(values) - 1, loc=array.mean(), scale=scale)
    assert interval.mean == pytest.approx(array.mean(), abs=1e-9)
    assert (interval.low, interval.high) == pytest.approx((low, high), rel=1e-9, abs=1e-9)


def test_higher_confidence_gives_a_wider_interval():
    values = [0.61, 0.64, 0.66, 0.60]
    widths = [mean_interval(values, c).half_width for c in (0.8, 0.95, 0.99)]
    assert widths == sorted(widths) and widths[0] < widths[-1]


def test_one_value_has_a_mean_but_no_interval():
    interval = mean_interval([0.392])
    assert (interval.mean, interval.n, interval.has_interval) == (0.392, 1, False)
    assert (interval.low, interval.high, interval.half_width) == (None, None, None)
    assert format_interval(interval) == "0.392"


def test_format_shows_the_half_width_after_plus_minus():
    assert format_interval(MeanInterval(0.64, 3, 0.95, 0.0123, 0.6277, 0.6523)) == "0.640 ± 0.012"


@pytest.mark.parametrize(
    ("values", "confidence", "words"),
    [
        ([], 0.95, "non-empty"),
        ([1.0, float("nan")], 0.95, "finite"),
        ([1.0, float("inf")], 0.95, "finite"),
        ([1.0, 2.0], 1.0, "confidence"),
        ([1.0, 2.0], 0.0, "confidence"),
        ([[1.0, 2.0]], 0.95, "non-empty list"),
    ],
)
def test_bad_values_or_confidence_are_a_named_error(values, confidence, words):
    with pytest.raises(StatisticsError, match=words):
        mean_interval(values, confidence)


# --- Table I over seeds --------------------------------------------------------------------


@pytest.fixture(scope="module")
def evaluation():
    """static and jerk on three seeds, random on one (synthetic records, a small grid)."""
    records = [
        make_record(algorithm, seed, frames=40, step_probability=probability, grid=SMALL_GRID)
        for algorithm, probability, seeds in (
            ("static", 0.0, (1, 2, 3)),
            ("random", 1.0, (1,)),
            ("jerk", 0.3, (1, 2, 3)),
        )
        for seed in seeds
    ]
    return evaluate_records(records)


def test_rows_hold_the_interval_of_each_metric_over_the_algorithms_seeds(evaluation):
    rows = {row["algorithm"]: row for row in comparison_rows(evaluation)}
    for algorithm, row in rows.items():
        runs = evaluation.runs_of(algorithm)
        for name in ("M_R", "M_J_all"):
            expected = mean_interval(
                [
                    run.summary["visual"][name]
                    if name == "M_R"
                    else run.summary["motion"]["M_J"]["all"]
                    for run in runs
                ]
            )
            assert row["interval"][name] == expected.to_dict()
            assert row["values"][name] == pytest.approx(expected.mean)
    assert rows["jerk"]["interval"]["M_R"]["n"] == 3
    assert rows["random"]["interval"]["M_R"]["half_width"] is None


def test_differences_against_jerk_are_those_of_table_i(evaluation):
    rows = comparison_rows(evaluation)
    plain = table_rows(evaluation)
    for row, reference in zip(rows, plain, strict=True):
        assert (
            row["difference_vs_reference_percent"] == reference["difference_vs_reference_percent"]
        )


def test_markdown_shows_plus_minus_and_says_when_n_is_one(evaluation):
    text = markdown_comparison(evaluation)
    assert "95% confidence interval" in text
    static_line = next(line for line in text.splitlines() if line.startswith("| static"))
    random_line = next(line for line in text.splitlines() if line.startswith("| random"))
    # Every cell has its interval but the path efficiencies of cameras that never moved.
    assert static_line.count("±") + static_line.count("| – ") == len(TABLE_COLUMNS)
    assert static_line.count("| – ") == 4
    assert "n = 1: no interval" in random_line and "±" not in random_line
    assert "| vs jerk |" in text


def test_written_csv_has_ci_columns_and_json_the_intervals(evaluation, tmp_path):
    paths = write_comparison(evaluation, tmp_path)
    assert [p.name for p in paths] == ["table.md", "table.csv", "table.json"]
    with (tmp_path / "table.csv").open() as handle:
        table = list(csv.DictReader(handle))
    means = {row["algorithm"]: row for row in table if row["row"] == "mean"}
    assert set(means) == {"static", "random", "jerk"}
    jerk = means["jerk"]
    assert float(jerk["M_R_ci95_low"]) <= float(jerk["M_R"]) <= float(jerk["M_R_ci95_high"])
    assert means["random"]["M_R_ci95_low"] == ""
    document = json.loads((tmp_path / "table.json").read_text())
    assert document["confidence"] == 0.95 and document["reference"] == "jerk"
    assert len(document["runs"]) == 7
    assert document["rows"][0]["interval"]["M_V"]["n"] == 3


# --- the kappa_m sweep ---------------------------------------------------------------------


def _summary(reconstructability: float, jerk: float) -> dict:
    return {"visual": {"M_R": reconstructability}, "motion": {"M_J": {"all": jerk}}}


SWEEP = {
    0.2: [_summary(0.40, 30.0), _summary(0.42, 34.0), _summary(0.41, 32.0)],
    None: [_summary(0.45, 90.0), _summary(0.47, 110.0), _summary(0.46, 100.0)],
    1.0: [_summary(0.44, 60.0), _summary(0.45, 70.0), _summary(0.46, 65.0)],
    0.1: [_summary(0.35, 12.0)],
}


def test_sweep_points_run_from_no_penalty_to_the_strongest():
    points = sweep_points(SWEEP)
    assert [p.kappa_m for p in points] == [None, 1.0, 0.2, 0.1]
    assert [p.label for p in points] == ["no penalty (c3)", "κ_m = 1", "κ_m = 0.2", "κ_m = 0.1"]
    assert points[2].reconstructability == mean_interval([0.40, 0.42, 0.41])
    assert points[2].jerk == mean_interval([30.0, 34.0, 32.0])
    assert not points[3].jerk.has_interval  # one seed: a point without bars


def test_sweep_plot_is_written_as_a_png(tmp_path):
    path = plot_sweep(SWEEP, tmp_path / "sweep" / "kappa_m.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size > 10_000  # axes, four points and labels, not an empty canvas


@pytest.mark.parametrize(
    ("summaries", "words"),
    [
        ({}, "no models"),
        ({-0.5: [_summary(0.4, 1.0)]}, "positive"),
        ({float("nan"): [_summary(0.4, 1.0)]}, "positive"),
        ({0.2: []}, "no run summaries"),
        ({0.2: [{"visual": {}, "motion": {"M_J": {"all": 1.0}}}]}, "visual.M_R"),
        ({0.2: [{"visual": {"M_R": 0.4}}]}, "motion.M_J.all"),
    ],
)
def test_a_malformed_sweep_is_a_named_error(summaries, words):
    with pytest.raises(SweepError, match=words):
        sweep_points(summaries)


def test_sweep_summaries_are_read_from_a_compare_table(evaluation, tmp_path):
    write_comparison(evaluation, tmp_path)
    summaries = compare_summaries(tmp_path, "jerk")
    assert summaries == [run.summary for run in evaluation.runs_of("jerk")]
    assert sweep_points({0.2: summaries})[0].jerk.n == 3
    with pytest.raises(SweepError, match="no c3 runs"):
        compare_summaries(tmp_path, "c3")
    with pytest.raises(SweepError, match="not a compare table"):
        compare_summaries(tmp_path / "missing", "jerk")
