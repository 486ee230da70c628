"""The smoothness trade-off: M_R against M_J over a sweep of the motion penalty kappa_m.

One point per trained model: the jerk algorithm trained with a given kappa_m (SPEC
section 3: gamma = sum_i ||jbar_i|| / (3 kappa_m), so a *smaller* kappa_m penalises
harder) and c3, which is the same learner with no penalty. Each point is the mean over
the seeds it was evaluated on, with 95% Student-t confidence bars in both directions
(:mod:`multicam_metrics.statistics`); with one seed a point has no bars. The points are
joined from no penalty to the strongest penalty, which traces the curve the paper's
single A_J point sits on.

Input is plain run summaries (the ``summary.json`` of ``multicam run`` / ``compare``),
grouped by kappa_m, so the plot needs no bag and no ROS. :func:`compare_summaries` takes
them from the ``table.json`` of one ``multicam compare`` per trained model.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from multicam_metrics.errors import MetricsError
from multicam_metrics.reports.figures import _new_figure, _save
from multicam_metrics.statistics import CONFIDENCE, MeanInterval, mean_interval

NO_PENALTY = None  # the kappa_m key of c3 (no motion penalty)


class SweepError(MetricsError):
    """The sweep's input is malformed (the message names the kappa_m and what is wrong)."""


@dataclass(frozen=True)
class SweepPoint:
    """One trained model of the sweep: its kappa_m and its M_R and M_J over seeds."""

    kappa_m: float | None
    reconstructability: MeanInterval
    jerk: MeanInterval
    path_mm: MeanInterval | None = None  # mean path per camera (mm per episode)

    @property
    def label(self) -> str:
        """``"no penalty (c3)"`` or ``"κ_m = 0.2"``."""
        return "no penalty (c3)" if self.kappa_m is None else f"κ_m = {self.kappa_m:g}"


def compare_summaries(compare_dir: str | Path, algorithm: str) -> list[dict]:
    """The run summaries of ``algorithm`` in a ``multicam compare`` output folder.

    Raises:
        SweepError: ``compare_dir/table.json`` is missing or unreadable, or holds no run
            of ``algorithm``.
    """
    path = Path(compare_dir) / "table.json"
    try:
        document = json.loads(path.read_text())
        summaries = [run["summary"] for run in document["runs"] if run["algorithm"] == algorithm]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as error:
        raise SweepError(f"{path}: not a compare table ({error})") from None
    if not summaries:
        raise SweepError(f"{path}: no {algorithm} runs")
    return summaries


def _metric(summary: Mapping, kappa_m: float | None, *keys: str) -> float:
    value: object = summary
    for key in keys:
        if not isinstance(value, Mapping) or key not in value:
            raise SweepError(f"kappa_m={kappa_m}: a summary has no {'.'.join(keys)}")
        value = value[key]
    return float(value)


def sweep_points(
    summaries: Mapping[float | None, Sequence[Mapping]], confidence: float = CONFIDENCE
) -> list[SweepPoint]:
    """One :class:`SweepPoint` per kappa_m, ordered from no penalty to the strongest.

    Args:
        summaries: kappa_m (``None`` = c3, no penalty) -> the run summaries of that model,
            one per evaluation seed (``visual.M_R``, ``motion.M_J.all`` and, where every
            summary has it, ``motion.path_mm.all`` are used).
        confidence: level of the confidence bars.

    Raises:
        SweepError: no models, a kappa_m that is not a positive finite number, a model
            with no summaries, or a summary without M_R or M_J.
    """
    if not summaries:
        raise SweepError("the sweep has no models")
    points = []
    for kappa_m, runs in summaries.items():
        if kappa_m is not None and not (
            isinstance(kappa_m, int | float) and math.isfinite(kappa_m) and kappa_m > 0
        ):
            raise SweepError(f"kappa_m must be a positive number or None (c3), got {kappa_m!r}")
        if not runs:
            raise SweepError(f"kappa_m={kappa_m}: no run summaries")
        reconstructability = [_metric(run, kappa_m, "visual", "M_R") for run in runs]
        jerk = [_metric(run, kappa_m, "motion", "M_J", "all") for run in runs]
        paths = None
        if all("path_mm" in run.get("motion", {}) for run in runs):
            paths = [_metric(run, kappa_m, "motion", "path_mm", "all") for run in runs]
        points.append(
            SweepPoint(
                kappa_m=None if kappa_m is None else float(kappa_m),
                reconstructability=mean_interval(reconstructability, confidence),
                jerk=mean_interval(jerk, confidence),
                path_mm=None if paths is None else mean_interval(paths, confidence),
            )
        )
    # No penalty first, then decreasing kappa_m = increasing penalty.
    return sorted(points, key=lambda p: (p.kappa_m is not None, -(p.kappa_m or 0.0)))


def plot_sweep(
    summaries: Mapping[float | None, Sequence[Mapping]],
    path: str | Path,
    confidence: float = CONFIDENCE,
) -> Path:
    """Draw M_R against M_J (all cameras), one labelled point per kappa_m, into ``path``.

    Args:
        summaries: as for :func:`sweep_points`.
        path: the PNG to write (folders are created).

    Returns:
        ``path``.

    Raises:
        SweepError: see :func:`sweep_points`.
    """
    points = sweep_points(summaries, confidence)
    figure = _new_figure(1, 1, width=7.5, height=4.5)
    axes = figure.subplots()
    axes.plot(
        [p.jerk.mean for p in points],
        [p.reconstructability.mean for p in points],
        "-",
        color="0.7",
        zorder=1,
    )
    xs = [p.jerk.mean for p in points]
    ys = [p.reconstructability.mean for p in points]
    x_span = (max(xs) - min(xs)) or 1.0
    y_span = (max(ys) - min(ys)) or 1.0
    slots: list[int] = []
    for index, point in enumerate(points):
        axes.errorbar(
            point.jerk.mean,
            point.reconstructability.mean,
            xerr=point.jerk.half_width,
            yerr=point.reconstructability.half_width,
            fmt="s" if point.kappa_m is None else "o",
            capsize=3,
            zorder=2,
        )
        # Labels of nearby points (a label is about half the width) take the first free
        # line below instead of overprinting each other.
        taken = {
            slots[other]
            for other in range(index)
            if abs(xs[other] - xs[index]) < 0.6 * x_span
            and abs(ys[other] - ys[index]) < 0.05 * y_span
        }
        below = next(slot for slot in range(len(points)) if slot not in taken)
        slots.append(below)
        moved = "" if point.path_mm is None else f", path {point.path_mm.mean:.0f} mm"
        axes.annotate(
            f"{point.label} (n = {point.jerk.n}{moved})",
            (point.jerk.mean, point.reconstructability.mean),
            textcoords="offset points",
            xytext=(8, 6 - 11 * below),
            fontsize=8,
        )
    axes.set_xlabel("M_J, all cameras (lower is smoother)")
    axes.set_ylabel("M_R (higher is better)")
    axes.set_title(
        f"Smoothness trade-off over kappa_m\nbars: {100 * confidence:g}% CI over seeds "
        "(none where n = 1)",
        fontsize=9,
    )
    return _save(figure, Path(path))
