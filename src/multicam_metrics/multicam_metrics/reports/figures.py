"""The paper's figures from an :class:`~multicam_metrics.reports.table.Evaluation` (PNG, headless).

Matplotlib is used through ``Figure`` + the Agg canvas only (no pyplot, no global backend
switch), so it runs on a machine without a display and leaves a caller's pyplot alone.

=========  ==================================================================
Fig. 1     camera x / y wall trajectories over time (tool tip dashed)
Fig. 4     histograms of M_V, M_R, M_T-R, M_A-R, M_J, M_S with their means
Fig. 5     per-camera instantaneous M_J and M_S, camera mean, comfort threshold,
           top bands: cameras under the threshold; bottom band: preferred view
Fig. 6     chosen actions over time (6 axes x T, -1 / 0 / +1 mm)
Fig. 7     extrinsic reward r_e over time
Fig. 8     M_R against M_J (all cameras), coloured by time, sized by M_S
overview   one picture of a few runs side by side: each run's camera paths on the wall,
           M_V and M_R over time, and the motion quality (path, reversals/s, M_J) per
           camera (``multicam run --beside``, ``make run``)
=========  ==================================================================
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure

from multicam_common.names import REWARD_TOTAL_COLUMN
from multicam_metrics.comfort import comfortable, preferred_view
from multicam_metrics.reports.table import Evaluation, RunResult

CAMERA_COLOURS = ("#08306b", "#2171b5", "#6baed6")  # three shades of blue, as the paper
ACTION_AXES = ("dx1", "dy1", "dx2", "dy2", "dx3", "dy3")


def _new_figure(columns: int, rows: int, width: float = 3.2, height: float = 2.4) -> Figure:
    figure = Figure(figsize=(max(4.0, width * columns), height * rows), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    return path


def _dt_s(run: RunResult) -> float:
    return float(run.record.dt_s)


def _time_s(run: RunResult) -> np.ndarray:
    return np.arange(run.series.frames) * _dt_s(run)


def _no_data(axes, what: str) -> None:
    axes.text(0.5, 0.5, f"no {what} recorded", ha="center", va="center", transform=axes.transAxes)


def trajectories(evaluation: Evaluation, path: Path) -> Path:
    """Fig. 1: each camera's wall x and y over time, one column per run."""
    runs = evaluation.runs
    figure = _new_figure(len(runs), 2)
    grid = figure.subplots(2, len(runs), squeeze=False, sharex="col")
    for column, run in enumerate(runs):
        time_s = _time_s(run)
        wall_mm = np.asarray(run.record.camera_wall_mm, dtype=float)
        tool_tip_mm = np.asarray(run.record.tool_tip_mm, dtype=float)
        for row, axis_name in enumerate("xy"):
            axes = grid[row, column]
            for camera in range(wall_mm.shape[1]):
                axes.plot(
                    time_s,
                    wall_mm[:, camera, row],
                    color=CAMERA_COLOURS[camera],
                    label=f"camera {camera + 1}",
                )
            axes.plot(time_s, tool_tip_mm[:, row], "--", color="0.5", lw=0.8, label="tool tip")
            axes.set_ylabel(f"{axis_name} [mm]")
            if row == 0:
                axes.set_title(run.label, fontsize=9)
        grid[1, column].set_xlabel("time [s]")
    grid[0, 0].legend(fontsize=7)
    figure.suptitle("Fig. 1: camera trajectories")
    return _save(figure, path)


