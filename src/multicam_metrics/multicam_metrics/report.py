"""Offline evaluation of several runs: the paper's Table I as Markdown, CSV and JSON.

One row per algorithm (the mean over its runs when there are several seeds): M_V, M_R,
M_T-R, M_A-R, then M_J and M_S per camera and over all cameras, the motion quality
(reversals per second and path efficiency, per camera and all; a path efficiency that is
null in a run, a camera that never moved with purpose, is left out of the mean, and a cell
with none shows "–"), and under it the
percentage difference of each against the ``jerk`` algorithm (``100 (x - x_jerk) /
|x_jerk|``, as in the paper's grey rows) when a jerk run is among the inputs.

The comfort threshold (docs/metrics.md) is, in this order: the number(s) given, the
mean "all cameras" score of the ``q3d`` runs, or each run's own mean (flagged as such).

This module holds the one Table I writer (:func:`markdown_table`, :func:`write_tables`),
for the runs of one evaluation (:class:`MeanTable`, ``multicam evaluate``) and for runs
over seeds (:class:`multicam_metrics.reports.over_seeds.IntervalTable`, ``multicam compare``):
the layout, difference rows, comfort table and files are written here once, and a table
variant gives only its rows and cells.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from multicam_common.record import RunRecord
from multicam_metrics.config import MetricsConfig
from multicam_metrics.errors import MetricsError
from multicam_metrics.health import summarise_health
from multicam_metrics.motion_quality import QUALITY_NAMES
from multicam_metrics.online import METRIC_NAMES
from multicam_metrics.summary import (
    MOTION_NAMES,
    ComfortThreshold,
    RunSeries,
    motion_means,
    run_series,
    summarise_series,
)

REFERENCE_ALGORITHM = "jerk"
THRESHOLD_ALGORITHM = "q3d"
# The algorithm ids in Table I's order, with the paper's symbols (the planner is ours).
PAPER_SYMBOLS = {
    "static": "A_S",
    "random": "A_R",
    "q3d": "A_Q",
    "c1": "A_C1",
    "c2": "A_C2",
    "c3": "A_C3",
    "jerk": "A_J",
    "planner": "model-based",
}
ALGORITHM_ORDER = tuple(PAPER_SYMBOLS)
COLUMN_TITLES = {
    "M_V": "M_V",
    "M_R": "M_R",
    "M_TR": "M_T-R",
    "M_AR": "M_A-R",
    **{
        f"M_{m}_{key}": f"M_{m} {key}"
        for m in "JS"
        for key in ("camera1", "camera2", "camera3", "all")
    },
    **{
        f"{name}_{key}": f"{title} {key}"
        for name, title in zip(QUALITY_NAMES, ("reversals/s", "path eff."), strict=True)
        for key in ("camera1", "camera2", "camera3", "all")
    },
}
CAMERA_KEYS = ("camera1", "camera2", "camera3", "all")
HIGHER_IS_BETTER = {"M_V", "M_R", "M_TR", "M_AR", *(f"path_efficiency_{k}" for k in CAMERA_KEYS)}
# Table I's columns: the online metrics, with the mean path per camera beside M_J (a policy
# that makes one move and holds has a small M_J and a small path). A longer path is
# neither better nor worse, so its difference row carries no "(better)".
TABLE_COLUMNS = (
    *METRIC_NAMES[: METRIC_NAMES.index("M_J_all") + 1],
    "path_mm_all",
    *METRIC_NAMES[METRIC_NAMES.index("M_J_all") + 1 :],
)
COLUMN_TITLES["path_mm_all"] = "path mm all"
NEUTRAL_COLUMNS = {"path_mm_all"}


@dataclass(frozen=True)
class RunResult:
    """One evaluated run: its record, per-frame series and summary.

    ``label`` (``algorithm/seed``, unique within an evaluation) names the run in figures;
    ``source`` is where it came from (a bag path), if known.
    """

    label: str
    source: str
    algorithm: str
    seed: int | None
    record: RunRecord
    series: RunSeries
    summary: dict
    partial: bool = False
    warnings: tuple[str, ...] = ()
    health: dict = field(default_factory=dict)  # multicam_metrics.health.summarise_health


@dataclass(frozen=True)
class Evaluation:
    """Every run of an evaluation and the comfort thresholds used for them."""

    runs: list[RunResult]
    thresholds: dict[str, tuple[float, str] | None] = field(default_factory=dict)

    @property
    def algorithms(self) -> list[str]:
        """Algorithms present, in table order (unknown ids last, alphabetically)."""
        present = {run.algorithm for run in self.runs}
        known = [name for name in ALGORITHM_ORDER if name in present]
        return known + sorted(present - set(ALGORITHM_ORDER))

    @property
    def reference(self) -> str | None:
        """The algorithm differences are taken against (``jerk``), if present."""
        return REFERENCE_ALGORITHM if REFERENCE_ALGORITHM in self.algorithms else None

    def runs_of(self, algorithm: str) -> list[RunResult]:
        """The runs of one algorithm, in input order."""
        return [run for run in self.runs if run.algorithm == algorithm]

    def threshold_of(self, run: RunResult, metric: str) -> float:
        """The comfort threshold actually applied to ``run`` for ``metric``."""
        return float(run.summary["comfort"][metric]["threshold"])


def flat_values(summary: Mapping) -> dict[str, float]:
    """A run summary's values of every Table I column (:data:`TABLE_COLUMNS`)."""
    values = {name: summary["visual"][name] for name in ("M_V", "M_R", "M_TR", "M_AR")}
    for metric in MOTION_NAMES:
        for key, value in summary["motion"][metric].items():
            values[f"{metric}_{key}"] = value
    if "path_mm" not in summary["motion"]:
        raise MetricsError("a run summary without motion.path_mm (written before it): re-run it")
    values["path_mm_all"] = summary["motion"]["path_mm"]["all"]
    for name in QUALITY_NAMES:
        if name not in summary["motion"]:
            raise MetricsError(
                f"a run summary without motion.{name} (written before it): re-run it"
            )
        for key, value in summary["motion"][name].items():
            values[f"{name}_{key}"] = math.nan if value is None else value
    return {name: float(values[name]) for name in TABLE_COLUMNS}


