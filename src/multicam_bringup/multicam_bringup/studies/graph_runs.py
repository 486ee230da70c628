"""Graph runs as study tasks (``multicam compare``): a fresh graph each, or one warm graph.

A :func:`graph_run_task` is one lockstep or realtime episode through the ROS graph into
its ``options.out_dir`` (``bag/``, ``summary.json``, ``metrics.json``, ``sim_stats.json``,
``run.json``), with the bag and summary a ``multicam run`` of it writes; its value is the
bag read back (:class:`~multicam_common.record.RunRecord`). Any executor runs it as
:func:`graph_run`: a fresh graph, as ``multicam run`` does. :class:`WarmGraphExecutor`
runs lockstep ones through one started graph instead
(:class:`~multicam_bringup.studies.warm_graph.StudyGraph`: the node start-up and shutdown are paid
once), the same bags and summaries.

:func:`finished_record` is the resume check: a run counts as finished when its
``summary.json`` is there (for the same algorithm, seed and frames) and its bag reads back
closed with every frame (in realtime, where frames may be lost by design, closed is
enough).
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import socket
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from multicam_bringup.graph import RunOptions
from multicam_bringup.runs import RunError, run_graph, write_results
from multicam_bringup.studies.executor import (
    LocalExecutor,
    Outcome,
    StudyBar,
    Task,
    failed_here,
)
from multicam_common.files import write_json

CPUS_PER_GRAPH_RUN = 1  # a lockstep graph: one node computes at a time
STUDY_FILES = ("summary.json", "metrics.json", "sim_stats.json", "run.json", "bag/")


def graph_run_task(
    name: str, options: RunOptions, domain_id: int | None, timeout_s: float | None, log: Path
) -> Task:
    """The task of one graph run of ``options`` on ``domain_id`` (None: a free one leased
    where it runs), given up after ``timeout_s`` (None: 60 s + 0.1 s a frame)."""
    return Task(name, graph_run, (options, domain_id, timeout_s), CPUS_PER_GRAPH_RUN, log)


def graph_run(options: RunOptions, domain_id: int | None, timeout_s: float | None):
    """One episode through a fresh graph, from a clean folder; the bag read back.

    The domain is ``domain_id`` or one leased on this machine, never its
    ``ROS_DOMAIN_ID`` (which ``multicam run`` would honour): runs in parallel on one
    machine would share it and hear each other.

    Raises:
        RunError: the run failed or its bag is not complete (its output is in the message).
    """
    from multicam_bringup.launcher import lease_domain_id

    if options.out_dir.exists():  # an interrupted or failed earlier attempt
        shutil.rmtree(options.out_dir)
    output = io.StringIO()
    with lease_domain_id(domain_id) as domain:
        with contextlib.redirect_stderr(output), contextlib.redirect_stdout(output):
            run_graph(options, domain, timeout_s)
    record = finished_record(options)
    if record is None:
        said = " ".join(output.getvalue().split())
        raise RunError(f"the bag did not read back complete ({said}; logs in {options.log_dir})")
    return record


def finished_record(options: RunOptions):
    """The run's bag as a :class:`~multicam_common.record.RunRecord` if the run finished.

    Finished: ``summary.json`` and the bag name this algorithm and seed, and the bag was
    closed. In lockstep the summary and the bag must also hold every frame; in realtime
    a frame may be lost by design (the bag's warnings say which, the table's JSON carries
    them). Returns ``None`` otherwise.
    """
    from multicam_metrics.bags import BagError, read_run

    try:
        summary = json.loads((options.out_dir / "summary.json").read_text())
        record = read_run(options.bag_dir)
    except (OSError, json.JSONDecodeError, BagError):
        return None
    return record if _finished(options, summary, record) else None


def _finished(options: RunOptions, summary: dict, record) -> bool:
    """Whether a run's summary and bag record are those of a finished run (finished_record)."""
    names = (options.algorithm, options.seed)
    same_run = (summary.get("algorithm"), summary.get("seed")) == names
    if not (same_run and record.complete and (record.algorithm, record.seed) == names):
        return False
    every_frame = (summary.get("frames"), record.frames_present) == (options.frames, options.frames)
    return options.mode != "lockstep" or every_frame