def overview(evaluation: Evaluation, path: Path) -> Path:
    """The runs side by side: where each camera went, what the cameras saw, how they moved.

    Top row, one panel a run: the cameras' paths on the wall (x, y in mm; a dot where they
    start, a cross where they end). Middle row: M_R and M_V over time, every run in one
    panel each. Bottom row: per camera and run, the path (mm), the reversals per second
    and M_J (the run means), as bars.
    """
    runs = evaluation.runs
    columns = max(len(runs), 3)
    figure = _new_figure(columns, 3, width=3.6, height=3.0)
    grid = figure.subplots(3, columns, squeeze=False)
    for column in range(columns):
        axes = grid[0, column]
        if column >= len(runs):
            axes.set_axis_off()
            continue
        run = runs[column]
        wall_mm = np.asarray(run.record.camera_wall_mm, dtype=float)
        for camera in range(wall_mm.shape[1]):
            colour = CAMERA_COLOURS[camera]
            axes.plot(
                wall_mm[:, camera, 0],
                wall_mm[:, camera, 1],
                color=colour,
                lw=1.0,
                label=f"camera {camera + 1}",
            )
            axes.plot(*wall_mm[0, camera], "o", color=colour, ms=4)
            axes.plot(*wall_mm[-1, camera], "x", color=colour, ms=6)
        visual = run.summary["visual"]
        axes.set_title(f"{run.label}: M_V {visual['M_V']:.3f}, M_R {visual['M_R']:.3f}", fontsize=9)
        axes.set_xlabel("x [mm]")
        axes.set_ylabel("y [mm]")
        axes.set_aspect("equal", adjustable="datalim")
    grid[0, 0].legend(fontsize=7)
    for column, (name, title) in enumerate((("M_R", "M_R over time"), ("M_V", "M_V over time"))):
        axes = grid[1, column]
        for run in runs:
            axes.plot(_time_s(run), run.series.visual[name], lw=0.9, label=run.label)
        axes.set_title(title, fontsize=9)
        axes.set_xlabel("time [s]")
        axes.legend(fontsize=7)
    for column in range(2, columns):
        grid[1, column].set_axis_off()
    bars = (
        ("path_mm", "path per camera [mm]"),
        ("reversals_per_s", "reversals per second"),
        ("M_J", "M_J (mean)"),
    )
    width = 0.8 / max(len(runs), 1)
    cameras = np.arange(3)
    for column, (name, title) in enumerate(bars):
        axes = grid[2, column]
        for index, run in enumerate(runs):
            values = [run.summary["motion"][name][f"camera{c + 1}"] for c in cameras]
            axes.bar(cameras + index * width, values, width, label=run.label)
        axes.set_xticks(cameras + width * (len(runs) - 1) / 2, [f"camera {c + 1}" for c in cameras])
        axes.set_title(title, fontsize=9)
        axes.legend(fontsize=7)
    for column in range(3, columns):
        grid[2, column].set_axis_off()
    figure.suptitle("Where the cameras went, what they saw, how they moved")
    return _save(figure, path)


HISTOGRAM_METRICS = (
    ("M_V", "M_V"),
    ("M_R", "M_R"),
    ("M_TR", "M_T-R"),
    ("M_AR", "M_A-R"),
    ("M_J_all", "M_J (all cameras)"),
    ("M_S_all", "M_S (all cameras)"),
)


def histograms(evaluation: Evaluation, path: Path) -> Path:
    """Fig. 4: histograms of the six metrics per run, means in the legend."""
    figure = _new_figure(3, 2, width=4.0, height=3.0)
    grid = figure.subplots(2, 3, squeeze=False)
    per_frame = [run.series.per_frame() for run in evaluation.runs]
    for axes, (name, title) in zip(grid.flat, HISTOGRAM_METRICS, strict=True):
        values = [series[name] for series in per_frame]
        low = min(float(v.min()) for v in values)
        high = max(float(v.max()) for v in values)
        bins = np.linspace(low, high if high > low else low + 1.0, 31)
        for run, value in zip(evaluation.runs, values, strict=True):
            axes.hist(value, bins=bins, histtype="step", label=f"{run.label}: {value.mean():.3f}")
        axes.set_title(title)
        axes.legend(fontsize=6, title="mean", title_fontsize=6)
    figure.suptitle("Fig. 4: metric histograms")
    return _save(figure, path)