def finite_mean(values: Iterable[float]) -> float:
    """The mean of the finite values (a null path efficiency is NaN), NaN if there is none."""
    finite = [value for value in values if math.isfinite(value)]
    return float(np.mean(finite)) if finite else math.nan


def percent_difference(value: float, reference: float) -> float | None:
    """``100 (value - reference) / |reference|``; ``None`` when the reference is 0."""
    if reference == 0.0 or not math.isfinite(reference) or not math.isfinite(value):
        return None
    return 100.0 * (value - reference) / abs(reference)


def _given_thresholds(threshold: ComfortThreshold) -> dict[str, float | None]:
    if threshold is None:
        return dict.fromkeys(MOTION_NAMES)
    if isinstance(threshold, Mapping):
        unknown = set(threshold) - set(MOTION_NAMES)
        if unknown:
            raise MetricsError(f"comfort threshold for unknown metric(s) {sorted(unknown)}")
        return {name: threshold.get(name) for name in MOTION_NAMES}
    return dict.fromkeys(MOTION_NAMES, float(threshold))


def evaluate_records(
    records: Iterable[RunRecord],
    comfort_threshold: ComfortThreshold = None,
    config: MetricsConfig | None = None,
    sources: Iterable[str] | None = None,
) -> Evaluation:
    """Compute series and summaries of every record and pick the comfort thresholds.

    Args:
        records: the runs (in-process or from bags). A run is flagged partial when it
            was cut short (``RunRecord.cut_short``: ``partial``, or a bag that was not
            closed); its ``warnings`` are carried into the JSON. A run whose health is
            flagged (held frames, skipped messages: :mod:`multicam_metrics.health`) is
            marked in its row too (``flags``), never silently averaged in.
        comfort_threshold: number(s) overriding the q3d-derived thresholds.
        sources: where each record came from (e.g. its bag path), for the JSON.

    Raises:
        MetricsError: on a malformed record or threshold, or no records at all.
    """
    records = list(records)
    if not records:
        raise MetricsError("nothing to evaluate: no runs given")
    sources = [str(s) for s in sources] if sources is not None else [""] * len(records)
    if len(sources) != len(records):
        raise MetricsError(f"{len(sources)} sources for {len(records)} runs")
    config = config or MetricsConfig()
    all_series = [run_series(record, config) for record in records]
    algorithms = [record.algorithm for record in records]

    thresholds: dict[str, tuple[float, str] | None] = {}
    q3d_means = [
        motion_means(s)
        for s, a in zip(all_series, algorithms, strict=True)
        if a == THRESHOLD_ALGORITHM
    ]
    for name, given in _given_thresholds(comfort_threshold).items():
        if given is not None:
            thresholds[name] = (float(given), "given")
        elif q3d_means:
            thresholds[name] = (float(np.mean([m[name]["all"] for m in q3d_means])), "q3d mean")
        else:
            thresholds[name] = None  # each run's own mean
    applied = {name: value[0] for name, value in thresholds.items() if value is not None}

    runs = []
    labels: set[str] = set()
    for record, series, algorithm, source in zip(
        records, all_series, algorithms, sources, strict=True
    ):
        summary = summarise_series(series, applied)
        for name, value in thresholds.items():
            if value is not None:
                summary["comfort"][name]["threshold_source"] = value[1]
        seed = int(record.seed)
        label = f"{algorithm}/{seed}"
        while label in labels:
            label += "'"
        labels.add(label)
        runs.append(
            RunResult(
                label=label,
                source=source,
                algorithm=algorithm,
                seed=seed,
                record=record,
                series=series,
                summary=summary,
                partial=record.cut_short,
                warnings=tuple(str(w) for w in record.warnings),
                health=summarise_health(record),
            )
        )
    return Evaluation(runs=runs, thresholds=thresholds)


