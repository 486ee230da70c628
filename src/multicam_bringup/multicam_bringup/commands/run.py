"""``multicam run``: the episode through the ROS 2 graph, every node its own process.

Leaves in ``--out DIR``: ``bag/`` (the recorder's rosbag2 / MCAP bag), ``summary.json``
(the schema of ``multicam episode --json``, computed from the bag), ``metrics.json``
(the metrics node's own summary), ``sim_stats.json`` (late / missing positions,
missed ticks), ``run.json`` (``status``: ``running`` while the graph runs, then
``finished``, ``failed`` with the ``error``, or ``interrupted``; domain id, wall time,
exit codes, and ``files``: everything the run wrote, listed before the graph starts) and
``logs/<node>.log`` (:func:`multicam_bringup.runs.run_graph`). ``--overwrite`` deletes
exactly the files a previous run's ``run.json`` lists, nothing else.

Everything that can be checked before a node starts is: the output folder (a folder, or
creatable, and writable), the bag folder (it must not exist) and the checkpoint of a
learned algorithm. A failure is one line on stderr and exit status 2.

The ROS domain: ``--domain-id``, else ``ROS_DOMAIN_ID`` from the environment (where a
user's actuation stack is), else a free one leased for the run; the choice is printed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from multicam_bringup.commands.common import (
    add_episode_arguments,
    add_foxglove_argument,
    add_mode_argument,
    planner_settings_text,
    summary_table,
)
from multicam_bringup.runs import RunError, run_graph
from multicam_common.errors import EXIT_INTERRUPTED
from multicam_common.names import ALGORITHMS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run one episode through the ROS 2 node graph and record it",
        description="Start the sim, three magnet drivers, the policy, the metrics node and the "
        "recorder as separate processes on a localhost-only ROS domain, run one episode, shut "
        "everything down, and write DIR/bag/ and DIR/summary.json.",
    )
    add_episode_arguments(parser)
    add_mode_argument(
        parser,
        "lockstep: deterministic, equals `multicam episode`; realtime: 30 Hz "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--driver-backend",
        choices=("sim", "bridge", "ros2_control"),
        default="sim",
        help="magnet driver backend; bridge needs an actuation stack answering "
        "camera_i/magnet/setpoint, ros2_control a ros2_control stack (controllers and "
        "/joint_states; docs/magnet_driver.md) (default: %(default)s)",
    )
    parser.add_argument(
        "--driver-params",
        default="",
        metavar="YAML",
        help="a ROS parameters file for the three magnet drivers (e.g. their ros2_control "
        "joints and controllers: docs/magnet_driver.md)",
    )
    parser.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID if set, else a free one; "
        "printed)",
    )
    parser.add_argument(
        "--compose",
        action="store_true",
        help="run the sim, the three drivers and the policy in one process (one executor; "
        "the same topics and results, a faster lockstep loop on few cores: "
        "docs/performance.md); the recorder, the metrics node and the drivers' lifecycle manager "
        "stay separate",
    )
    parser.add_argument("--config", default="", metavar="YAML", help="SceneConfig overrides")
    parser.add_argument(
        "--timeout",
        type=float,
        default=None,
        metavar="S",
        help="give up after this many seconds (default: 60 s + 0.1 s a frame)",
    )
    parser.add_argument(
        "--out", required=True, metavar="DIR", help="output folder (its bag/ must not exist)"
    )
    add_foxglove_argument(parser, "the running graph's topics (a live view node)")
    parser.add_argument(
        "--beside",
        nargs="+",
        default=[],
        metavar="ALGO",
        choices=ALGORITHMS,
        help="then run these algorithms in-process on the same sequence (equal to a lockstep "
        "graph run), print them beside this run and draw DIR/overview.png",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="first delete what a previous run wrote in DIR (the files its run.json lists)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from multicam_bringup.graph import RunOptions

    try:
        options = RunOptions(
            out_dir=Path(args.out),
            algorithm=args.algorithm,
            seed=args.seed,
            frames=1000 if args.frames is None else args.frames,
            mode=args.mode,
            driver_backend=args.driver_backend,
            checkpoint=args.checkpoint or "",
            planner_settings=planner_settings_text(args),
            config_file=str(Path(args.config).resolve()) if args.config else "",
            compose=args.compose,
            foxglove_port=args.foxglove,
            driver_parameters=str(Path(args.driver_params).resolve()) if args.driver_params else "",
        )
        check_planner_settings(options)
        if args.overwrite:
            remove_previous_run(options)
        summary = run_graph(options, args.domain_id, args.timeout)
    except KeyboardInterrupt:
        print("multicam run: interrupted; every node was shut down", file=sys.stderr)
        return EXIT_INTERRUPTED
    if options.until_stopped:
        print(f"multicam run: stopped after {summary['frames']} frames", file=sys.stderr)
    print(summary_table(summary))
    print(f"wrote {options.out_dir / 'summary.json'} and {options.bag_dir}")
    if args.beside and options.record:
        from multicam_bringup.overview import overview

        picture = options.out_dir / "overview.png"
        print(
            overview(
                options.bag_dir,
                options.algorithm,
                args.beside,
                options.seed,
                summary["frames"],
                options.config_file,
                picture,
            )
        )
        print(f"wrote {picture}")
    return 0


def check_planner_settings(options) -> None:
    """Refuse bad ``--planner-set`` pairs before any node starts (GraphOptionsError)."""
    from multicam_bringup.graph import GraphOptionsError
    from multicam_common.names import PLANNER_ALGORITHMS
    from multicam_policy.planner_config import PlannerConfig, PlannerConfigError, parse_settings

    if not options.planner_settings:
        return
    if options.algorithm not in PLANNER_ALGORITHMS:
        raise GraphOptionsError(f"--planner-set is for the planner, not {options.algorithm}")
    try:
        PlannerConfig().with_overrides(parse_settings(options.planner_settings))
    except PlannerConfigError as error:
        raise GraphOptionsError(str(error)) from None


def remove_previous_run(options) -> None:
    """Delete what an earlier ``multicam run`` wrote in ``options.out_dir``: the files
    its ``run.json`` lists, and nothing else (a folder it made goes only once empty).

    Raises:
        RunError: DIR holds a bag that no ``run.json`` lists (not ours to delete).
    """
    out = options.out_dir
    manifest = out / "run.json"
    listed: list[str] = []
    if manifest.is_file():
        try:
            listed = list(json.loads(manifest.read_text()).get("files", []))
        except (json.JSONDecodeError, AttributeError, TypeError):
            listed = []
    if options.bag_dir.exists() and f"{options.bag_dir.relative_to(out)}/" not in listed:
        raise RunError(
            f"{options.bag_dir} was not written by a multicam run listed in {manifest}; "
            "not deleting it (choose another --out or remove it yourself)"
        )
    for name in sorted(listed, key=lambda n: n != "run.json"):  # the manifest last
        path = out / name
        if name.endswith("/") and path.is_dir():
            shutil.rmtree(path)
        elif path.is_file() and name != "run.json":
            path.unlink()
    for folder in {(out / name).parent for name in listed} - {out}:
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    manifest.unlink(missing_ok=True)
