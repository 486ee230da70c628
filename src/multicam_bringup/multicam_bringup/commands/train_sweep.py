"""``multicam train-sweep``: one training per grid point, each point's snapshots selected.

``--scene NAME=V1,V2,...`` (repeatable; the grid is every combination) or ``--grid
YAML`` (a mapping of scene parameter to its list of values) names the points, e.g.
``--scene motion_penalty_scale=20,5,2`` for the kappa_m sweep. Per point, in
``DIR/points/<label>/`` (``kappa<K>`` for motion_penalty_scale, ``NAME<V>`` otherwise):

1. ``multicam train ALGO`` with that point's scene and the sweep's shared flags (its own
   workers, snapshots, log and curve; a point whose checkpoint already has the frames
   asked for is not trained again, a shorter one is resumed);
2. a selection among the point's snapshots and final checkpoint, as ``multicam select``
   makes it (:func:`~multicam_bringup.studies.selection.select`), with the shipping rule
   of docs/training.md (``--rule``, default ``smooth`` for jerk, ``r_e`` otherwise),
   ranking into ``select.json``; the winner is copied to ``DIR/models/<label>.pt``, the
   models ``multicam sweep`` takes.

``DIR/train_sweep.json`` records the shared flags; a later train-sweep into the same DIR
must use the same ones (adding points and raising ``--frames`` are fine). Without
``--ray`` the trainings run one after the other; with it each is one Ray task declaring
``--workers`` CPUs (docs/scaling.md), and the selections' episodes are Ray tasks too. A
failed training is reported and the others go on; their points are selected, and the
command exits 2 (``models.json`` names the failed points under ``failed``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
import sys
from pathlib import Path

from multicam_bringup.commands.common import (
    SettingsMismatchError,
    add_learned_algorithm_argument,
    input_errors_named,
    parse_overrides,
    record_settings,
)
from multicam_bringup.errors import MulticamBringupError
from multicam_bringup.studies.executor import Executor, StudyFailedError, Task, finished
from multicam_bringup.studies.ray_executor import (
    add_ray_argument,
    executor_for,
)
from multicam_bringup.studies.selection import (
    SELECTION_SEEDS,
    Rule,
    add_rule_arguments,
    candidates,
    check_selection,
    report_selection,
    select,
)
from multicam_bringup.studies.training import train_point
from multicam_common.errors import EXIT_FAILED, EXIT_INTERRUPTED
from multicam_common.files import sha256_file, write_json

SETTINGS_FILE = "train_sweep.json"
EXIT_NONE_ELIGIBLE = EXIT_FAILED


class TrainSweepError(MulticamBringupError, RuntimeError):
    """The sweep cannot start (the message names the option, value or file)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train-sweep",
        help="train ALGO once per grid point (e.g. kappa_m), select each point's snapshots",
        description=__doc__.split("\n\n")[0],
    )
    add_learned_algorithm_argument(parser)
    parser.add_argument(
        "--scene",
        action="append",
        default=[],
        metavar="NAME=V1,V2,...",
        help="a scene parameter and its grid values, e.g. motion_penalty_scale=5,2; "
        "repeatable (every combination is a point)",
    )
    parser.add_argument(
        "--grid",
        type=Path,
        default=None,
        metavar="YAML",
        help="the grid as a YAML mapping NAME: [V1, V2, ...] (instead of --scene)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a training hyperparameter of every point (multicam train --set)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="worker processes of each training (default 2)",
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        metavar="F",
        help="training frames of each point (default: the algorithm's)",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="run seed (default 0)")
    parser.add_argument(
        "--init-from",
        default=None,
        metavar="CKPT",
        help="warm-start every point from this checkpoint",
    )
    parser.add_argument(
        "--snapshot-every",
        type=int,
        default=0,
        metavar="F",
        help="keep a snapshot every F frames: the selection's candidates",
    )
    add_rule_arguments(parser, default_rule=None)  # None: smooth for jerk, r_e otherwise
    parser.add_argument(
        "--select-seeds",
        nargs="+",
        type=int,
        default=list(SELECTION_SEEDS),
        metavar="SEED",
        help="selection sequences (default: %(default)s)",
    )
    parser.add_argument(
        "--select-frames",
        type=int,
        default=None,
        metavar="N",
        help="frames per selection episode (default: all 1000)",
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    add_ray_argument(parser)
    parser.set_defaults(func=run)


def parse_grid(pairs: list[str], grid_file: Path | None) -> list[dict]:
    """The grid points, each ``{name: value}``, in the order the values were given.

    ``NAME=V1,V2`` is read as the YAML list ``[V1, V2]`` (a list value goes in brackets,
    ``b=[0.5,0.25,0.25],[0.4,0.3,0.3]``); ``3e-4`` is a number.

    Raises:
        TrainSweepError: a malformed pair or file, an empty or repeated value list, or
            both --scene and --grid.
    """
    import yaml

    from multicam_sim.config import yaml_numbers

    if bool(pairs) == (grid_file is not None):
        raise TrainSweepError("give the grid as --scene NAME=V1,V2,... or as --grid YAML")
    axes: dict[str, list] = {}
    try:
        if grid_file is not None:
            document = yaml_numbers(yaml.safe_load(grid_file.read_text()))
            if not isinstance(document, dict):
                raise TrainSweepError(f"--grid {grid_file}: not a mapping NAME: [V1, V2, ...]")
            axes = {str(k): v if isinstance(v, list) else [v] for k, v in document.items()}
        for pair in pairs:
            name, sep, values = pair.partition("=")
            if not sep or not name.strip() or not values.strip():
                raise TrainSweepError(f"--scene {pair!r} is not NAME=V1,V2,...")
            axes[name.strip()] = yaml_numbers(yaml.safe_load(f"[{values}]"))
    except (OSError, yaml.YAMLError) as error:
        raise TrainSweepError(f"grid: {error}") from None
    for name, values in axes.items():
        if not values or len({json.dumps(v) for v in values}) != len(values):
            raise TrainSweepError(f"grid {name}: {values!r} must be distinct values, at least one")
    names = list(axes)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*axes.values())]


