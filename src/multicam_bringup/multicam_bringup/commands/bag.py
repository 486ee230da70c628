"""``multicam bag info BAG``: inspect and replay rosbag2 / MCAP bags without a ROS install.

``info`` describes a bag like ``ros2 bag info`` (storage, duration, start / end, counts,
per-topic type, count and offered QoS) plus the episode (algorithm, seed, frames, mode)
and whether the bag was closed; a bag left by a SIGKILLed recorder is reported as "not
closed" with what can still be read. A bad bag is one line on stderr and exit code 2,
never a traceback. Docs: docs/recording.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_ERROR = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``bag`` with its ``info`` and ``play`` sub-commands."""
    parser = subparsers.add_parser(
        "bag",
        help="inspect (info) and replay (play) recorded bags",
        description=__doc__.split("\n\n")[0],
    )
    commands = parser.add_subparsers(dest="bag_command", metavar="SUBCOMMAND", required=True)

    info = commands.add_parser(
        "info", help="what a bag holds: topics, counts, QoS, duration, episode, closed or not"
    )
    info.add_argument("bag", type=Path, metavar="BAG", help="rosbag2 directory")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=run_info)



def run_info(args: argparse.Namespace) -> int:
    """``multicam bag info``."""
    from multicam_metrics import bagio
    from multicam_metrics.baginfo import describe_bag, format_summary

    try:
        summary = describe_bag(args.bag)
    except (bagio.BagError, ValueError) as error:
        print(f"multicam bag info: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    if args.json:
        print(json.dumps(summary.to_json(), indent=2))
    else:
        print(format_summary(summary))
    return 0