class WarmGraphExecutor(LocalExecutor):
    """The local executor of lockstep graph runs (:func:`graph_run_task` s, one mode,
    config and layout): one started study graph runs them one after another, and after a
    failed episode the rest go on in a new one. Each graph's logs go in
    ``graph_logs/<index>-<its first run>/``; each bag is read back (its ``summary.json``
    and ``run.json`` written as ``multicam run`` writes them) while the next episode runs.

    Args:
        graph_logs: the folder of the graphs' logs.
        quiet: no progress bar.
    """

    def __init__(self, graph_logs: Path, quiet: bool = False):
        super().__init__(quiet)
        self.graph_logs = graph_logs

    def _outcomes(self, tasks: list[Task], bar: StudyBar) -> Iterator[Outcome]:
        from multicam_bringup.launcher import lease_domain_id
        from multicam_bringup.studies.warm_graph import StudyError, StudyGraph

        remaining = list(tasks)
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="read_back") as reading:
            reads = []  # futures of read-backs' outcomes, at most one not yet yielded
            while remaining:
                first = remaining[0]
                options, domain_id, _ = first.args
                logs = self.graph_logs
                index = len(list(logs.iterdir())) if logs.is_dir() else 0
                try:
                    with (
                        lease_domain_id(domain_id) as domain,
                        StudyGraph(options, domain, logs / f"{index}-{first.name}") as study,
                    ):
                        while remaining:
                            task = remaining.pop(0)
                            bar.running(task.name)
                            episode = _attempt(task, _episode_in_study, study)
                            while reads:
                                yield reads.pop(0).result()
                            if isinstance(episode, Outcome):
                                yield episode
                                break  # the rest in a new graph
                            reads.append(reading.submit(_attempt, task, _read_back, episode))
                except StudyError as error:  # the graph did not start
                    yield failed_here(remaining.pop(0), error)
            for future in reads:
                yield future.result()


def _attempt(task: Task, function, *args):
    """``function(task, *args)``, or the failed outcome of ``task`` when it raised."""
    started = time.monotonic()
    try:
        return function(task, *args)
    except Exception as error:  # noqa: BLE001 - the failure policy: any error fails the task
        return failed_here(task, error, time.monotonic() - started)


def _episode_in_study(task: Task, study) -> dict:
    """Run one episode in a started study graph, from a clean folder; its ``run.json``.

    Raises:
        StudyError: the episode failed (the graph is no longer to be trusted).
    """
    options, _, timeout_s = task.args
    if options.out_dir.exists():  # an interrupted or failed earlier attempt
        shutil.rmtree(options.out_dir)
    write_json(options.out_dir / "run.json", {"status": "running", "files": list(STUDY_FILES)})
    timeout_s = 60.0 + 0.1 * options.frames if timeout_s is None else timeout_s
    phases_s = study.run_episode(options, timeout_s)
    return {
        "files": list(STUDY_FILES),
        "domain_id": study.domain_id,
        "mode": options.mode,
        "episode_s": phases_s.pop("episode"),
        "phases_s": phases_s,
        "graph_logs": str(study.log_dir),
        "episode_in_graph": study.episodes - 1,
    }


def _read_back(task: Task, run_info: dict) -> Outcome:
    """Read a study episode's bag once and write its summary and ``run.json`` (as
    ``multicam run`` does); the outcome: the record, the seconds of the episode and of this.

    Raises:
        RunError, BagError: the bag cannot be read or is not complete.
    """
    from multicam_metrics.bags import read_run

    options = task.args[0]
    started = time.monotonic()
    record = read_run(options.bag_dir)
    run_info["total_s"] = run_info["episode_s"] + time.monotonic() - started
    summary = write_results(options, run_info, record)
    if not _finished(options, summary, record):
        raise RunError(
            f"the bag did not read back complete ({record.warnings}; "
            f"logs in {run_info['graph_logs']})"
        )
    seconds = run_info["episode_s"] + time.monotonic() - started
    return Outcome(task, record, host=socket.gethostname(), seconds=seconds)