def point_label(point: dict) -> str:
    """``kappa5`` for motion_penalty_scale 5 (as ``multicam sweep`` names it), ``NAME<V>``
    for others, joined by ``_``; file-name safe."""
    parts = []
    for name, value in point.items():
        text = f"{value:g}" if isinstance(value, float) else str(value)
        parts.append(("kappa" if name == "motion_penalty_scale" else name) + text)
    return re.sub(r"[^A-Za-z0-9_.+-]", "", "_".join(parts))


def check_settings(out_dir: Path, settings: dict, points: dict) -> None:
    """Record the sweep's shared flags in ``DIR/train_sweep.json`` or check them.

    Raises:
        TrainSweepError: the folder holds a sweep made with other flags, or a label
            recorded for another point.
    """
    try:
        record_settings(out_dir / SETTINGS_FILE, settings, "points", points)
    except SettingsMismatchError as error:
        raise TrainSweepError(error.worded("a train-sweep", "point")) from None


def _train_all(args, executor: Executor, folders: dict, points: dict, flags: dict):
    """Train every point (label -> folder) as a task of ``executor``; (the error of each
    failed label, whether a training was interrupted: then the rest are not waited for)."""
    progress = flags["progress"] and args.ray is None  # a Ray task's output goes to its log
    tasks = [
        Task(
            label,
            train_point,
            (args.algorithm, point_dir, points[label], {**flags, "progress": progress}),
            args.workers,
            point_dir / "train_task.log",
        )
        for label, point_dir in folders.items()
    ]
    failures: dict[str, str] = {}
    for outcome in finished(executor.map(tasks, "train-sweep"), failures):
        _, interrupted = outcome.value
        if interrupted:
            return failures, True
    return failures, False