def smoothness(evaluation: Evaluation, path: Path) -> Path:
    """Fig. 5: instantaneous M_J (top) and M_S (bottom) per camera with comfort bands."""
    runs = evaluation.runs
    figure = _new_figure(len(runs), 2, width=3.6, height=3.0)
    grid = figure.subplots(2, len(runs), squeeze=False, sharex="col")
    for column, run in enumerate(runs):
        time_s = _time_s(run)
        for row, metric in enumerate(("M_J", "M_S")):
            axes = grid[row, column]
            scores = run.series.motion(metric)
            threshold = evaluation.threshold_of(run, metric)
            top = max(float(scores.max()), threshold) * 1.05 or 1.0
            band = 0.06 * top
            for camera in range(scores.shape[1]):
                colour = CAMERA_COLOURS[camera]
                axes.plot(
                    time_s, scores[:, camera], color=colour, lw=0.7, label=f"camera {camera + 1}"
                )
            axes.plot(time_s, scores.mean(axis=1), ":", color="black", lw=0.9, label="mean")
            axes.axhline(threshold, ls=":", color="tab:blue", label="comfort threshold")
            under = comfortable(scores, threshold)
            preferred = preferred_view(scores)
            for camera in range(scores.shape[1]):
                lower = top + camera * band
                style = {"color": CAMERA_COLOURS[camera], "step": "mid", "lw": 0}
                axes.fill_between(time_s, lower, lower + band, where=under[:, camera], **style)
                axes.fill_between(time_s, -2 * band, -band, where=preferred == camera, **style)
            axes.set_ylim(-2 * band, top + 3 * band)
            axes.set_ylabel(metric)
            if row == 0:
                axes.set_title(run.label, fontsize=9)
        grid[1, column].set_xlabel("time [s]")
    grid[0, 0].legend(fontsize=6, loc="center right")
    figure.suptitle(
        "Fig. 5: smoothness per camera\n(top bands: under threshold; bottom: preferred view)",
        fontsize=10,
    )
    return _save(figure, path)


def actions(evaluation: Evaluation, path: Path) -> Path:
    """Fig. 6: the chosen action of every frame, one row per camera axis."""
    runs = evaluation.runs
    figure = _new_figure(1, len(runs), width=10.0, height=1.6)
    grid = figure.subplots(len(runs), 1, squeeze=False)
    colour_map = ListedColormap(["#c6dbef", "#ffffff", "#08519c"])
    image = None
    for row, run in enumerate(runs):
        axes = grid[row, 0]
        chosen = np.asarray(run.record.actions, dtype=float)
        image = axes.imshow(
            chosen.T,
            aspect="auto",
            cmap=colour_map,
            vmin=-1.5,
            vmax=1.5,
            interpolation="nearest",
            extent=(0.0, chosen.shape[0] * _dt_s(run), len(ACTION_AXES) - 0.5, -0.5),
        )
        axes.set_yticks(range(len(ACTION_AXES)), ACTION_AXES, fontsize=6)
        axes.set_title(run.label, fontsize=8, loc="left")
    grid[-1, 0].set_xlabel("time [s]")
    if image is not None:
        figure.colorbar(image, ax=grid[:, 0].tolist(), ticks=[-1, 0, 1], label="mm")
    figure.suptitle("Fig. 6: chosen actions")
    return _save(figure, path)


def rewards(evaluation: Evaluation, path: Path) -> Path:
    """Fig. 7: the extrinsic reward r_e (the sim's total) of every run over time."""
    figure = _new_figure(1, 1, width=9.0, height=3.5)
    axes = figure.subplots()
    plotted = 0
    for run in evaluation.runs:
        total = np.asarray(run.record.reward)[:, REWARD_TOTAL_COLUMN]
        if not np.isfinite(total).any():  # a bag without the reward topic
            continue
        axes.plot(_time_s(run), total, lw=0.8, label=run.label)
        plotted += 1
    if plotted:
        axes.legend(fontsize=7)
    else:
        _no_data(axes, "reward")
    axes.set_xlabel("time [s]")
    axes.set_ylabel("r_e")
    figure.suptitle("Fig. 7: extrinsic reward")
    return _save(figure, path)