def table_rows(evaluation: Evaluation) -> list[dict]:
    """One row per algorithm: mean values over its runs, difference against jerk, comfort."""
    means = {}
    for algorithm in evaluation.algorithms:
        flat = [flat_values(run.summary) for run in evaluation.runs_of(algorithm)]
        means[algorithm] = {name: finite_mean(v[name] for v in flat) for name in TABLE_COLUMNS}
    reference = evaluation.reference
    rows = []
    for algorithm in evaluation.algorithms:
        runs = evaluation.runs_of(algorithm)
        difference = None
        if reference is not None:
            difference = {
                name: percent_difference(means[algorithm][name], means[reference][name])
                for name in TABLE_COLUMNS
            }
        comfort_row = {}
        for metric in MOTION_NAMES:
            parts = [run.summary["comfort"][metric] for run in runs]
            comfort_row[metric] = {
                "threshold": float(np.mean([p["threshold"] for p in parts])),
                "threshold_source": parts[0]["threshold_source"],
                "fraction_under_threshold": float(
                    np.mean([p["fraction_under_threshold"] for p in parts])
                ),
                "preferred_view_switches": float(
                    np.mean([p["preferred_view_switches"] for p in parts])
                ),
            }
        rows.append(
            {
                "algorithm": algorithm,
                "symbol": PAPER_SYMBOLS.get(algorithm, algorithm),
                "runs": len(runs),
                "seeds": [run.seed for run in runs],
                "partial": any(run.partial for run in runs),
                "flags": sorted({flag for run in runs for flag in run.health.get("flags", [])}),
                "values": means[algorithm],
                "difference_vs_reference_percent": difference,
                "comfort": comfort_row,
            }
        )
    return rows


def _format_difference(name: str, difference: float | None) -> str:
    if difference is None:
        return "n/a"
    if difference == 0.0:
        return "0%"
    arrow = "↑" if difference > 0 else "↓"
    better = (difference > 0) == (name in HIGHER_IS_BETTER) and name not in NEUTRAL_COLUMNS
    return f"{abs(difference):.2f}% {arrow}{' (better)' if better else ''}"


def reading_guide(reference: str | None) -> str:
    """The sentence under a Table I heading: which way is better, what the grey rows are."""
    return (
        "M_V, M_R, M_T-R, M_A-R, path efficiency: higher is better; M_J, M_S, reversals/s: "
        "lower is better ('–': no camera moved with purpose). "
    ) + (
        f"The row under each algorithm is its percentage difference against {reference} "
        "(the paper's grey rows); '(better)' marks where the algorithm beats it."
        if reference
        else "No jerk run among the inputs: no difference rows."
    )


def csv_value(value: float | None) -> str:
    """A CSV cell: the value's ``repr`` (it reads back exactly), empty for ``None``."""
    return "" if value is None else repr(value)


