"""Replaying a bag in time: which messages, when, and the clock (``multicam bag play``).

No rclpy: :func:`pace` is handed a ``publish`` callable (the player node's, and the
Foxglove view's) and publishes every message of a bag at the wall time its recorded
receive time falls due, scaled by ``rate``, starting ``start_offset_s`` into the bag.
With a clock rate it also calls ``publish_clock`` with the playback time (the recorded
receive time now being played) at that rate, for ``use_sim_time`` nodes. Before the first
message, :func:`settle_discovery` waits until DDS discovery has settled (the subscribers
matched to the played topics stopped changing), so a reader that is already running
misses nothing. Docs: docs/recording.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from multicam_common import topics
from multicam_metrics.bags import TopicInfo
from multicam_metrics.errors import MulticamMetricsError

RawMessage = tuple[str, str, int, bytes]  # topic, type, receive time ns, CDR bytes
# A participant already running announces itself every 3 s (Fast DDS's default period),
# and does not always answer a newcomer's first announcements at once (a reader was seen
# to match 0.06-2.8 s after the player started): the readers already running have all
# matched once the counts stood still for longer than that period.
DISCOVERY_SETTLE_S = 3.5
DISCOVERY_TIMEOUT_S = 10.0


class PlaybackError(MulticamMetricsError, ValueError):
    """A bad play option (the message names it) or a topic the bag does not hold."""


@dataclass(frozen=True)
class PlayOptions:
    """How to play a bag.

    Attributes:
        rate: speed factor on the recorded receive times (2: twice as fast).
        topics: play only these topics (None: all).
        start_offset_s: skip the first this many seconds of the bag.
        loop: play again from the start when the end is reached.
        clock_hz: publish ``/clock`` with the playback time at this rate (None: not).
    """

    rate: float = 1.0
    topics: tuple[str, ...] | None = None
    start_offset_s: float = 0.0
    loop: bool = False
    clock_hz: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise PlaybackError(f"rate={self.rate!r} must be a number > 0")
        if not (math.isfinite(self.start_offset_s) and self.start_offset_s >= 0):
            raise PlaybackError(f"start_offset_s={self.start_offset_s!r} must be >= 0")
        if self.clock_hz is not None and not (
            math.isfinite(self.clock_hz) and 0 < self.clock_hz <= 10_000
        ):
            raise PlaybackError(f"clock_hz={self.clock_hz!r} must be in (0, 10000]")


def played_topics(bag_topics: Mapping[str, TopicInfo], options: PlayOptions) -> list[str]:
    """The topics to publish, in the bag's order.

    With ``clock_hz`` the bag's own ``/clock`` is left out: the player's clock replaces it
    (two clocks on one topic would jump between time bases).

    Raises:
        PlaybackError: a requested topic is not in the bag (names it and the bag's topics).
    """
    if options.topics is not None:
        unknown = [name for name in options.topics if name not in bag_topics]
        if unknown:
            raise PlaybackError(
                f"not in the bag: {', '.join(unknown)} (it has {', '.join(bag_topics)})"
            )
    chosen = [name for name in bag_topics if options.topics is None or name in options.topics]
    if options.clock_hz is not None:
        chosen = [name for name in chosen if name != topics.CLOCK]
    return chosen


@dataclass(frozen=True)
class Timeline:
    """Recorded receive time <-> wall time of one pass over the bag.

    ``first_ns`` (the bag's start plus the start offset) is played at ``wall_start_s``;
    later receive times follow at ``1 / rate`` of their recorded spacing.
    """

    first_ns: int
    wall_start_s: float
    rate: float

    def due_s(self, log_ns: int) -> float:
        """The wall time at which a message received at ``log_ns`` is published."""
        return self.wall_start_s + (log_ns - self.first_ns) / 1e9 / self.rate

    def bag_time_ns(self, wall_s: float) -> int:
        """The recorded time being played at wall time ``wall_s``."""
        return self.first_ns + round((wall_s - self.wall_start_s) * self.rate * 1e9)


def pace(
    messages: Iterable[RawMessage],
    timeline: Timeline,
    publish: Callable[[str, str, bytes], None],
    *,
    clock_hz: float | None = None,
    publish_clock: Callable[[int], None] | None = None,
    now: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Publish each message (receive time >= ``timeline.first_ns``) when it falls due.

    Between messages, with ``clock_hz``, ``publish_clock(bag time ns)`` is called every
    ``1 / clock_hz`` s of wall time, starting at ``timeline.wall_start_s``. A slow
    ``publish`` (back-pressure from a reliable reader) delays what follows, never drops it.

    Returns:
        The number of messages published.
    """
    period = None if clock_hz is None or publish_clock is None else 1.0 / clock_hz
    next_tick = timeline.wall_start_s if period is not None else math.inf
    count = 0
    for topic, type_name, log_ns, data in messages:
        if log_ns < timeline.first_ns:
            continue
        due = timeline.due_s(log_ns)
        while True:
            current = now()
            if next_tick <= min(due, current):
                publish_clock(timeline.bag_time_ns(next_tick))
                next_tick += period * (math.floor((current - next_tick) / period) + 1)
                continue  # ticks missed while a publish blocked are skipped, not bunched
            if current >= due:
                break
            sleep(min(due, next_tick) - current)
        publish(topic, type_name, data)
        count += 1
    return count


@dataclass(frozen=True)
class Discovery:
    """What :func:`settle_discovery` saw: how long it waited, the matched subscribers of
    each played topic, and whether they stood still for the settle time (or it timed out)."""

    waited_s: float
    subscribers: dict[str, int]
    settled: bool

    def text(self) -> str:
        """``waited 2.1 s for DDS discovery: 2 subscribers of /t, 1 of /u; none on 14 others``."""
        matched = {topic: n for topic, n in self.subscribers.items() if n}
        if not matched:
            found = "no subscriber on any played topic"
        else:
            first, *others = matched.items()
            parts = [f"{first[1]} subscriber{'s' if first[1] != 1 else ''} of {first[0]}"]
            parts += [f"{n} of {topic}" for topic, n in others]
            unmatched = len(self.subscribers) - len(matched)
            found = ", ".join(parts) + (f"; none on {unmatched} others" if unmatched else "")
        how = "" if self.settled else f" (still changing after {self.waited_s:.0f} s: going on)"
        return f"waited {self.waited_s:.1f} s for DDS discovery{how}: {found}"


def settle_discovery(
    subscribers: Callable[[], dict[str, int]],
    settle_s: float = DISCOVERY_SETTLE_S,
    timeout_s: float = DISCOVERY_TIMEOUT_S,
    now: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> Discovery:
    """Wait until ``subscribers()`` (topic -> matched readers) has not changed for
    ``settle_s``, at most ``timeout_s``."""
    started = now()
    last, since = subscribers(), started
    while True:
        current_s = now()
        if current_s - since >= settle_s or current_s - started >= timeout_s:
            return Discovery(current_s - started, last, current_s - since >= settle_s)
        sleep(min(0.05, settle_s))
        counts = subscribers()
        if counts != last:
            last, since = counts, now()


def wait_for_subscribers(
    subscribers: Callable[[], dict[str, int]],
    wanted: Mapping[str, int],
    timeout_s: float,
    now: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> None:
    """Wait until each topic in ``wanted`` has that many matched subscribers.

    Raises:
        PlaybackError: not within ``timeout_s`` (names each topic short of them).
    """
    deadline = now() + timeout_s
    while True:
        counts = subscribers()
        short = [
            f"{topic} ({counts.get(topic, 0)}/{count} subscribers)"
            for topic, count in wanted.items()
            if counts.get(topic, 0) < count
        ]
        if not short:
            return
        if now() > deadline:
            raise PlaybackError(f"no subscribers after {timeout_s:g} s: {', '.join(short)}")
        sleep(0.05)
