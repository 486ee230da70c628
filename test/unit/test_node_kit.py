"""The node kit without a running graph: the start handshake (multicam_common.ros.readiness:
a node waits until its writers have their readers, says what it waits for, and gives up) and
the publisher check's order (multicam_common.ros.source)."""

from __future__ import annotations

import pytest

from multicam_common.errors import ParameterError
from multicam_common.ros import readiness
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.readiness import Readiness, parse_counts
from multicam_common.ros.source import UNKNOWN_NODE, PublisherCheck


class Publisher:
    def __init__(self, topic_name: str, readers: int = 0) -> None:
        self.topic_name, self.readers = topic_name, readers

    def get_subscription_count(self) -> int:
        return self.readers


class Logger:
    def __init__(self) -> None:
        self.warnings: list[str] = []

    def warning(self, text: str) -> None:
        self.warnings.append(text)


class Node:
    """What Readiness uses of an rclpy node (no timers: the test polls)."""

    def __init__(self, publishers: dict[str, int] | None = None) -> None:
        self.logger, self.publishers = Logger(), publishers or {}

    def get_logger(self) -> Logger:
        return self.logger

    def count_publishers(self, topic: str) -> int:
        return self.publishers.get(topic, 0)


@pytest.fixture
def clock(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(readiness.time, "monotonic", lambda: now[0])
    return now


def test_ready_once_every_writer_has_its_readers_and_on_ready_runs_once(clock):
    metrics, cmd = Publisher("/multicam/metrics"), Publisher("/multicam/camera_1/cmd", 3)
    node, started = Node(), []
    waiting = Readiness(node, readers=[(metrics, 1), (cmd, 3)])
    waiting.wait(lambda: started.append(True), period_s=None)
    assert not waiting.poll() and waiting.missing() == ["/multicam/metrics (0/1 subscribers)"]
    metrics.readers = 1
    assert waiting.poll() and waiting.poll() and started == [True]
    metrics.readers = 0  # once ready, it stays ready
    assert waiting.poll() and started == [True]


def test_the_wait_says_what_it_waits_for_every_five_seconds_and_gives_up_after_its_timeout(
    clock,
):
    node, reasons = Node(), []
    also = ["magnet driver 2 (not ready)"]
    waiting = Readiness(
        node,
        writers=[("/multicam/tissue/points", 1)],
        also=lambda: also,
        timeout_s=lambda: 12.0,
        on_timeout=reasons.append,
    )
    waiting.wait(lambda: None, period_s=None)
    for now in (101.0, 104.9, 105.0, 106.0, 110.0):
        clock[0] = now
        waiting.poll()
    assert (
        node.logger.warnings
        == ["waiting for /multicam/tissue/points (0/1 publishers), magnet driver 2 (not ready)"] * 2
    )
    clock[0] = 112.5
    assert not waiting.poll()
    clock[0] = 130.0
    assert not waiting.poll()
    assert reasons == [node.logger.warnings[0]]  # reported once


def test_wait_counts_parse_relative_and_absolute_topics_and_refuse_anything_else():
    known = ("/multicam/state/image", "/clock")
    assert parse_counts(["state/image=2", "/clock=1", ""], "p", known) == {
        "/multicam/state/image": 2,
        "/clock": 1,
    }
    for entry in ("nowhere=1", "state/image", "state/image=x"):
        with pytest.raises(ParameterError, match="p entry"):
            parse_counts([entry], "p", known)


class Endpoint:
    def __init__(self, gid: bytes, node_name: str) -> None:
        self.endpoint_gid, self.node_namespace, self.node_name = gid, "/multicam", node_name


class GraphNode(Node):
    """What the publisher check asks of an rclpy node: the publishers the graph knows."""

    def __init__(self) -> None:
        super().__init__()
        self.endpoints: list[Endpoint] = []

    def get_publishers_info_by_topic(self, topic: str) -> list[Endpoint]:
        return self.endpoints


SIM, TEACH = bytes([1]) * 16, bytes([2]) * 16


def test_a_publisher_s_held_back_messages_are_taken_in_order_before_its_next_one():
    node = GraphNode()
    check = PublisherCheck(node, "/multicam/sim_node", InputGuard(node), "observation_source")
    check.topics.append("/multicam/tissue/points")
    taken: list[str] = []
    node.endpoints = [Endpoint(SIM, UNKNOWN_NODE)]  # discovery has not named it yet
    check.admit("/multicam/tissue/points", "frame 0", SIM, taken.append)
    assert taken == [] and len(check.pending) == 1
    node.endpoints = [Endpoint(SIM, "sim_node"), Endpoint(TEACH, UNKNOWN_NODE)]
    check.admit("/multicam/tissue/points", "teach 0", TEACH, taken.append)  # still unnamed
    check.admit("/multicam/tissue/points", "frame 1", SIM, taken.append)  # named now
    assert taken == ["frame 0", "frame 1"]  # frame 0 first, not left for the timer
    check.admit("/multicam/tissue/points", "frame 2", SIM, taken.append)
    assert taken == ["frame 0", "frame 1", "frame 2"]
    assert [message for _, message, _, _ in check.pending] == ["teach 0"]