@dataclass(frozen=True)
class MeanTable:
    """Table I of one evaluation: each cell the mean over an algorithm's runs.

    The one Table I writer (:func:`markdown_table`, :func:`write_tables`) lays out the
    metric table, its difference rows, the comfort table and the three files; it asks its
    table for what differs between this table and Table I over seeds
    (:class:`multicam_metrics.reports.over_seeds.IntervalTable`): the rows, headings and cells.
    """

    count_title = "runs"

    def rows(self, evaluation: Evaluation) -> list[dict]:
        """The table's rows (:func:`table_rows`)."""
        return table_rows(evaluation)

    def heading(self, reference: str | None) -> str:
        against = f" and difference against {reference}" if reference else ""
        return "# Mean metric scores" + against

    def introduction(self, rows: list[dict], reference: str | None) -> str:
        return reading_guide(reference)

    def count(self, row: dict) -> str:
        return str(row["runs"])

    def cell(self, row: dict, name: str) -> str:
        value = row["values"][name]
        return f"{value:.3f}" if math.isfinite(value) else "–"

    def comfort_heading(self) -> str:
        return "# Comfort (Fig. 5, quantified)"

    def comfort_cells(self, row: dict, metric: str) -> list[str]:
        """Threshold, fraction under it and preferred-view switches of ``metric``."""
        part = row["comfort"][metric]
        return [
            f"{part['threshold']:.3f}",
            f"{part['fraction_under_threshold']:.3f}",
            f"{part['preferred_view_switches']:.1f}",
        ]

    def csv_columns(self, name: str) -> list[str]:
        """The CSV columns of metric ``name``."""
        return [name]

    def csv_cells(self, row: dict, name: str) -> list[str]:
        """A mean row's CSV cells of metric ``name`` (values as ``repr``: they read back)."""
        value = row["values"][name]
        return [repr(value) if math.isfinite(value) else ""]

    def document_fields(self) -> dict:
        """Fields that ``table.json`` holds before :func:`table_document`'s."""
        return {}


