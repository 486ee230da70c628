"""Table I over several seeds: per metric the mean over seeds and its 95% confidence interval.

Built on :func:`multicam_metrics.report.table_rows` (means, percentage difference against
the ``jerk`` algorithm, comfort); this module adds, per algorithm and metric, the
Student-t interval of :mod:`multicam_metrics.statistics` over the algorithm's runs (one
run per seed), and writes ``table.md``, ``table.csv`` and ``table.json``:

- ``table.md``: cells ``mean ± half-width``; under each algorithm its percentage
  difference of the means against jerk (the paper's grey rows); a comfort table whose
  fractions and switch counts carry their intervals too. n = 1 gives no interval (said
  in the table).
- ``table.csv``: per metric three columns, ``<metric>``, ``<metric>_ci95_low`` and
  ``<metric>_ci95_high`` (empty when n = 1).
- ``table.json``: the rows (with ``interval`` per metric), the comfort thresholds, and
  every run's summary and source bag.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from pathlib import Path

from multicam_metrics.report import (
    TABLE_COLUMNS,
    Evaluation,
    _flat_values,
    _threshold_text,
    metric_table_lines,
    reading_guide,
    table_document,
    table_rows,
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
        flat = [_flat_values(run.summary) for run in runs]
        row["interval"] = {
            name: mean_interval([values[name] for values in flat], confidence).to_dict()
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


def _cell(interval: Mapping) -> str:
    return format_interval(MeanInterval(**interval))


def markdown_comparison(evaluation: Evaluation, confidence: float = CONFIDENCE) -> str:
    """Table I over seeds (mean ± CI half-width, difference rows) and comfort, as Markdown."""
    rows = comparison_rows(evaluation, confidence)
    reference = evaluation.reference
    percent = _percent(confidence)
    seeds = sorted({seed for row in rows for seed in row["seeds"] if seed is not None})
    single = [row["algorithm"] for row in rows if row["runs"] < 2]
    lines = [
        f"# Table I over seeds: mean ± {percent}% confidence interval",
        "",
        f"Seeds: {', '.join(map(str, seeds)) or 'unknown'}. Each cell is the mean over the "
        f"algorithm's seeds ± the half-width of the two-sided {percent}% Student-t interval "
        "(n - 1 degrees of freedom). "
        + (f"n = 1 (no interval, the mean alone): {', '.join(single)}. " if single else "")
        + reading_guide(reference),
        "",
        *metric_table_lines(
            rows,
            reference,
            "seeds",
            count=lambda row: (
                str(row["runs"]) + (" (n = 1: no interval)" if row["runs"] < 2 else "")
            ),
            cell=lambda row, name: _cell(row["interval"][name]),
        ),
    ]
    lines += [
        "",
        f"# Comfort (Fig. 5, quantified), mean ± {percent}% confidence interval",
        "",
        "Threshold: " + _threshold_text(evaluation) + ". Fraction = frames with at least one "
        "camera under the threshold; switches = changes of the preferred (smoothest) view.",
        "",
        "| algorithm | M_J threshold | M_J fraction under | M_J switches | M_S threshold"
        " | M_S fraction under | M_S switches |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        cells = [row["algorithm"]]
        for metric in MOTION_NAMES:
            interval = row["comfort_interval"][metric]
            cells += [
                f"{row['comfort'][metric]['threshold']:.3f}",
                _cell(interval["fraction_under_threshold"]),
                format_interval(MeanInterval(**interval["preferred_view_switches"]), digits=1),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def csv_header(confidence: float = CONFIDENCE) -> list[str]:
    """``algorithm, row, runs`` then ``<metric>, <metric>_ci95_low, <metric>_ci95_high``."""
    suffix = f"ci{_percent(confidence)}"
    columns = ["algorithm", "row", "runs"]
    for name in TABLE_COLUMNS:
        columns += [name, f"{name}_{suffix}_low", f"{name}_{suffix}_high"]
    return columns


def _blank(value: float | None) -> str:
    return "" if value is None else repr(value)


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
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = comparison_rows(evaluation, confidence)

    markdown_path = out_dir / "table.md"
    markdown_path.write_text(markdown_comparison(evaluation, confidence), encoding="utf-8")

    csv_path = out_dir / "table.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(csv_header(confidence))
        for row in rows:
            cells = [row["algorithm"], "mean", row["runs"]]
            for name in TABLE_COLUMNS:
                interval = row["interval"][name]
                cells += [repr(interval["mean"]), _blank(interval["low"]), _blank(interval["high"])]
            writer.writerow(cells)
            difference = row["difference_vs_reference_percent"]
            if difference is not None:
                cells = [row["algorithm"], f"difference_vs_{evaluation.reference}_percent", ""]
                for name in TABLE_COLUMNS:
                    cells += [_blank(difference[name]), "", ""]
                writer.writerow(cells)

    json_path = out_dir / "table.json"
    document = {"confidence": confidence, **table_document(evaluation, rows)}
    json_path.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    return [markdown_path, csv_path, json_path]
