"""``multicam sweep``: the smoothness trade-off, M_R against M_J over kappa_m.

Each checkpoint is one trained model of the sweep: a ``c3`` checkpoint is the "no
penalty" end, a ``jerk`` checkpoint sits at the kappa_m it was trained with (read from the
checkpoint's scene config, ``motion_penalty_scale``; a smaller kappa_m penalises harder).
Every model runs in-process on every seed (the lockstep graph gives the same numbers, see
docs/ros_graph.md) into ``DIR/runs/<label>-seed<seed>.json`` (the run summary), then

- ``DIR/sweep.json``: ``{"points": [{"model", "kappa_m", "n_seeds", "M_R", "M_J",
  "path_mm", ...}]}``, per model its checkpoint, and M_R, M_J (all cameras) and the path
  per camera (mm per episode) with mean and 95% Student-t interval over the seeds;
- ``DIR/sweep.md``: the same as a table;
- ``DIR/kappa_m.png``: M_R against M_J with confidence bars in both directions.

Resuming: a run whose summary is there for the same checkpoint file (SHA-256), seed and
frames is not run again, so an interrupted sweep (Ctrl-C / SIGTERM, exit 130) continues
where it stopped and models can be added later. A failed run is reported and the others
go on; the sweep then exits 2 without a table, and the same command runs the failed ones
again. Each (model, seed) is one task (:func:`~multicam_bringup.studies.episodes.run_model`);
``--ray ADDRESS`` runs each as one Ray task (docs/scaling.md); the checkpoints must be at
the same path on every worker.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from multicam_bringup.commands.common import add_seeds_argument
from multicam_bringup.errors import MulticamBringupError
from multicam_bringup.studies.episodes import SweepModel, run_model
from multicam_bringup.studies.executor import (
    CPUS_PER_EPISODE,
    TASK_LOGS,
    StudyFailedError,
    Task,
    finished,
)
from multicam_bringup.studies.ray_executor import add_ray_argument, executor_for
from multicam_common.files import sha256_file, write_json

SWEEP_ALGORITHMS = ("c3", "jerk")


class SweepCommandError(MulticamBringupError, RuntimeError):
    """The sweep cannot run (the message names the checkpoint or option)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sweep`` sub-command."""
    parser = subparsers.add_parser(
        "sweep",
        help="M_R against M_J over jerk models trained with different kappa_m (and c3)",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument(
        "checkpoints",
        nargs="+",
        type=Path,
        metavar="CHECKPOINT",
        help="c3 / jerk checkpoints (.pt), one per kappa_m",
    )
    add_seeds_argument(parser)
    parser.add_argument(
        "--frames", type=int, default=1000, help="frames per run (default: %(default)s)"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_ray_argument(parser)
    parser.set_defaults(func=run)


def load_models(paths: list[Path]) -> list[SweepModel]:
    """Read every checkpoint and find its kappa_m.

    Raises:
        SweepCommandError: a file is not a checkpoint, is neither c3 nor jerk, or two
            checkpoints stand for the same kappa_m.
    """
    from multicam_policy.checkpoint import CheckpointError, load_checkpoint
    from multicam_sim.config import ConfigError, SceneConfig

    models: list[SweepModel] = []
    for path in paths:
        try:
            checkpoint = load_checkpoint(path)
        except CheckpointError as error:
            raise SweepCommandError(str(error)) from None
        if checkpoint.algorithm not in SWEEP_ALGORITHMS:
            raise SweepCommandError(
                f"{path}: a {checkpoint.algorithm} checkpoint; the sweep takes "
                f"{' and '.join(SWEEP_ALGORITHMS)} checkpoints"
            )
        try:
            scene = SceneConfig.from_dict(checkpoint.scene_config or {})
        except ConfigError as error:
            raise SweepCommandError(f"{path}: {error}") from None
        kappa_m = scene.motion_penalty_scale if checkpoint.algorithm == "jerk" else None
        models.append(SweepModel(path, checkpoint.algorithm, kappa_m, sha256_file(path), scene))
    labels = [model.label for model in models]
    for label in dict.fromkeys(labels):
        if labels.count(label) > 1:
            same = ", ".join(str(m.checkpoint) for m in models if m.label == label)
            raise SweepCommandError(f"two checkpoints for the same model {label}: {same}")
    return models


def _finished(path: Path, model: SweepModel, seed: int, frames: int) -> dict | None:
    """The stored summary of a finished run, or None when it must be (re)run."""
    try:
        document = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if (
        document.get("checkpoint_sha256") == model.sha256
        and document.get("seed") == seed
        and document.get("frames") == frames
        and "visual" in document
        and "motion" in document
    ):
        return document
    return None


def sweep_table(points: list) -> str:
    """The sweep as a markdown table (one row per model)."""

    def cell(value) -> str:
        text = f"{value.mean:.3f}" if value.mean < 10 else f"{value.mean:.1f}"
        if value.has_interval:
            width = f"{value.half_width:.3f}" if value.mean < 10 else f"{value.half_width:.1f}"
            text += f" ± {width}"
        return text

    lines = [
        "| model | kappa_m | seeds | M_R (95% CI) | M_J all (95% CI) | path mm per camera |",
        "|---|---|---|---|---|---|",
    ]
    for point in points:
        kappa = "none" if point.kappa_m is None else f"{point.kappa_m:g}"
        path = "n/a" if point.path_mm is None else f"{point.path_mm.mean:.0f}"
        lines.append(
            f"| {point.label} | {kappa} | {point.jerk.n} | {cell(point.reconstructability)} "
            f"| {cell(point.jerk)} | {path} |"
        )
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    """The ``sweep`` command; returns the exit code.

    Raises:
        SweepCommandError, RayUnavailableError, RayConnectError, StudyFailedError,
            SweepError: what stops the sweep (the finished runs' summaries are kept).
    """
    from multicam_common.signals import sigterm_as_interrupt
    from multicam_metrics.reports.tradeoff import plot_sweep, sweep_points

    seeds = list(dict.fromkeys(args.seeds))
    out_dir: Path = args.out
    models = load_models(args.checkpoints)
    for model in models:
        if not 1 <= args.frames <= model.scene.frames:
            raise SweepCommandError(
                f"--frames must be in [1, {model.scene.frames}], got {args.frames}"
            )
    executor = executor_for(args.ray, args.quiet)
    runs_dir = out_dir / "runs"
    summaries: dict[float | None, list[dict]] = {model.kappa_m: [] for model in models}
    tasks, planned = [], {}  # planned: task name -> (model, its summary file)
    for model in models:
        for seed in seeds:
            name = f"{model.label}-seed{seed}"
            path = runs_dir / f"{name}.json"
            done = _finished(path, model, seed, args.frames)
            if done is not None:
                summaries[model.kappa_m].append(done)
                continue
            planned[name] = model, path
            log = out_dir / TASK_LOGS / f"{name}.log"
            tasks.append(Task(name, run_model, (model, seed, args.frames), CPUS_PER_EPISODE, log))
    total = len(models) * len(seeds)
    failed: dict[str, str] = {}
    with sigterm_as_interrupt(), executor:
        outcomes = executor.map(tasks, "sweep", total - len(tasks))
        for outcome in finished(outcomes, failed):
            model, path = planned[outcome.task.name]
            write_json(path, outcome.value)
            summaries[model.kappa_m].append(outcome.value)
    if failed:
        raise StudyFailedError(failed, total, "runs")
    points = sweep_points(summaries)
    figure = plot_sweep(summaries, out_dir / "kappa_m.png")
    by_kappa = {model.kappa_m: model for model in models}
    document = {
        "seeds": seeds,
        "frames": args.frames,
        "points": [
            {
                "model": by_kappa[point.kappa_m].label,
                "label": point.label,
                "kappa_m": point.kappa_m,
                "n_seeds": point.jerk.n,
                "algorithm": by_kappa[point.kappa_m].algorithm,
                "checkpoint": str(by_kappa[point.kappa_m].checkpoint),
                "checkpoint_sha256": by_kappa[point.kappa_m].sha256,
                "M_R": point.reconstructability.to_dict(),
                "M_J": point.jerk.to_dict(),
                "path_mm": None if point.path_mm is None else point.path_mm.to_dict(),
            }
            for point in points
        ],
    }
    write_json(out_dir / "sweep.json", document)
    table = sweep_table(points)
    (out_dir / "sweep.md").write_text(
        f"# kappa_m sweep: seeds {', '.join(map(str, seeds))}, {args.frames} frames\n\n{table}"
    )
    print(table, end="")
    print(f"wrote {out_dir / 'sweep.json'}, {out_dir / 'sweep.md'}, {figure}")
    return 0
