"""One episode through the ROS 2 graph, every node its own process, and the files it leaves.

:func:`run_graph` is ``multicam run`` and each fresh-graph run of a study. It leaves in
``options.out_dir``: ``bag/`` (the recorder's rosbag2 / MCAP bag), ``summary.json`` (the
schema of ``multicam episode --json``, computed from the bag), ``metrics.json`` (the
metrics node's own summary), ``sim_stats.json`` (late / missing positions, missed ticks),
``run.json`` (``status``: ``running`` while the graph runs, then ``finished``, ``failed``
with the ``error``, or ``interrupted``; domain id, wall time, exit codes, and ``files``:
everything the run wrote, listed before the graph starts) and ``logs/<node>.log``.
:func:`write_results` writes the summary and final ``run.json`` of an episode run
elsewhere (a study graph's).

The ROS domain: the ``domain_id`` given, else ``ROS_DOMAIN_ID`` from the environment
(where a user's actuation stack is), else a free one leased for the run; the choice is
printed.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import math
import os
import sys
import threading
import time

from multicam_bringup.errors import MulticamBringupError
from multicam_common.files import write_json, write_json_file
from multicam_common.signals import sigterm_as_interrupt

SUMMARY_KEYS = ("visual", "motion", "comfort")
RUN_FILES = ("summary.json", "metrics.json", "sim_stats.json", "run.json", "overview.png")


class RunError(MulticamBringupError, RuntimeError):
    """The graph run could not produce its results (the message says why)."""


def episode_summary(record, **header) -> dict:
    """``header`` (algorithm, seed, ...), then ``frames``, the metric summary and the
    ``health`` of an in-process episode record, as ``multicam episode --json`` writes it."""
    from multicam_metrics.health import summarise_health
    from multicam_metrics.summary import summarise

    summary = {**header, "frames": record.frames_present}
    summary.update({k: v for k, v in summarise(record).items() if k != "frames"})
    summary["health"] = summarise_health(record)
    return summary


def run_files(options, node_names: list[str]) -> list[str]:
    """What a run writes in ``options.out_dir`` (relative paths; a folder ends in /)."""
    logs = options.log_dir.relative_to(options.out_dir)
    from multicam_bringup.launcher import LARGE_SEGMENT_MB, SMALL_SEGMENT_MB, profile_file_name

    profiles = [profile_file_name(mb) for mb in (SMALL_SEGMENT_MB, LARGE_SEGMENT_MB)]
    files = [f"{logs}/{name}.log" for name in node_names] + [f"{logs}/{p}" for p in profiles]
    if options.record:
        files.append(f"{options.bag_dir.relative_to(options.out_dir)}/")
    return [*RUN_FILES, *files]


def run_graph(options, domain_id: int | None = None, timeout_s: float | None = None) -> dict:
    """Run one episode through the graph and write the run's files (module docstring).

    Returns:
        The summary (``multicam episode --json`` schema).

    A run with ``frames = 0`` goes on until Ctrl-C / SIGTERM; that stop shuts the graph
    down (the recorder last, so the bag is closed) and the summary is of the frames run.

    Raises:
        RunError: the bag folder exists, a node failed, or the episode timed out.
        KeyboardInterrupt: Ctrl-C / SIGTERM (after every node has been shut down), except
            in a run with ``frames = 0``, which it ends.
    """
    from multicam_bringup.graph import graph_nodes

    if options.record and options.bag_dir.exists():
        raise RunError(
            f"{options.bag_dir} exists; a bag is never overwritten (choose another --out)"
        )
    check_checkpoint(options)
    if timeout_s is None:
        timeout_s = math.inf if options.until_stopped else 60.0 + 0.1 * options.frames
    started = time.monotonic()
    domain_id, origin = choose_domain(domain_id)
    nodes = graph_nodes(options)
    files = run_files(options, [node.name for node in nodes])
    run_info: dict = {"status": "running", "files": files}
    prepare_out_dir(options, run_info)
    try:
        summary = _run_episode(options, nodes, run_info, domain_id, origin, timeout_s, started)
    except RunError as error:
        run_info.update(status="failed", error=str(error))
        raise RunError(f"{error}{_final_status(options, run_info)}") from None
    except KeyboardInterrupt:
        run_info["status"] = "interrupted"
        _final_status(options, run_info)
        raise
    return _write_finished(options, run_info, summary)


def write_results(options, run_info: dict, record=None) -> dict:
    """The summary of a finished episode (from ``record``, its bag already read, or read
    here), written as :func:`run_graph` writes it: ``summary.json``, then ``run.json``
    (``run_info``, status ``finished``).

    Raises:
        RunError: the bag cannot be read, or a file cannot be written.
    """
    return _write_finished(options, run_info, _summary(options, run_info, record))


def _write_finished(options, run_info: dict, summary: dict) -> dict:
    if problem := write_json_file(options.out_dir / "summary.json", summary):
        run_info.update(status="failed", error=problem)
        raise RunError(f"{problem}{_final_status(options, run_info)}")
    run_info["status"] = "finished"
    if note := _final_status(options, run_info):
        raise RunError(f"the run finished, but{note.removeprefix(';')}")
    return summary


def check_checkpoint(options) -> None:
    """Load the checkpoint a learned algorithm will use, before any node starts.

    Raises:
        RunError: a checkpoint for an algorithm that takes none, or one that is missing,
            unreadable, of another algorithm or of another scene (the first line of why).
    """
    from multicam_common.names import LEARNED_ALGORITHMS

    if options.algorithm not in LEARNED_ALGORITHMS:
        if options.checkpoint:
            raise RunError(f"--checkpoint: algorithm {options.algorithm} takes no checkpoint")
        return
    from multicam_policy.checkpoint import CheckpointError, load_checkpoint, shipped_checkpoint_path
    from multicam_sim.config import scene_config_file

    path = options.checkpoint or shipped_checkpoint_path(options.algorithm)
    try:
        load_checkpoint(path, options.algorithm, scene_config_file(options.config_file))
    except CheckpointError as error:
        text = str(error).splitlines()[0]
        head, colon, why = text.partition(": ")
        raise RunError(f"--checkpoint: {head}{colon}{why.split('. ')[0]}") from None


def prepare_out_dir(options, run_info: dict) -> None:
    """Create the output folder and write the first ``run.json`` (status ``running``).

    Raises:
        RunError: ``--out`` or a folder the run writes into is a file, or the folder
            cannot be created or written (nothing is left behind then).
    """
    out = options.out_dir
    for folder in (options.log_dir, out, *out.parents):
        if folder.exists() and not folder.is_dir():
            raise RunError(f"{folder} is a file, not a folder (choose another --out)")
    created = [parent for parent in (out, *out.parents) if not parent.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "run.json", run_info)
    except OSError as error:
        with contextlib.suppress(OSError):
            (out / "run.json").unlink(missing_ok=True)
        for folder in created:  # deepest first: only the empty folders this run made
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise RunError(f"cannot write the output folder {out}: {error.strerror}") from None


def _final_status(options, run_info: dict) -> str:
    """Write the final ``run.json``; '' or a note saying why it could not be written."""
    if problem := write_json_file(options.out_dir / "run.json", run_info):
        return f"; {problem}: it still says running"
    return ""


def _run_episode(options, nodes, run_info, domain_id, origin, timeout_s, started) -> dict:
    """Launch the graph, wait for the episode, shut it down; the summary (run_graph)."""
    from multicam_bringup.launcher import Launcher, LaunchError, lease_domain_id

    with sigterm_as_interrupt(), lease_domain_id(domain_id) as domain:
        print(
            f"multicam run: ROS_DOMAIN_ID={domain} ({origin or 'leased: none was set'}), "
            f"logs in {options.log_dir}",
            file=sys.stderr,
        )
        if options.until_stopped:
            print("multicam run: running until Ctrl-C / SIGTERM", file=sys.stderr)
        if options.foxglove_port is not None:
            print(
                f"multicam run: Foxglove view on ws://127.0.0.1:{options.foxglove_port}",
                file=sys.stderr,
            )
        launcher = Launcher(nodes, domain, options.log_dir)
        run_info["domain_id"] = domain
        try:
            with launcher:
                if options.record:  # the read-back's reader, while this process only waits
                    _import_in_background("multicam_metrics.bags")
                episode_s = launcher.wait_for_episode(timeout_s)
        except LaunchError as error:
            run_info.update(returncodes=launcher.returncodes(), escalations=launcher.escalations)
            raise RunError(f"{error}; every node was shut down") from None
        except KeyboardInterrupt:
            if not options.until_stopped:
                raise
            episode_s = time.monotonic() - started  # the launcher has shut every node down
    run_info.update(
        domain_id=domain,
        mode=options.mode,
        episode_s=episode_s,
        total_s=time.monotonic() - started,
        returncodes=launcher.returncodes(),
        escalations=launcher.escalations,
    )
    _warn_of_unclean_exits(launcher, run_info)
    return _summary(options, run_info)


def _warn_of_unclean_exits(launcher, run_info: dict) -> None:
    """A node that exited with an error (or a signal) after the episode was over: the
    run's data is whole, but a warning line and ``run.json``'s ``unclean_exits`` say who
    and why."""
    if unclean := launcher.unclean_exits():
        for why in unclean.values():
            print(f"multicam run: warning: after the episode, {why}", file=sys.stderr)
        run_info["unclean_exits"] = unclean


def _import_in_background(module: str) -> None:
    """Import ``module`` on a thread of its own (rosbags' type stores: 0.44 s of a run's
    end, after the graph had exited); the import that needs it then finds it loaded, or
    waits for it, and raises what it raised."""
    threading.Thread(target=importlib.import_module, args=(module,), daemon=True).start()


def choose_domain(domain_id: int | None) -> tuple[int | None, str]:
    """``(id, where it came from)``: ``--domain-id``, else ``$ROS_DOMAIN_ID``, else
    ``(None, "")`` (lease a free one).

    Raises:
        RunError: ``ROS_DOMAIN_ID`` is set but not an integer 0..232.
    """
    if domain_id is not None:
        return domain_id, "--domain-id"
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not text:
        return None, ""
    if not text.isdigit() or int(text) > 232:
        raise RunError(f"ROS_DOMAIN_ID={text!r} must be an integer 0..232")
    return int(text), "from the environment"


def _summary(options, run_info: dict, record=None) -> dict:
    """The run summary from the bag (``record``: the bag already read), or from the
    metrics node if there is no usable bag; its ``health`` is the bag's (held frames,
    skipped messages: multicam_metrics.health).

    Raises:
        RunError: the metrics node wrote no summary, or the bag cannot be read.
    """
    from multicam_metrics.health import health_text, summarise_health

    head = {"algorithm": options.algorithm, "seed": options.seed, "frames": options.frames}
    if not options.metrics_path.exists():
        raise RunError(f"the metrics node wrote no {options.metrics_path} (see {options.log_dir})")
    own = json.loads(options.metrics_path.read_text())
    run_info["metrics_node"] = {k: own[k] for k in ("frames_received", "frames_missing")}
    health = None
    if options.record:
        from multicam_metrics.bags import BagError, read_run
        from multicam_metrics.summary import summarise

        try:
            record = read_run(options.bag_dir) if record is None else record
        except BagError as error:
            raise RunError(f"cannot read the run's bag: {error}") from None
        health = summarise_health(record)
        run_info["bag"] = {
            "frames": record.frames_present,
            "complete": record.complete,
            "warnings": record.warnings,
        }
        if health["flagged"]:
            print(f"multicam run: health {health_text(health)}", file=sys.stderr)
        if options.until_stopped and record.frames_present:
            head["frames"] = record.frames_present
        if record.frames_present == head["frames"]:
            from_bag = summarise(record)
            run_info["metrics_node_agrees"] = all(from_bag[k] == own.get(k) for k in SUMMARY_KEYS)
            return {**head, **{k: from_bag[k] for k in SUMMARY_KEYS}, "health": health}
        print(
            f"multicam run: the bag holds {record.frames_present} of {options.frames} frames; "
            "summary from the metrics node",
            file=sys.stderr,
        )
    if "visual" not in own:
        raise RunError(f"no frame reached the metrics node (see {options.log_dir})")
    summary = {**head, "frames": own["frames_received"], **{k: own[k] for k in SUMMARY_KEYS}}
    return summary if health is None else {**summary, "health": health}