def _select_point(args, executor: Executor, rule: Rule, point_dir: Path, model: Path) -> str:
    """Select among one point's final checkpoint and snapshots as ``multicam select``
    does (the ranking printed and written to ``select.json``, the winner copied to
    ``model``); "" when a winner was copied, else why not."""
    from multicam_policy.checkpoint import CheckpointError

    found = [point_dir / f"{args.algorithm}.pt"]
    snapshots = point_dir / f"{args.algorithm}_snapshots"
    if snapshots.is_dir() and any(snapshots.glob("*.pt")):
        found.append(snapshots)
    try:
        selection = select(
            executor,
            args.algorithm,
            candidates(found),
            args.select_seeds,
            args.select_frames,
            rule,
            point_dir / "select_logs",
        )
    except (CheckpointError, ValueError, OSError, StudyFailedError) as error:
        print(f"multicam select: {error}", file=sys.stderr)
        return str(error)
    if report_selection(selection, copy_best=model, json_path=point_dir / "select.json"):
        return ""
    return "no candidate is within the limits (see the ranking above)"


def run(args: argparse.Namespace) -> int:
    """The ``train-sweep`` command; returns the exit code."""
    rule = Rule.from_args(args, args.rule or ("smooth" if args.algorithm == "jerk" else "r_e"))
    with input_errors_named():
        grid = parse_grid(args.scene, args.grid)
        points = {point_label(point): point for point in grid}
        if len(points) != len(grid):
            raise TrainSweepError(f"two grid points share a label: {sorted(points)}")
        overrides = parse_overrides(args.set)
        _check_configs(args.algorithm, overrides, grid)
        if args.workers < 1 or args.snapshot_every < 0:
            raise TrainSweepError("--workers must be >= 1 and --snapshot-every >= 0")
        check_selection(args.select_seeds, rule)
        executor = executor_for(args.ray, args.quiet)
        settings = {
            "algorithm": args.algorithm,
            "set": overrides,
            "seed": args.seed,
            "workers": args.workers,
            "snapshot_every": args.snapshot_every,
            "init_from_sha256": sha256_file(args.init_from) if args.init_from else None,
        }
        args.out.mkdir(parents=True, exist_ok=True)
        check_settings(args.out, settings, points)
    flags = {
        "set": overrides,
        "frames": args.frames,
        "workers": args.workers,
        "seed": args.seed,
        "init_from": args.init_from,
        "snapshot_every": args.snapshot_every,
        "progress": not args.quiet,
    }
    folders = {label: args.out / "points" / label for label in points}
    models, unselected = {}, {}
    with executor:
        try:
            failures, interrupted = _train_all(args, executor, folders, points, flags)
        except KeyboardInterrupt:
            interrupted = True
        if interrupted:
            print(
                "multicam train-sweep: interrupted; the same command resumes every point",
                file=sys.stderr,
            )
            return EXIT_INTERRUPTED
        for label, point_dir in folders.items():
            if label not in failures:
                model = args.out / "models" / f"{label}.pt"
                if why := _select_point(args, executor, rule, point_dir, model):
                    unselected[label] = why
                else:
                    models[label] = str(model)
    write_json(
        args.out / "models.json", {"models": models, "not_selected": unselected, "failed": failures}
    )
    for label, error in {**failures, **unselected}.items():
        print(f"multicam train-sweep: {label}: {error}", file=sys.stderr)
    print(f"models for multicam sweep: {' '.join(models.values()) or 'none'}")
    if failures:
        raise StudyFailedError(failures, len(points), "trainings")  # after models.json
    return EXIT_NONE_ELIGIBLE if unselected else 0


def _check_configs(algorithm: str, overrides: dict, grid: list[dict]) -> None:
    """Every point's training and scene config is valid (before anything trains).

    Raises:
        TrainSweepError: a bad hyperparameter or scene value (the message names it).
    """
    from multicam_policy.config import TrainingConfigError, default_config
    from multicam_sim.config import ConfigError, SceneConfig

    try:
        default_config(algorithm).replace(**overrides)
        for point in grid:
            SceneConfig().replace(**point)
    except (TrainingConfigError, ConfigError, TypeError, ValueError) as error:
        raise TrainSweepError(str(error)) from None
