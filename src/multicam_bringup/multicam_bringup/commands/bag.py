"""``multicam bag info|play BAG``: inspect and replay rosbag2 / MCAP bags without a ROS install.

``info`` describes a bag like ``ros2 bag info`` (storage, duration, start / end, counts,
per-topic type, count and offered QoS) plus the episode (algorithm, seed, frames, mode)
and whether the bag was closed; a bag left by a SIGKILLed recorder is reported as "not
closed" with what can still be read. ``play`` publishes the recorded serialised messages
over DDS (see :mod:`multicam_metrics.nodes.player`). A bad bag or option is one line on
stderr and exit code 2, never a traceback. Docs: docs/recording.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from multicam_bringup.commands.common import add_foxglove_argument, input_errors_named
from multicam_common.errors import EXIT_INTERRUPTED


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

    play = commands.add_parser(
        "play",
        help="publish a bag's recorded messages over DDS, paced by their receive times",
        description="Publish the recorded serialised messages with their recorded QoS, "
        "paced by the recorded receive times, on $ROS_DOMAIN_ID (localhost discovery "
        "unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise). Ctrl-C stops it.",
    )
    play.add_argument("bag", type=Path, metavar="BAG", help="rosbag2 directory")
    play.add_argument("--rate", type=float, default=1.0, help="speed factor (default: %(default)s)")
    play.add_argument(
        "--topics", nargs="+", default=None, metavar="TOPIC", help="play only these topics"
    )
    play.add_argument(
        "--start-offset",
        type=float,
        default=0.0,
        metavar="S",
        help="start this many seconds into the bag (default: %(default)s)",
    )
    play.add_argument("--loop", action="store_true", help="play again from the start, until Ctrl-C")
    play.add_argument(
        "--clock",
        type=float,
        nargs="?",
        const=40.0,
        default=None,
        metavar="HZ",
        help="publish /clock with the playback time (recorded receive time) at HZ "
        "(default 40) for use_sim_time nodes; the bag's own /clock is then not played",
    )
    play.add_argument(
        "--default-qos",
        action="store_true",
        help="publish every topic with the default QoS (reliable, keep-last 10, volatile) "
        "instead of its recorded one",
    )
    play.add_argument(
        "--wait-for",
        action="append",
        default=[],
        metavar="TOPIC[=N]",
        help="before the first message, wait until TOPIC has N (default 1) subscribers "
        "(repeatable)",
    )
    play.add_argument(
        "--no-discovery-wait",
        action="store_true",
        help="start at once; by default the first message waits until the subscribers "
        "matched to the played topics have stood still for 3.5 s (at most 10 s), so readers "
        "already running miss nothing (it says what it found)",
    )
    play.add_argument(
        "--wait-timeout",
        type=float,
        default=60.0,
        metavar="S",
        help="give up waiting for --wait-for subscribers after S seconds (default: %(default)s)",
    )
    add_foxglove_argument(play, "what is played")
    play.set_defaults(func=run_play)


def run_info(args: argparse.Namespace) -> int:
    """``multicam bag info``."""
    from tqdm import tqdm

    from multicam_metrics.bags.info import describe_bag, format_summary

    def progress(total: int) -> tqdm:
        return tqdm(total=total, desc="counting frames", unit="msg", file=sys.stderr, leave=False)

    with input_errors_named():
        summary = describe_bag(args.bag, progress=progress)
    if args.json:
        print(json.dumps(summary.to_json(), indent=2))
    else:
        print(format_summary(summary))
    return 0


def parse_wait_for(entries: list[str]) -> dict[str, int]:
    """``["/t", "/u=2"]`` -> ``{"/t": 1, "/u": 2}``.

    Raises:
        ValueError: a count that is not a positive integer (names the entry).
    """
    wanted = {}
    for entry in entries:
        topic, _, count = entry.partition("=")
        try:
            number = int(count) if count else 1
        except ValueError:
            number = 0
        if not topic or number < 1:
            raise ValueError(f"--wait-for {entry!r}: expected TOPIC or TOPIC=N with N >= 1")
        wanted[topic] = number
    return wanted


def run_play(args: argparse.Namespace) -> int:
    """``multicam bag play``."""
    from tqdm import tqdm

    from multicam_metrics.bags.playback import PlayOptions

    with input_errors_named():
        options = PlayOptions(
            rate=args.rate,
            topics=tuple(args.topics) if args.topics else None,
            start_offset_s=args.start_offset,
            loop=args.loop,
            clock_hz=args.clock,
        )
        wait_for = parse_wait_for(args.wait_for)

    def say(text: str) -> None:
        tqdm.write(f"multicam bag play: {text}", file=sys.stderr)

    def progress(total: int, description: str) -> tqdm:
        return tqdm(total=total, desc=description, unit="msg", file=sys.stderr)

    from multicam_bringup.launcher import this_process_on_the_graph_s_dds

    with this_process_on_the_graph_s_dds() as (domain, discovery):
        say(f"ROS_DOMAIN_ID={domain}, discovery range {discovery}")
        from multicam_metrics.nodes.player import PlayResult, play_bag

        result = PlayResult()
        try:
            play_bag(
                args.bag,
                options,
                wait_for=wait_for,
                wait_timeout_s=args.wait_timeout,
                default_qos=args.default_qos,
                discovery_wait=not args.no_discovery_wait,
                foxglove_port=args.foxglove,
                progress=progress,
                say=say,
                result=result,
            )
        except KeyboardInterrupt:
            say(f"stopped by Ctrl-C after {result.messages} messages; player shut down")
            return EXIT_INTERRUPTED
    say(f"played {result.messages} messages in {result.passes} pass(es)")
    return 0