def _metric_lines(rows: list[dict], reference: str | None, table: MeanTable) -> list[str]:
    """Table I's Markdown rows: one per algorithm, each followed by its difference row
    against ``reference`` when there is one."""
    header = ["algorithm", table.count_title, *(COLUMN_TITLES[name] for name in TABLE_COLUMNS)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        name = f"{row['algorithm']} ({row['symbol']})" + (" PARTIAL" if row["partial"] else "")
        name += "".join(f" {flag.upper()}" for flag in row.get("flags", []))
        cells = [table.cell(row, n) for n in TABLE_COLUMNS]
        lines.append("| " + " | ".join([name, table.count(row), *cells]) + " |")
        difference = row["difference_vs_reference_percent"]
        if difference is not None:
            cells = [_format_difference(n, difference[n]) for n in TABLE_COLUMNS]
            lines.append("| " + " | ".join([f"vs {reference}", "", *cells]) + " |")
    return lines


def _markdown(evaluation: Evaluation, rows: list[dict], table: MeanTable) -> str:
    reference = evaluation.reference
    lines = [
        table.heading(reference),
        "",
        table.introduction(rows, reference),
        "",
        *_metric_lines(rows, reference, table),
        "",
        table.comfort_heading(),
        "",
        "Threshold: " + _threshold_text(evaluation) + ". Fraction = frames with at least one "
        "camera under the threshold; switches = changes of the preferred (smoothest) view.",
        "",
        "| algorithm | "
        + " | ".join(
            f"{metric} {what}"
            for metric in MOTION_NAMES
            for what in ("threshold", "fraction under", "switches")
        )
        + " |",
        "|" + "---|" * (1 + 3 * len(MOTION_NAMES)),
    ]
    for row in rows:
        cells = [row["algorithm"]]
        for metric in MOTION_NAMES:
            cells += table.comfort_cells(row, metric)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_table(evaluation: Evaluation, table: MeanTable | None = None) -> str:
    """Table I (plus a comfort table) as Markdown; ``table`` picks the variant (means)."""
    table = table or MeanTable()
    return _markdown(evaluation, table.rows(evaluation), table)


def _threshold_text(evaluation: Evaluation) -> str:
    parts = []
    for metric in MOTION_NAMES:
        chosen = evaluation.thresholds.get(metric)
        parts.append(
            f"{metric} = each run's own mean (no q3d run, none given)"
            if chosen is None
            else f"{metric} = {chosen[0]:.3f} ({chosen[1]})"
        )
    return "; ".join(parts)


def csv_header(table: MeanTable | None = None) -> list[str]:
    """``algorithm, row, runs``, then each metric's columns (``table.csv_columns``)."""
    table = table or MeanTable()
    return ["algorithm", "row", "runs", *(c for n in TABLE_COLUMNS for c in table.csv_columns(n))]


def write_tables(
    evaluation: Evaluation, out_dir: str | Path, table: MeanTable | None = None
) -> list[Path]:
    """Write ``table.md``, ``table.csv`` and ``table.json`` into ``out_dir``.

    Args:
        table: the variant (default :class:`MeanTable`; over seeds,
            :class:`multicam_metrics.reports.over_seeds.IntervalTable`).

    Returns:
        The paths written.

    Raises:
        OSError: when ``out_dir`` cannot be created or written.
        StatisticsError: (over seeds) a metric is not finite in some run.
    """
    table = table or MeanTable()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = table.rows(evaluation)
    markdown_path = out_dir / "table.md"
    markdown_path.write_text(_markdown(evaluation, rows, table), encoding="utf-8")

    csv_path = out_dir / "table.csv"
    with csv_path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(csv_header(table))
        for row in rows:
            cells = [c for n in TABLE_COLUMNS for c in table.csv_cells(row, n)]
            writer.writerow([row["algorithm"], "mean", row["runs"], *cells])
            difference = row["difference_vs_reference_percent"]
            if difference is not None:
                cells = []
                for name in TABLE_COLUMNS:
                    blanks = [""] * (len(table.csv_columns(name)) - 1)
                    cells += [csv_value(difference[name]), *blanks]
                label = f"difference_vs_{evaluation.reference}_percent"
                writer.writerow([row["algorithm"], label, "", *cells])

    json_path = out_dir / "table.json"
    document = {**table.document_fields(), **table_document(evaluation, rows)}
    json_path.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    return [markdown_path, csv_path, json_path]


def per_frame_path(out_dir: str | Path, run: RunResult) -> Path:
    """``out_dir/per_frame/<algorithm>_<seed>.csv`` of one run (label with ``/`` -> ``_``)."""
    return Path(out_dir) / "per_frame" / f"{run.label.replace('/', '_')}.csv"


def write_per_frame(evaluation: Evaluation, out_dir: str | Path) -> list[Path]:
    """Write every run's per-frame metrics: ``frame`` and :data:`METRIC_NAMES` columns,
    one row a frame, values as ``repr`` (they read back exactly).

    Returns:
        The paths written (see :func:`per_frame_path`).

    Raises:
        OSError: when the files cannot be written.
    """
    written = []
    for run in evaluation.runs:
        path = per_frame_path(out_dir, run)
        path.parent.mkdir(parents=True, exist_ok=True)
        values = run.series.per_frame()
        with path.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle)
            writer.writerow(["frame", *METRIC_NAMES])
            for frame in range(len(values[METRIC_NAMES[0]])):
                writer.writerow([frame, *(repr(float(values[n][frame])) for n in METRIC_NAMES)])
        written.append(path)
    return written


def table_document(evaluation: Evaluation, rows: list[dict]) -> dict:
    """The ``table.json`` document: the rows, comfort thresholds, every run's summary.

    Args:
        rows: the table's rows (:func:`table_rows`, or over seeds
            :func:`multicam_metrics.reports.over_seeds.comparison_rows`).
    """
    return {
        "reference": evaluation.reference,
        "columns": list(TABLE_COLUMNS),
        "comfort_threshold": {
            metric: None if chosen is None else {"value": chosen[0], "source": chosen[1]}
            for metric, chosen in evaluation.thresholds.items()
        },
        "rows": rows,
        "runs": [
            {
                "label": run.label,
                "source": run.source,
                "algorithm": run.algorithm,
                "seed": run.seed,
                "partial": run.partial,
                "warnings": list(run.warnings),
                "health": run.health,
                "summary": run.summary,
            }
            for run in evaluation.runs
        ],
    }
