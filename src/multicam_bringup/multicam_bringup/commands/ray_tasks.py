"""The study commands' tasks on Ray (``--ray ADDRESS``): compare, sweep, select.

Each function here turns a command's to-do list into :class:`~multicam_bringup.
distributed.Task` s, runs them with :func:`~multicam_bringup.distributed.run_tasks` and
hands the results back in the form the command's sequential loop produces, so that
resume, the settings check and the tables stay the command's own.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from multicam_bringup.distributed import Task, ray_session, run_tasks

CPUS_PER_GRAPH_RUN = 1  # a lockstep graph: one node computes at a time
CPUS_PER_EPISODE = 1  # an in-process episode
TASK_LOGS = "ray_logs"


def run_leased(run, timeout_s):
    """One compare run on a Ray worker, on a domain leased there. Never the worker's
    ``ROS_DOMAIN_ID`` (which ``multicam run`` would honour): runs in parallel on one worker
    would share it and hear each other."""
    from multicam_bringup.commands.compare import _run_one
    from multicam_bringup.launcher import lease_domain_id

    with lease_domain_id() as domain_id:
        return _run_one(run, domain_id, timeout_s)


def compare_on_ray(address: str, todo: list, records: dict, timeout_s, total: int):
    """Run compare's unfinished graph runs as Ray tasks.

    Fills ``records`` (run name -> RunRecord) with each finished run; a bag that the
    driver cannot see (``--out`` not on shared storage) is named in ``compare.json``
    under ``bag_locations`` as ``host:path``.

    Returns:
        ``(ran_s, failures)``: wall time of each run made now, the error of each failed.
    """
    from multicam_bringup.commands.compare import SETTINGS_FILE, CompareError

    ran_s, failures, elsewhere = {}, {}, {}
    if not todo:
        return ran_s, failures
    out_dir = todo[0].options.out_dir.parent.parent
    tasks = [
        Task(
            run.name,
            run_leased,
            (run, timeout_s),
            CPUS_PER_GRAPH_RUN,
            out_dir / TASK_LOGS / f"{run.name}.log",
        )
        for run in todo
    ]
    by_name = {run.name: run for run in todo}
    with ray_session(address) as ray:
        for outcome in run_tasks(ray, tasks, "compare", total - len(todo), total):
            run = by_name[outcome.task.name]
            if outcome.failed:
                logs = run.options.log_dir
                failures[run.name] = f"{run.name}: {outcome.error}; node logs in {logs}"
                continue
            records[run.name], ran_s[run.name] = outcome.result
            if not run.options.bag_dir.is_dir():
                elsewhere[run.name] = f"{outcome.host}:{run.options.bag_dir}"
    if elsewhere:
        path = out_dir / SETTINGS_FILE
        try:
            recorded = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise CompareError(f"{path}: {error}") from None
        recorded["bag_locations"] = {**recorded.get("bag_locations", {}), **elsewhere}
        path.write_text(json.dumps(recorded, indent=2) + "\n")
    return ran_s, failures


def sweep_on_ray(address: str, todo: list, frames: int, out_dir: Path, total: int):
    """Run sweep's unfinished (model, seed) episodes as Ray tasks.

    Yields:
        ``(model, seed, path, summary)`` per finished episode, ``summary`` None when it
        failed (the failure was reported).
    """
    from multicam_bringup.commands.sweep import run_model

    if not todo:  # every run finished before: no Ray needed
        return
    tasks = [
        Task(
            f"{model.label}-seed{seed}",
            run_model,
            (model, seed, frames),
            CPUS_PER_EPISODE,
            out_dir / TASK_LOGS / f"{model.label}-seed{seed}.log",
        )
        for model, seed, _ in todo
    ]
    by_name = {task.name: item for task, item in zip(tasks, todo, strict=True)}
    with ray_session(address) as ray:
        for outcome in run_tasks(ray, tasks, "sweep", total - len(todo), total):
            model, seed, path = by_name[outcome.task.name]
            yield model, seed, path, None if outcome.failed else outcome.result


def rows_on_ray(address: str, episodes: list, log_dir: Path | None) -> dict:
    """Run select's episodes, ``(key, algorithm, checkpoint, seed, frames, config)`` each,
    as Ray tasks; the row of :data:`~multicam_bringup.commands.select.COLUMNS` per key.

    Raises:
        RuntimeError: an episode failed (every failure was reported with its log).
    """
    from multicam_bringup.commands.select import episode_row

    logs = log_dir or Path(tempfile.mkdtemp(prefix="multicam-select-"))
    tasks, keys = [], {}
    for index, (key, algorithm, checkpoint, seed, frames, config) in enumerate(episodes):
        name = f"{index:04d}-{Path(str(checkpoint)).stem}-seed{seed}"
        tasks.append(
            Task(
                name,
                episode_row,
                (algorithm, checkpoint, seed, frames, config),
                CPUS_PER_EPISODE,
                logs / f"{name}.log",
            )
        )
        keys[name] = key
    rows, failed = {}, []
    with ray_session(address) as ray:
        for outcome in run_tasks(ray, tasks, "select"):
            if outcome.failed:
                failed.append(f"{outcome.task.name}: {outcome.error}")
            else:
                rows[keys[outcome.task.name]] = outcome.result
    if failed:
        raise RuntimeError(f"{len(failed)} episodes failed: " + "; ".join(failed))
    return rows
