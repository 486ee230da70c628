"""player: a bag's recorded messages back onto DDS, as recorded (``multicam bag play``).

Publishes the bag's serialised bytes on a :class:`~.bag_publisher.Player` (each topic with
its recorded QoS), paced by :func:`multicam_metrics.bags.playback.pace`, once DDS discovery has
settled (:func:`~multicam_metrics.bags.playback.settle_discovery`). ``ROS_DOMAIN_ID`` and
``ROS_AUTOMATIC_DISCOVERY_RANGE`` come from the environment. Ctrl-C (SIGINT) stops it
between two messages; the node and its context are shut down after.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.signals import SignalHandlerOptions

from multicam_common import topics
from multicam_metrics.bags import BagReader
from multicam_metrics.bags.foxglove_view import FoxgloveView, has_schema
from multicam_metrics.bags.playback import (
    PlaybackError,
    PlayOptions,
    Timeline,
    pace,
    played_topics,
    settle_discovery,
    wait_for_subscribers,
)
from multicam_metrics.nodes.bag_publisher import Player

ACK_TIMEOUT = Duration(seconds=10.0)
_TRANSIENT_LOCAL = "TRANSIENT_LOCAL"


@dataclass
class PlayResult:
    """What a play did: passes over the bag and messages published."""

    passes: int = 0
    messages: int = 0


def play_bag(
    bag_path: Path | str,
    options: PlayOptions,
    *,
    wait_for: Mapping[str, int] | None = None,
    wait_timeout_s: float = 60.0,
    default_qos: bool = False,
    discovery_wait: bool = True,
    foxglove_port: int | None = None,
    progress: Callable[[int, str], Any] | None = None,
    say: Callable[[str], None] = lambda text: None,
    result: PlayResult | None = None,
) -> PlayResult:
    """Play the bag at ``bag_path`` onto DDS (and Foxglove); see the module docstring.

    Args:
        wait_for: topic -> matched subscribers to wait for before the first message.
        discovery_wait: before the first message, wait until the subscribers matched to
            the played topics stand still (and say what was found).
        progress: ``progress(total, description)`` -> a tqdm-like bar (``update``,
            ``close``) for each pass.
        say: one-line status messages (the URL of the Foxglove view, ...).
        result: filled in as it goes (so a caller still has the counts after Ctrl-C).

    Raises:
        BagError: the bag cannot be read.
        PlaybackError: a bad topic, or the subscribers waited for did not come.
        KeyboardInterrupt: Ctrl-C, after everything was shut down.
    """
    result = result if result is not None else PlayResult()
    with BagReader(bag_path) as bag:
        played = played_topics(bag.topics, options)
        published = [*played, *([topics.CLOCK] if options.clock_hz is not None else [])]
        unknown = [name for name in (wait_for or {}) if name not in published]
        if unknown:
            raise PlaybackError(f"--wait-for {', '.join(unknown)}: not a played topic")
        latched = {
            name
            for name in played
            if any(q.durability.name == _TRANSIENT_LOCAL for q in bag.topics[name].offered_qos)
        }
        context = Context()
        # Python's own SIGINT handler: Ctrl-C raises KeyboardInterrupt between two
        # publishes and the finally below shuts down in order.
        rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
        node = view = None
        try:
            node = Player(
                bag.topics,
                played,
                context=context,
                default_qos=default_qos,
                clock=options.clock_hz is not None,
            )
            streamed = set()
            if foxglove_port is not None:
                view = FoxgloveView(foxglove_port)
                say(f"Foxglove view on {view.url}")
                streamed = {t for t in played if has_schema(bag.topics[t].type_name)}
                if len(streamed) < len(played):
                    left_out = ", ".join(t for t in played if t not in streamed)
                    say(f"not streamed to Foxglove (no ros2msg schema): {left_out}")
            if discovery_wait:
                say(settle_discovery(node.matched).text())
            wait_for_subscribers(node.matched, wait_for or {}, wait_timeout_s)

            def publish(topic: str, type_name: str, data: bytes) -> None:
                node.publish(topic, type_name, data)
                if topic in streamed:
                    view.log(topic, type_name, data, latched=topic in latched)
                result.messages += 1
                if bar is not None:
                    bar.update(1)

            total = sum(bag.topics[name].message_count for name in played)
            first_ns = bag.start_ns + round(options.start_offset_s * 1e9)
            while True:
                bar = progress(total, f"pass {result.passes + 1}") if progress else None
                timeline = Timeline(first_ns, time.monotonic(), options.rate)
                try:
                    pace(
                        bag.raw_messages(played),
                        timeline,
                        publish,
                        clock_hz=options.clock_hz,
                        publish_clock=node.publish_clock if node.clock else None,
                    )
                finally:
                    if bar is not None:
                        bar.close()
                result.passes += 1
                if not options.loop:
                    break
            for publisher in node.outputs.values():  # reliable readers get the last ones
                publisher.wait_for_all_acked(ACK_TIMEOUT)
            return result
        finally:
            if view is not None:
                view.close()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=context)
