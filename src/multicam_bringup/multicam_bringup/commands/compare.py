"""``multicam compare``: every algorithm on every seed through the ROS graph, then Table I.

Each (algorithm, seed) is one lockstep episode through the graph (every node its own
process, DDS on localhost; ``--compose``: the sim, drivers and policy in one) into
``DIR/runs/<algorithm>-seed<seed>/`` (``bag/``, ``summary.json``, ``metrics.json``,
``sim_stats.json``, ``run.json``), with the bag and summary a ``multicam run`` of it
writes. The episodes run one after another through one started graph
(:class:`~multicam_bringup.study.StudyGraph`: the node start-up and shutdown are paid once;
its logs in ``DIR/graph_logs/``); after a failed run the rest go on in a new one.
``--fresh-graph`` (and ``--mode realtime``) starts a graph per run instead, as ``multicam
run`` does (:func:`~multicam_bringup.commands.run.run_graph`; its ``logs/`` in the run's
folder). Every bag is read back once and evaluated together
(:func:`multicam_metrics.reports.table.evaluate_records`) into Table I with the mean over seeds
and its 95% confidence interval (:mod:`multicam_metrics.reports.over_seeds`:
``DIR/table.md``, ``table.csv``, ``table.json``) and the paper's figures, one set per
seed with every algorithm (``DIR/figures/seed<seed>/``).

Resuming: a run counts as finished when its ``summary.json`` is there (for the same
algorithm, seed and frames) and its bag reads back closed with every frame (in realtime,
where frames may be lost by design, closed is enough); a finished
run is skipped, anything else in its folder (an interrupted or failed run) is deleted
and run again. ``DIR/compare.json`` records what the runs were made with (frames, mode,
checkpoint and config file hashes); a later compare into the same DIR must match it
(adding algorithms or seeds is fine). Ctrl-C / SIGTERM shuts the running graph down and
stops; the same command resumes.

``--ray ADDRESS`` runs each (algorithm, seed) as one Ray task on whichever worker has a
CPU free (:mod:`multicam_bringup.commands.ray_tasks`, docs/scaling.md); resume, the
settings check and the table are the same.

Learned algorithms (q3d, c1, c2, c3, jerk) use the shipped checkpoints
(``multicam_policy/checkpoints/<algorithm>.pt``) or ``--checkpoint-dir DIR/<algorithm>.pt``;
every one is checked before the first run starts.

The steps, in the order they run: planning (:class:`PlannedRun`), the resume check,
running (one study graph, or Ray: ``ray_tasks``) and evaluating (Table I is
``multicam_metrics``).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from multicam_bringup.commands.common import (
    add_mode_argument,
    add_seeds_argument,
    record_settings,
    sha256_file,
    write_json,
)
from multicam_bringup.commands.evaluate import parse_threshold
from multicam_bringup.commands.run import RunError, run_graph, write_results
from multicam_bringup.distributed import (
    RayConnectError,
    RayUnavailableError,
    add_ray_argument,
    import_ray,
)
from multicam_bringup.graph import GraphOptionsError, RunOptions
from multicam_common.errors import EXIT_ERROR, EXIT_INTERRUPTED, MulticamError
from multicam_common.names import ALGORITHMS, LEARNED_ALGORITHMS
from multicam_common.signals import sigterm_as_interrupt

SETTINGS_FILE = "compare.json"


class CompareError(MulticamError, RuntimeError):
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
    parser.add_argument(
        "--compose",
        action="store_true",
        help="run each graph's sim, drivers and policy in one process, as `multicam run "
        "--compose` does: the same results in lockstep, faster runs on few cores",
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
    record_settings(
        out_dir / SETTINGS_FILE,
        plain,
        "checkpoints",
        settings["checkpoints"],
        CompareError,
        "runs made",
        "checkpoint of",
    )


def finished_record(run: PlannedRun):
    """The run's bag as a :class:`~multicam_common.record.RunRecord` if the run finished.

    Finished: ``summary.json`` and the bag name this algorithm and seed, and the bag was
    closed. In lockstep the summary and the bag must also hold every frame; in realtime
    a frame may be lost by design (the bag's warnings say which, the table's JSON carries
    them). Returns ``None`` otherwise.
    """
    from multicam_metrics.bags import BagError, read_run

    options = run.options
    try:
        summary = json.loads((options.out_dir / "summary.json").read_text())
        record = read_run(options.bag_dir)
    except (OSError, json.JSONDecodeError, BagError):
        return None
    return record if _finished(run, summary, record) else None


def _finished(run: PlannedRun, summary: dict, record) -> bool:
    """Whether a run's summary and bag record are those of a finished run (finished_record)."""
    options = run.options
    names = (run.algorithm, run.seed)
    same_run = (summary.get("algorithm"), summary.get("seed")) == names
    if not (same_run and record.complete and (record.algorithm, record.seed) == names):
        return False
    every_frame = (summary.get("frames"), record.frames_present) == (options.frames, options.frames)
    return options.mode != "lockstep" or every_frame


