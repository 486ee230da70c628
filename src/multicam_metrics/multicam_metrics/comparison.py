"""Table I over several seeds: per metric the mean over seeds and its 95% confidence interval.

Built on :func:`multicam_metrics.reports.table.table_rows` (means, percentage difference against
the ``jerk`` algorithm, comfort); this module adds, per algorithm and metric, the
Student-t interval of :mod:`multicam_metrics.statistics` over the algorithm's runs (one
run per seed). :class:`IntervalTable` gives the cells to the one Table I writer
(:func:`multicam_metrics.reports.table.write_tables`), which writes ``table.md``, ``table.csv``
and ``table.json``:

- ``table.md``: cells ``mean ± half-width``; under each algorithm its percentage
  difference of the means against jerk (the paper's grey rows); a comfort table whose
  fractions and switch counts carry their intervals too. n = 1 gives no interval (said
  in the table).
- ``table.csv``: per metric three columns, ``<metric>``, ``<metric>_ci95_low`` and
  ``<metric>_ci95_high`` (empty when n = 1).
- ``table.json``: the confidence, the rows (with ``interval`` per metric), the comfort
  thresholds, and every run's summary and source bag.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from multicam_metrics.reports.table import (
    TABLE_COLUMNS,
    Evaluation,
    MeanTable,
    csv_value,
    flat_values,
    markdown_table,
    reading_guide,
    table_rows,
    write_tables,
)
from multicam_metrics.statistics import CONFIDENCE, MeanInterval, format_interval, mean_interval
from multicam_metrics.summary import MOTION_NAMES

COMFORT_VALUES = ("fraction_under_threshold", "preferred_view_switches")


def _percent(confidence: float) -> str:
    return f"{100.0 * confidence:g}"


def comparison_rows(evaluation: Evaluation, confidence: float = CONFIDENCE) -> list[dict]:
    """:func:`report.table_rows` plus intervals over each algorithm's runs.

    Each row gains ``interval`` (metric name -> :meth:`MeanInterval.to_dict`) and
    ``comfort_interval`` (``"M_J"`` / ``"M_S"`` -> ``fraction_under_threshold`` /
    ``preferred_view_switches`` -> interval dict).

    Raises:
        StatisticsError: a metric is not finite in some run.
    """
    rows = table_rows(evaluation)
    for row in rows:
        runs = evaluation.runs_of(row["algorithm"])
        flat = [flat_values(run.summary) for run in runs]
        row["interval"] = {
            name: finite_interval([values[name] for values in flat], confidence)
            for name in TABLE_COLUMNS
        }
        row["comfort_interval"] = {
            metric: {
                key: mean_interval(
                    [run.summary["comfort"][metric][key] for run in runs], confidence
                ).to_dict()
                for key in COMFORT_VALUES
            }
            for metric in MOTION_NAMES
        }
    return rows


def finite_interval(values: list[float], confidence: float) -> dict:
    """The interval of the finite values (a null path efficiency is NaN and left out);
    with none, every field but ``n`` (0) and ``confidence`` is None."""
    finite = [value for value in values if math.isfinite(value)]
    if not finite:
        empty = dict.fromkeys(("mean", "half_width", "low", "high"))
        return {**empty, "n": 0, "confidence": confidence}
    return mean_interval(finite, confidence).to_dict()


def _cell(interval: Mapping, digits: int = 3) -> str:
    if interval["mean"] is None:
        return "–"
    return format_interval(MeanInterval(**interval), digits=digits)


@dataclass(frozen=True)
class IntervalTable(MeanTable):
    """Table I over seeds: each cell the mean over an algorithm's seeds ± the half-width of
    its two-sided ``confidence`` Student-t interval (n - 1 degrees of freedom)."""

    confidence: float = CONFIDENCE
    count_title = "seeds"

    def rows(self, evaluation: Evaluation) -> list[dict]:
        """The rows with their intervals (:func:`comparison_rows`)."""
        return comparison_rows(evaluation, self.confidence)

    def heading(self, reference: str | None) -> str:
        return f"# Table I over seeds: mean ± {_percent(self.confidence)}% confidence interval"

    def introduction(self, rows: list[dict], reference: str | None) -> str:
        percent = _percent(self.confidence)
        seeds = sorted({seed for row in rows for seed in row["seeds"] if seed is not None})
        single = [row["algorithm"] for row in rows if row["runs"] < 2]
        return (
            f"Seeds: {', '.join(map(str, seeds)) or 'unknown'}. Each cell is the mean over the "
            f"algorithm's seeds ± the half-width of the two-sided {percent}% Student-t interval "
            "(n - 1 degrees of freedom). "
            + (f"n = 1 (no interval, the mean alone): {', '.join(single)}. " if single else "")
            + reading_guide(reference)
        )

    def count(self, row: dict) -> str:
        return str(row["runs"]) + (" (n = 1: no interval)" if row["runs"] < 2 else "")

    def cell(self, row: dict, name: str) -> str:
        return _cell(row["interval"][name])

    def comfort_heading(self) -> str:
        percent = _percent(self.confidence)
        return f"# Comfort (Fig. 5, quantified), mean ± {percent}% confidence interval"

    def comfort_cells(self, row: dict, metric: str) -> list[str]:
        interval = row["comfort_interval"][metric]
        return [
            f"{row['comfort'][metric]['threshold']:.3f}",
            _cell(interval["fraction_under_threshold"]),
            _cell(interval["preferred_view_switches"], digits=1),
        ]

    def csv_columns(self, name: str) -> list[str]:
        suffix = f"ci{_percent(self.confidence)}"
        return [name, f"{name}_{suffix}_low", f"{name}_{suffix}_high"]

    def csv_cells(self, row: dict, name: str) -> list[str]:
        interval = row["interval"][name]
        return [
            csv_value(interval["mean"]),
            csv_value(interval["low"]),
            csv_value(interval["high"]),
        ]

    def document_fields(self) -> dict:
        return {"confidence": self.confidence}


def markdown_comparison(evaluation: Evaluation, confidence: float = CONFIDENCE) -> str:
    """Table I over seeds (mean ± CI half-width, difference rows) and comfort, as Markdown."""
    return markdown_table(evaluation, IntervalTable(confidence))


def write_comparison(
    evaluation: Evaluation, out_dir: str | Path, confidence: float = CONFIDENCE
) -> list[Path]:
    """Write ``table.md``, ``table.csv`` and ``table.json`` (module docstring) into ``out_dir``.

    Returns:
        The paths written.

    Raises:
        OSError: ``out_dir`` cannot be created or written.
        StatisticsError: a metric is not finite in some run.
    """
    return write_tables(evaluation, out_dir, IntervalTable(confidence))
