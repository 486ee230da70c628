"""player: a bag's recorded messages back onto DDS, as recorded (``multicam bag play``).

Publishes the serialised bytes read from the bag (``Publisher.publish(bytes)``: rclpy
hands them to the middleware as they are, nothing is decoded or re-encoded) on publishers
with each topic's recorded offered QoS (or the default profile: reliable, keep-last 10,
volatile), paced by :func:`multicam_metrics.bags.playback.pace`, once DDS discovery has settled
(:func:`~multicam_metrics.bags.playback.settle_discovery`; ``discovery_wait=False`` skips it).
``ROS_DOMAIN_ID`` and
``ROS_AUTOMATIC_DISCOVERY_RANGE`` come from the environment. Ctrl-C (SIGINT) stops it
between two messages; the node and its context are shut down on the way out.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosbags.interfaces import Qos
from rosgraph_msgs.msg import Clock

from multicam_common import topics
from multicam_common.units import NANOSECONDS_PER_SECOND
from multicam_metrics.bags import BagReader, TopicInfo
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
from multicam_metrics.nodes.recorder import message_class

DEFAULT_QOS = QoSProfile(depth=10)  # reliable, keep-last 10, volatile: what `ros2 topic` uses
CLOCK_QOS = QoSProfile(depth=1)
ACK_TIMEOUT = Duration(seconds=10.0)
_TRANSIENT_LOCAL = "TRANSIENT_LOCAL"


def rclpy_qos(offered: Sequence[Qos]) -> QoSProfile:
    """The publisher profile for a topic recorded with the ``offered`` profiles.

    Reliability, durability, history and depth are taken over when every recording
    publisher offered the same (deadline, lifespan and liveliness stay at their defaults;
    the graph sets none); otherwise, or with none recorded, :data:`DEFAULT_QOS`.
    """
    kinds = {(q.reliability.name, q.durability.name, q.history.name, q.depth) for q in offered}
    if len(kinds) != 1:
        return DEFAULT_QOS
    reliability, durability, history, depth = kinds.pop()

    def member(enum: Any, name: str) -> Any:
        return enum.__members__.get(name, enum.SYSTEM_DEFAULT)

    history_policy = member(HistoryPolicy, history)
    return QoSProfile(
        reliability=member(ReliabilityPolicy, reliability),
        durability=member(DurabilityPolicy, durability),
        history=history_policy,
        depth=max(int(depth), 1),
    )


class Player(Node):
    """One publisher per played topic (and /clock with a clock rate)."""

    def __init__(
        self,
        bag_topics: Mapping[str, TopicInfo],
        played: Sequence[str],
        *,
        context: Context,
        default_qos: bool = False,
        clock: bool = False,
    ) -> None:
        super().__init__("bag_player", namespace=topics.NAMESPACE, context=context)
        self.outputs = {}
        for name in played:
            info = bag_topics[name]
            profile = DEFAULT_QOS if default_qos else rclpy_qos(info.offered_qos)
            try:
                kind = message_class(info.type_name)
            except (ImportError, AttributeError, ValueError):
                raise PlaybackError(
                    f"{name}: message type {info.type_name!r} is not installed here "
                    "(leave the topic out with --topics)"
                ) from None
            self.outputs[name] = self.create_publisher(kind, name, profile)
        self.clock = self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS) if clock else None

    def publish(self, topic: str, type_name: str, data: bytes) -> None:
        self.outputs[topic].publish(data)

    def publish_clock(self, nanoseconds: int) -> None:
        seconds, rest = divmod(nanoseconds, NANOSECONDS_PER_SECOND)
        self.clock.publish(Clock(clock=Time(sec=seconds, nanosec=rest)))

    def matched(self) -> dict[str, int]:
        """Matched subscribers of every played topic (and /clock with a clock)."""
        counts = {topic: p.get_subscription_count() for topic, p in self.outputs.items()}
        if self.clock is not None:
            counts[topics.CLOCK] = self.clock.get_subscription_count()
        return counts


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
