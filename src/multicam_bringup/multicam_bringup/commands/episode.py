"""``multicam episode``: one in-process episode, no ROS; prints a table, writes JSON."""

from __future__ import annotations

import argparse

from multicam_bringup.commands.common import (
    add_episode_arguments,
    input_errors_named,
    planner_settings_text,
    summary_table,
)
from multicam_bringup.runs import episode_summary
from multicam_common.files import write_json


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "episode",
        help="run one in-process episode (no ROS) and report its metrics",
        description="Run one algorithm on one surgical sequence in-process and report the "
        "per-frame means of the visual and motion metrics.",
    )
    add_episode_arguments(parser)
    parser.add_argument("--json", default=None, metavar="FILE", help="write the summary JSON here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from multicam_policy.algorithms import make_policy
    from multicam_policy.planner import parse_settings
    from multicam_sim.episode import run_episode

    with input_errors_named():
        settings = parse_settings(planner_settings_text(args))
        policy = make_policy(
            args.algorithm, args.seed, checkpoint=args.checkpoint, planner_settings=settings
        )
        record = run_episode(policy, args.seed, args.frames, progress=not args.quiet)
    summary = episode_summary(record, algorithm=args.algorithm, seed=args.seed)
    print(summary_table(summary))
    if args.json:
        print(f"wrote {write_json(args.json, summary)}")
    return 0
