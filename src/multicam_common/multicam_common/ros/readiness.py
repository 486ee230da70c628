"""The start handshake of a node: wait until its topics have their readers matched.

Control and observation topics are volatile (:mod:`multicam_common.ros.qos`), so a
message published before a reader has matched is lost to it. A node that must not lose
its first message waits with a :class:`Readiness`: until each of its writers has matched
so many readers (and each topic it reads has so many writers, and the node's own extra
conditions hold), saying what it still waits for every :data:`WARN_EVERY_S` seconds.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Iterable, Sequence
from typing import Any

from rclpy.node import Node

from multicam_common import topics
from multicam_common.errors import ParameterError

WARN_EVERY_S = 5.0
POLL_PERIOD_S = 0.05


def parse_counts(entries: Sequence[str], parameter: str, known: Collection[str]) -> dict[str, int]:
    """``["state/image=2", "/clock=1"]`` -> ``{"/multicam/state/image": 2, "/clock": 1}``.

    Raises:
        ParameterError: an entry that is not ``'<topic>=<count>'`` of a ``known`` topic.
    """
    wanted = {}
    for entry in (entry for entry in entries if entry):
        name, _, count = entry.partition("=")
        topic = name if name.startswith("/") else f"{topics.NAMESPACE}/{name}"
        if topic not in known or not count.isdigit():
            raise ParameterError(f"{parameter} entry {entry!r} must be '<topic>=<count>'")
        wanted[topic] = int(count)
    return wanted


def unmatched_readers(subscriptions: dict[str, Any]) -> list[str]:
    """The topics (of ``topic -> subscription``) whose reader has matched no writer yet: a
    writer that has matched the reader may send before the reader has matched it back, and
    the message is lost to it (a :class:`Readiness` ``also`` condition)."""
    return [
        f"{topic} (no writer matched)"
        for topic, s in subscriptions.items()
        if not s.get_publisher_count()
    ]


class Readiness:
    """What a node waits for before it starts (module docstring).

    Args:
        node: the waiting node.
        readers: ``(publisher, count)``: the publisher needs ``count`` matched readers.
        writers: ``(topic, count)``: ``count`` publishers of ``topic`` in the graph.
        also: the node's own conditions: what else is missing, one phrase each.
        timeout_s: how long a wait may take (read at each check: a parameter may change).
        on_timeout: called with ``"waiting for ..."`` once a wait took longer.
    """

    def __init__(
        self,
        node: Node,
        readers: Iterable[tuple[Any, int]] = (),
        writers: Iterable[tuple[str, int]] = (),
        also: Callable[[], list[str]] = list,
        timeout_s: Callable[[], float] | None = None,
        on_timeout: Callable[[str], None] = lambda waiting: None,
    ) -> None:
        self.node = node
        self.readers, self.writers, self.also = list(readers), list(writers), also
        self.timeout_s, self.on_timeout = timeout_s, on_timeout
        self.ready = self.timed_out = False
        self.since = self.warned_at = time.monotonic()
        self._timer = None
        self._on_ready: Callable[[], None] = lambda: None

    def missing(self) -> list[str]:
        """What is not there yet, e.g. ``"/multicam/metrics (0/1 subscribers)"``."""
        missing = [
            f"{publisher.topic_name} ({matched}/{count} subscribers)"
            for publisher, count in self.readers
            if (matched := publisher.get_subscription_count()) < count
        ]
        missing += [
            f"{topic} ({found}/{count} publishers)"
            for topic, count in self.writers
            if (found := self.node.count_publishers(topic)) < count
        ]
        return missing + self.also()

    def wait(self, on_ready: Callable[[], None], period_s: float | None = POLL_PERIOD_S) -> None:
        """Wait (again) and call ``on_ready()`` once all is there; check every ``period_s``
        (None: the caller calls :meth:`poll`)."""
        self.ready = self.timed_out = False
        self.since = self.warned_at = time.monotonic()
        self._on_ready = on_ready
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        if period_s is not None:
            self._timer = self.node.create_timer(period_s, self.poll)

    def poll(self) -> bool:
        """Check now: True once ready (``on_ready`` called the first time)."""
        if self.ready:
            return True
        missing = self.missing()
        now = time.monotonic()
        if not missing:
            self.ready = True
            if self._timer is not None:
                self._timer.cancel()
            self._on_ready()
            return True
        waiting = "waiting for " + ", ".join(missing)
        overdue = self.timeout_s is not None and now - self.since > self.timeout_s()
        if overdue and not self.timed_out:  # reported once; the timer stops
            self.timed_out = True
            if self._timer is not None:
                self._timer.cancel()
            self.on_timeout(waiting)
        elif now - self.warned_at >= WARN_EVERY_S:
            self.warned_at = now
            self.node.get_logger().warning(waiting)
        return False