def _run_one(run: PlannedRun, domain_id: int | None, timeout_s: float | None):
    """Run one graph episode from a clean folder; returns its record and wall time.

    Raises:
        CompareError: the run failed or its bag is not complete (its output is in the
            message).
    """
    if run.options.out_dir.exists():  # an interrupted or failed earlier attempt
        shutil.rmtree(run.options.out_dir)
    output = io.StringIO()
    started = time.monotonic()
    try:
        with contextlib.redirect_stderr(output), contextlib.redirect_stdout(output):
            run_graph(run.options, domain_id, timeout_s)
    except RunError as error:
        raise CompareError(f"{run.name}: {error}") from None
    record = finished_record(run)
    if record is None:
        said = " ".join(output.getvalue().split())
        raise CompareError(
            f"{run.name}: the bag did not read back complete ({said}; logs in "
            f"{run.options.log_dir})"
        )
    return record, time.monotonic() - started


STUDY_FILES = ("summary.json", "metrics.json", "sim_stats.json", "run.json", "bag/")


def _episode_in_study(run: PlannedRun, study, timeout_s: float | None) -> dict:
    """Run one episode in a started study graph, from a clean folder; its ``run.json``.

    Raises:
        CompareError: the episode failed (the graph is no longer to be trusted).
    """
    from multicam_bringup.study import StudyError

    options = run.options
    if options.out_dir.exists():  # an interrupted or failed earlier attempt
        shutil.rmtree(options.out_dir)
    write_json(options.out_dir / "run.json", {"status": "running", "files": list(STUDY_FILES)})
    timeout_s = 60.0 + 0.1 * options.frames if timeout_s is None else timeout_s
    try:
        phases_s = study.run_episode(options, timeout_s)
    except StudyError as error:
        raise CompareError(f"{run.name}: {error}") from None
    return {
        "files": list(STUDY_FILES),
        "domain_id": study.domain_id,
        "mode": options.mode,
        "episode_s": phases_s.pop("episode"),
        "phases_s": phases_s,
        "graph_logs": str(study.log_dir),
        "episode_in_graph": study.episodes - 1,
    }


def _read_back(run: PlannedRun, run_info: dict):
    """Read a study episode's bag once: write its summary and ``run.json`` (as ``multicam
    run`` does); its record and the seconds of the episode and of this.

    Raises:
        CompareError: the bag cannot be read or is not complete.
    """
    from multicam_metrics.bags import BagError, read_run

    started = time.monotonic()
    try:
        record = read_run(run.options.bag_dir)
        run_info["total_s"] = run_info["episode_s"] + time.monotonic() - started
        summary = write_results(run.options, run_info, record)
    except (RunError, BagError) as error:
        raise CompareError(f"{run.name}: {error}") from None
    if not _finished(run, summary, record):
        raise CompareError(
            f"{run.name}: the bag did not read back complete ({record.warnings}; "
            f"logs in {run_info['graph_logs']})"
        )
    return record, run_info["episode_s"] + time.monotonic() - started


def _study_runs(todo: list[PlannedRun], domain_id: int | None, timeout_s: float | None):
    """Run ``todo`` through started study graphs (a new one after a failed episode); each
    bag is read back while the next episode runs.

    Yields:
        ``(run, (record, seconds))`` of each finished run, ``(run, CompareError)`` of a
        failed one, in the order of ``todo``.
    """
    from concurrent.futures import ThreadPoolExecutor

    from multicam_bringup.launcher import lease_domain_id
    from multicam_bringup.study import StudyError, StudyGraph

    remaining = list(todo)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="read_back") as reading:
        reads = []  # (run, future of its read-back), at most one not yet yielded
        while remaining:
            first = remaining[0]
            graphs = first.options.out_dir.parent.parent / "graph_logs"
            index = len(list(graphs.iterdir())) if graphs.is_dir() else 0
            try:
                with (
                    lease_domain_id(domain_id) as domain,
                    StudyGraph(first.options, domain, graphs / f"{index}-{first.name}") as study,
                ):
                    while remaining:
                        run = remaining.pop(0)
                        outcome = _attempt(_episode_in_study, run, study, timeout_s)
                        while reads:
                            done, future = reads.pop(0)
                            yield done, future.result()
                        if isinstance(outcome, CompareError):
                            yield run, outcome
                            break  # the rest in a new graph
                        reads.append((run, reading.submit(_attempt, _read_back, run, outcome)))
            except StudyError as error:  # the graph did not start
                run = remaining.pop(0)
                yield run, CompareError(f"{run.name}: {error}")
        for done, future in reads:
            yield done, future.result()


