"""``multicam compare``: every algorithm on every seed through the ROS graph, then Table I.

Each (algorithm, seed) is one lockstep episode through the graph (DDS on localhost; in
lockstep the sim, drivers and policy in one process, as ``multicam run --compose``: the
same numbers, faster on few cores; ``--processes`` and realtime: every node its own) into
``DIR/runs/<algorithm>-seed<seed>/`` (``bag/``, ``summary.json``, ``metrics.json``,
``sim_stats.json``, ``run.json``), with the bag and summary a ``multicam run`` of it
writes (:mod:`multicam_bringup.studies.graph_runs`: each run is one task). The
episodes run one after another through one started graph
(:class:`~multicam_bringup.studies.graph_runs.WarmGraphExecutor`: the node start-up and
shutdown are paid once; its logs in ``DIR/graph_logs/``); after a failed run the rest go
on in a new one. ``--fresh-graph`` (and ``--mode realtime``) starts a graph per run
instead, as ``multicam run`` does (its ``logs/`` in the run's folder). Every bag is read
back once and evaluated together (:func:`multicam_metrics.reports.table.evaluate_records`) into
Table I with the mean over seeds and its 95% confidence interval
(:mod:`multicam_metrics.reports.over_seeds`: ``DIR/table.md``, ``table.csv``, ``table.json``) and
the paper's figures, one set per seed with every algorithm (``DIR/figures/seed<seed>/``),
drawn by a pool of processes, one per CPU
(:func:`multicam_metrics.reports.figures.write_figure_sets`).

Resuming: a run counts as finished when its ``summary.json`` is there (for the same
algorithm, seed and frames) and its bag reads back closed with every frame (in realtime,
where frames may be lost by design, closed is enough); a finished
run is skipped, anything else in its folder (an interrupted or failed run) is deleted
and run again. ``DIR/compare.json`` records what the runs were made with (frames, mode,
checkpoint and config file hashes); a later compare into the same DIR must match it
(adding algorithms or seeds is fine). A failed run is reported and the others go on; the
command then exits 2 without a table, and the same command runs the failed ones again.
Ctrl-C / SIGTERM shuts the running graph down and stops; the same command resumes.

``--ray ADDRESS`` runs each (algorithm, seed) as one Ray task on whichever worker has a
CPU free (:mod:`multicam_bringup.studies.ray_executor`, docs/scaling.md); resume, the
settings check and the table are the same.

Learned algorithms (q3d, c1, c2, c3, jerk) use the shipped checkpoints
(``multicam_policy/checkpoints/<algorithm>.pt``) or ``--checkpoint-dir DIR/<algorithm>.pt``;
every one is checked before the first run starts.

The steps, in the order they run: planning (:class:`PlannedRun`), the resume check,
running (the tasks on one executor: :func:`choose_executor`) and evaluating (Table I is
``multicam_metrics``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from multicam_bringup.commands.common import (
    SettingsMismatchError,
    add_mode_argument,
    add_seeds_argument,
    parse_threshold,
    record_settings,
)
from multicam_bringup.errors import MulticamBringupError
from multicam_bringup.graph import RunOptions
from multicam_bringup.studies.executor import TASK_LOGS, Executor, StudyFailedError, finished
from multicam_bringup.studies.graph_runs import (
    WarmGraphExecutor,
    finished_record,
    graph_run_task,
)
from multicam_bringup.studies.ray_executor import add_ray_argument, executor_for
from multicam_common.errors import EXIT_INTERRUPTED
from multicam_common.files import sha256_file, write_json
from multicam_common.names import ALGORITHMS, LEARNED_ALGORITHMS
from multicam_common.signals import sigterm_as_interrupt

SETTINGS_FILE = "compare.json"


class CompareError(MulticamBringupError, RuntimeError):
    """The comparison cannot start or finish (the message names the run, file or option)."""


class MissingCheckpointError(CompareError):
    """A learned algorithm has no checkpoint file (the message names every missing path)."""


@dataclass(frozen=True)
class PlannedRun:
    """One (algorithm, seed) of the comparison and the graph options that make it."""

    algorithm: str
    seed: int
    options: RunOptions

    @property
    def name(self) -> str:
        """``<algorithm>-seed<seed>``, the run's folder name."""
        return f"{self.algorithm}-seed{self.seed}"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``compare`` sub-command."""
    parser = subparsers.add_parser(
        "compare",
        help="run every algorithm on every seed through the ROS graph; Table I with 95%% CIs",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument(
        "--algorithms",
        nargs="+",
        default=list(ALGORITHMS),
        choices=ALGORITHMS,
        metavar="ALGO",
        help=f"algorithms to compare (default: all of {', '.join(ALGORITHMS)})",
    )
    add_seeds_argument(parser)
    parser.add_argument(
        "--frames", type=int, default=1000, help="frames per run (default: %(default)s)"
    )
    add_mode_argument(parser, "graph mode (default: %(default)s, deterministic)")
    layout = parser.add_mutually_exclusive_group()
    layout.add_argument(
        "--compose",
        action="store_true",
        help="run each graph's sim, drivers and policy in one process, as `multicam run "
        "--compose` does (the default in lockstep: the same results, faster runs on few "
        "cores)",
    )
    layout.add_argument(
        "--processes",
        action="store_true",
        help="every node its own process, as `multicam run` does (the default in realtime)",
    )
    parser.add_argument(
        "--fresh-graph",
        action="store_true",
        help="start a new graph for every run, as `multicam run` does (default: one started "
        "graph runs the episodes one after another; realtime always starts one per run)",
    )
    parser.add_argument(
        "--checkpoint-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="folder holding <algorithm>.pt for the learned algorithms "
        "(default: the shipped checkpoints)",
    )
    parser.add_argument("--config", default="", metavar="YAML", help="SceneConfig overrides")
    parser.add_argument(
        "--comfort-threshold",
        type=parse_threshold,
        default=None,
        metavar="X",
        help="comfort threshold for M_J and M_S (one number, or M_J=X,M_S=Y); "
        "default: the q3d runs' mean when q3d is compared, else each run's own mean",
    )
    parser.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID of every run (default: a free one per run)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="give up on a run after this many seconds (default: 60 s + 0.1 s a frame)",
    )
    parser.add_argument("--no-figures", action="store_true", help="write the tables only")
    add_ray_argument(parser)
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    parser.set_defaults(func=run)


def load_scene_config(config_file: str, frames: int):
    """The runs' :class:`~multicam_sim.config.SceneConfig`, checked against ``frames``.

    Raises:
        CompareError: the YAML cannot be read or holds a bad value, or ``frames`` is longer
            than the sequence.
    """
    from multicam_common.errors import ParameterError
    from multicam_sim.config import ConfigError, scene_config_file

    try:
        config = scene_config_file(config_file)
    except (ParameterError, ConfigError) as error:
        raise CompareError(f"--config: {error}") from None
    if frames > config.frames:
        raise CompareError(f"--frames {frames} exceeds the sequence's {config.frames} frames")
    return config


def resolve_checkpoints(
    algorithms: list[str], checkpoint_dir: Path | None, config=None
) -> dict[str, Path]:
    """The checkpoint file of every learned algorithm in ``algorithms``, each checked.

    Args:
        algorithms: the compared algorithms (only the learned ones need a checkpoint).
        checkpoint_dir: folder of ``<algorithm>.pt``; ``None`` = the shipped checkpoints.
        config: the runs' scene config; each checkpoint must have been trained on it.

    Raises:
        MissingCheckpointError: a file does not exist (all missing ones are named).
        CompareError: a file is not a checkpoint of its algorithm or of this scene.
    """
    learned = [algorithm for algorithm in algorithms if algorithm in LEARNED_ALGORITHMS]
    if not learned:
        return {}
    from multicam_policy.checkpoint import (
        CheckpointError,
        load_checkpoint,
        shipped_checkpoint_path,
    )

    paths = {
        algorithm: (
            shipped_checkpoint_path(algorithm)
            if checkpoint_dir is None
            else checkpoint_dir / f"{algorithm}.pt"
        ).resolve()
        for algorithm in learned
    }
    missing = [f"{algorithm}: {path}" for algorithm, path in paths.items() if not path.is_file()]
    if missing:
        where = "shipped checkpoint" if checkpoint_dir is None else "checkpoint in --checkpoint-dir"
        raise MissingCheckpointError(
            f"no {where} for " + "; ".join(missing) + ". Train with `multicam train <algorithm>` "
            "and pass --checkpoint-dir DIR holding <algorithm>.pt"
        )
    for algorithm, path in paths.items():
        try:
            load_checkpoint(path, algorithm=algorithm, scene_config=config)
        except CheckpointError as error:
            raise CompareError(f"checkpoint for {algorithm}: {error}") from None
    return paths


def plan_runs(
    algorithms: list[str],
    seeds: list[int],
    out_dir: Path,
    frames: int,
    mode: str,
    checkpoints: dict[str, Path],
    config_file: str = "",
    compose: bool = False,
) -> list[PlannedRun]:
    """Every (algorithm, seed) run in order: seed by seed, algorithms in the given order
    (``compose``: each run as ``multicam run --compose``).

    Raises:
        GraphOptionsError: a seed, frame count or mode out of range.
    """
    plan = []
    for seed in dict.fromkeys(seeds):
        for algorithm in dict.fromkeys(algorithms):
            run_dir = out_dir / "runs" / f"{algorithm}-seed{seed}"
            options = RunOptions(
                out_dir=run_dir,
                algorithm=algorithm,
                seed=seed,
                frames=frames,
                mode=mode,
                checkpoint=str(checkpoints.get(algorithm, "")),
                config_file=config_file,
                compose=compose,
            )
            plan.append(PlannedRun(algorithm, seed, options))
    return plan


def check_settings(out_dir: Path, settings: dict) -> None:
    """Record the runs' settings in ``DIR/compare.json``, or check them against it.

    Checkpoints of algorithms not yet in the file are added; every other entry must
    equal the recorded one.

    Raises:
        CompareError: the folder holds runs made with other settings.
    """
    plain = {key: value for key, value in settings.items() if key != "checkpoints"}
    try:
        record_settings(out_dir / SETTINGS_FILE, plain, "checkpoints", settings["checkpoints"])
    except SettingsMismatchError as error:
        raise CompareError(error.worded("runs made", "checkpoint of")) from None


def choose_executor(
    plan: list[PlannedRun], out_dir: Path, ray_address: str | None, fresh_graph: bool
) -> Executor:
    """Ray's with ``ray_address``; else one started graph for the runs (lockstep), or a
    graph per run (``fresh_graph`` or realtime).

    Raises:
        RayUnavailableError: ``ray_address`` is given and ray is not installed.
    """
    if ray_address is not None or fresh_graph or any(r.options.mode != "lockstep" for r in plan):
        return executor_for(ray_address)
    return WarmGraphExecutor(out_dir / "graph_logs")


def execute(
    plan: list[PlannedRun],
    executor: Executor,
    out_dir: Path,
    domain_id: int | None,
    timeout_s: float | None,
):
    """Skip finished runs, run the others as tasks of ``executor`` (one graph run each).

    A bag the driver cannot see (a Ray worker's, ``--out`` not on shared storage) is
    named in ``compare.json`` under ``bag_locations`` as ``host:path``.

    Returns:
        ``(records, ran_s, skipped, failures)``: the record of every finished run by run
        name (plan order), the wall time of each run made now, how many were skipped,
        and the reason of each failed run.

    Raises:
        KeyboardInterrupt: Ctrl-C / SIGTERM, after the running graph was shut down.
    """
    from tqdm import tqdm

    records, ran_s, failures, elsewhere = {}, {}, {}, {}
    for run in plan:
        record = finished_record(run.options)
        if record is not None:
            records[run.name] = record
    skipped = len(records)
    print(
        f"multicam compare: {len(plan)} runs, {skipped} finished before (skipped), "
        f"{len(plan) - skipped} to run",
        file=sys.stderr,
    )
    todo = {run.name: run for run in plan if run.name not in records}
    tasks = [
        graph_run_task(name, run.options, domain_id, timeout_s, out_dir / TASK_LOGS / f"{name}.log")
        for name, run in todo.items()
    ]
    for outcome in finished(executor.map(tasks, "compare", skipped), failures):
        name, bag = outcome.task.name, todo[outcome.task.name].options.bag_dir
        records[name], ran_s[name] = outcome.value, outcome.seconds
        tqdm.write(f"{name}: done in {outcome.seconds:.1f} s", file=sys.stderr)
        if not bag.is_dir():
            elsewhere[name] = f"{outcome.host}:{bag}"
    if elsewhere:
        record_bag_locations(out_dir, elsewhere)
    ordered = {run.name: records[run.name] for run in plan if run.name in records}
    return ordered, ran_s, skipped, failures


def record_bag_locations(out_dir: Path, locations: dict[str, str]) -> None:
    """Add ``run name -> host:path`` of bags elsewhere to ``compare.json``'s
    ``bag_locations`` (a run made again replaces its entry).

    Raises:
        CompareError: ``compare.json`` cannot be read.
    """
    path = out_dir / SETTINGS_FILE
    try:
        recorded = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise CompareError(f"{path}: {error}") from None
    recorded["bag_locations"] = {**recorded.get("bag_locations", {}), **locations}
    write_json(path, recorded)


def evaluate(plan: list[PlannedRun], records: dict, args: argparse.Namespace) -> list[Path]:
    """Table I over seeds and the per-seed figures from the finished runs' records."""
    from multicam_metrics.reports import figures, over_seeds, table

    evaluation = table.evaluate_records(
        list(records.values()),
        comfort_threshold=args.comfort_threshold,
        sources=[str(run.options.bag_dir) for run in plan],
    )
    written = over_seeds.write_comparison(evaluation, args.out)
    if not args.no_figures:
        sets = []
        for seed in dict.fromkeys(run.seed for run in plan):
            runs = [result for result in evaluation.runs if result.seed == seed]
            subset = table.Evaluation(runs=runs, thresholds=evaluation.thresholds)
            sets.append((subset, args.out / "figures" / f"seed{seed}"))
        written += figures.write_figure_sets(sets)
    print(over_seeds.markdown_comparison(evaluation), end="")
    return written


def run(args: argparse.Namespace) -> int:
    """The ``compare`` command; returns the exit code.

    Raises:
        CompareError, StudyFailedError, GraphOptionsError, BagError, MetricsError, OSError,
            RayUnavailableError, RayConnectError: what stops the comparison (``multicam``
            prints it as one line, exit 2; finished runs are kept).
    """
    out_dir = args.out
    try:
        with sigterm_as_interrupt():
            config_file = str(Path(args.config).resolve()) if args.config else ""
            config = load_scene_config(config_file, args.frames)
            checkpoints = resolve_checkpoints(args.algorithms, args.checkpoint_dir, config)
            plan = plan_runs(
                args.algorithms,
                args.seeds,
                out_dir,
                args.frames,
                args.mode,
                checkpoints,
                config_file,
                args.compose or (args.mode == "lockstep" and not args.processes),
            )
            settings = {
                "frames": args.frames,
                "mode": args.mode,
                "config_sha256": sha256_file(Path(config_file)) if config_file else None,
                "checkpoints": {a: sha256_file(p) for a, p in checkpoints.items()},
            }
            if args.ray is not None and args.domain_id is not None:
                raise CompareError(
                    f"--domain-id {args.domain_id} with --ray: runs in parallel need a domain "
                    "each; drop --domain-id (each run leases one on its worker)"
                )
            # before anything is written: without ray, name what to install
            executor = choose_executor(plan, out_dir, args.ray, args.fresh_graph)
            out_dir.mkdir(parents=True, exist_ok=True)
            check_settings(out_dir, settings)
            with executor:
                records, ran_s, skipped, failures = execute(
                    plan, executor, out_dir, args.domain_id, args.timeout
                )
            if failures:
                raise StudyFailedError(failures, len(plan), "runs")
            written = evaluate(plan, records, args)
    except KeyboardInterrupt:
        print(
            "multicam compare: interrupted; the running graph was shut down. The same "
            "command resumes (finished runs are kept).",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    timing = f", {sum(ran_s.values()) / len(ran_s):.1f} s per run" if ran_s else ""
    print(
        f"multicam compare: ran {len(ran_s)}, skipped {skipped}{timing}; "
        f"wrote {len(written)} files under {out_dir}",
        file=sys.stderr,
    )
    return 0