def reconstructability_vs_jerk(evaluation: Evaluation, path: Path) -> Path:
    """Fig. 8: M_R against M_J (all cameras), colour = time, size = M_S, with marginals."""
    runs = evaluation.runs
    figure = _new_figure(len(runs), 1, width=3.6, height=3.6)
    grid = figure.subplots(1, len(runs), squeeze=False)
    scatter = None
    for column, run in enumerate(runs):
        axes = grid[0, column]
        per_frame = run.series.per_frame()
        start = run.series.first_full_frame["M_J"]
        jerk = per_frame["M_J_all"][start:]
        reconstructability = per_frame["M_R"][start:]
        arc = per_frame["M_S_all"][start:]
        sizes = 4.0 + 30.0 * arc / arc.max() if arc.max() > 0 else np.full(arc.shape, 4.0)
        time_s = _time_s(run)[start:]
        scatter = axes.scatter(
            jerk, reconstructability, c=time_s, s=sizes, cmap="viridis", alpha=0.6, lw=0
        )
        marginals = (
            ("vertical", jerk, [0.0, 1.02, 1.0, 0.18]),
            ("horizontal", reconstructability, [1.02, 0.0, 0.18, 1.0]),
        )
        for orientation, values, inset in marginals:
            marginal = axes.inset_axes(inset)
            marginal.hist(values, bins=30, orientation=orientation, color="0.6")
            marginal.set_axis_off()
        axes.set_xlabel("M_J (all cameras)")
        axes.set_ylabel("M_R")
        axes.set_title(run.label, fontsize=9, pad=40)
    if scatter is not None:
        figure.colorbar(scatter, ax=grid[0, :].tolist(), label="time [s]")
    figure.suptitle("Fig. 8: reconstructability vs jerk (size: M_S)")
    return _save(figure, path)


FIGURES: dict[str, Callable[[Evaluation, Path], Path]] = {
    "fig1_trajectories.png": trajectories,
    "fig4_histograms.png": histograms,
    "fig5_smoothness.png": smoothness,
    "fig6_actions.png": actions,
    "fig7_reward.png": rewards,
    "fig8_reconstructability_vs_jerk.png": reconstructability_vs_jerk,
}


def write_figures(evaluation: Evaluation, out_dir: str | Path) -> list[Path]:
    """Write every figure of :data:`FIGURES` into ``out_dir``, here; returns the paths."""
    out_dir = Path(out_dir)
    return [draw(evaluation, out_dir / name) for name, draw in FIGURES.items()]


def write_figure_sets(
    sets: Sequence[tuple[Evaluation, str | Path]], workers: int | None = None, quiet: bool = False
) -> list[Path]:
    """Every figure of :data:`FIGURES` for each ``(evaluation, folder)`` of ``sets``, each
    figure a task of a pool of ``workers`` processes (default: the CPUs this process may
    use; 1: drawn here, one after another), under a progress bar unless ``quiet``.

    Each figure is the file :func:`write_figures` writes. The workers get the runs without
    their per-point arrays (``n_views``, ``tool_weight``: ~38 MB a run, drawn by no figure).

    Returns:
        The paths, set by set and in :data:`FIGURES` order within a set.
    """
    from tqdm import tqdm

    jobs = []
    for evaluation, out_dir in sets:
        drawable = _without_points(evaluation)
        jobs += [(name, drawable, Path(out_dir) / name) for name in FIGURES]
    workers = min(len(jobs), workers or len(os.sched_getaffinity(0)))
    with tqdm(total=len(jobs), desc="figures", unit="figure", disable=quiet) as bar:
        if workers <= 1:
            paths = []
            for job in jobs:
                paths.append(_draw(*job))
                bar.update()
            return paths
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(_draw, *job) for job in jobs]
            for future in futures:
                future.add_done_callback(lambda _: bar.update())
            return [future.result() for future in futures]


def _draw(name: str, evaluation: Evaluation, path: Path) -> Path:
    """Figure ``name`` of ``evaluation`` into ``path`` (one task, here or in a worker)."""
    return FIGURES[name](evaluation, path)


def _without_points(evaluation: Evaluation) -> Evaluation:
    """``evaluation`` with every run's per-point arrays left out (no figure draws them)."""
    empty = np.empty((0,), dtype=np.float32)
    runs = [
        dataclasses.replace(
            run, record=dataclasses.replace(run.record, n_views=empty, tool_weight=empty)
        )
        for run in evaluation.runs
    ]
    return Evaluation(runs=runs, thresholds=evaluation.thresholds)