def execute(
    plan: list[PlannedRun],
    domain_id: int | None,
    timeout_s: float | None,
    ray_address: str | None = None,
    fresh_graph: bool = False,
):
    """Skip finished runs, run the others with a progress bar: through one started graph
    (lockstep), a graph per run (``fresh_graph`` or realtime), or as Ray tasks with
    ``ray_address``.

    Returns:
        ``(records, ran_s, skipped, failures)``: the record of every finished run by run
        name (plan order), the wall time of each run made now, how many were skipped,
        and the error message of each failed run.

    Raises:
        KeyboardInterrupt: Ctrl-C / SIGTERM, after the running graph was shut down.
    """
    records, ran_s, failures = {}, {}, {}
    for run in plan:
        record = finished_record(run)
        if record is not None:
            records[run.name] = record
    skipped = len(records)
    print(
        f"multicam compare: {len(plan)} runs, {skipped} finished before (skipped), "
        f"{len(plan) - skipped} to run",
        file=sys.stderr,
    )
    if ray_address is not None:
        from multicam_bringup.commands.ray_tasks import compare_on_ray

        todo = [run for run in plan if run.name not in records]
        ran_s, failures = compare_on_ray(ray_address, todo, records, timeout_s, len(plan))
        ordered = {run.name: records[run.name] for run in plan if run.name in records}
        return ordered, ran_s, skipped, failures
    todo = [run for run in plan if run.name not in records]
    if fresh_graph or any(run.options.mode != "lockstep" for run in todo):
        outcomes = ((run, _attempt(_run_one, run, domain_id, timeout_s)) for run in todo)
    else:
        outcomes = _study_runs(todo, domain_id, timeout_s)
    with tqdm(total=len(plan), initial=skipped, desc="compare", unit="run", file=sys.stderr) as bar:
        for run, outcome in outcomes:
            if isinstance(outcome, CompareError):
                failures[run.name] = str(outcome)
                tqdm.write(f"multicam compare: FAILED {outcome}", file=sys.stderr)
            else:
                records[run.name], ran_s[run.name] = outcome
                tqdm.write(f"{run.name}: done in {ran_s[run.name]:.1f} s", file=sys.stderr)
            bar.update(1)
    ordered = {run.name: records[run.name] for run in plan if run.name in records}
    return ordered, ran_s, skipped, failures


def _attempt(function, *args):
    """``function(*args)``, or the CompareError it raised."""
    try:
        return function(*args)
    except CompareError as error:
        return error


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
        for seed in dict.fromkeys(run.seed for run in plan):
            runs = [result for result in evaluation.runs if result.seed == seed]
            subset = table.Evaluation(runs=runs, thresholds=evaluation.thresholds)
            written += figures.write_figures(subset, args.out / "figures" / f"seed{seed}")
    print(over_seeds.markdown_comparison(evaluation), end="")
    return written


def run(args: argparse.Namespace) -> int:
    """The ``compare`` command; returns the exit code."""
    from multicam_metrics.bags import BagError
    from multicam_metrics.errors import MetricsError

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
                args.compose,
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
            if args.ray is not None:
                import_ray(args.ray)  # before anything is written: name what to install
            out_dir.mkdir(parents=True, exist_ok=True)
            check_settings(out_dir, settings)
            records, ran_s, skipped, failures = execute(
                plan, args.domain_id, args.timeout, args.ray, args.fresh_graph
            )
            if failures:
                raise CompareError(
                    f"{len(failures)} of {len(plan)} runs failed ({', '.join(failures)}); the "
                    "same command runs them again and keeps the finished ones"
                )
            written = evaluate(plan, records, args)
    except (
        CompareError,
        GraphOptionsError,
        BagError,
        MetricsError,
        OSError,
        RayUnavailableError,
        RayConnectError,
    ) as error:
        print(f"multicam compare: error: {error}", file=sys.stderr)
        return EXIT_ERROR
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
