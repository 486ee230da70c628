"""`multicam bag play` over real DDS: an outside node with default QoS gets what was recorded.

The bag is a real 120-frame graph run; the player is the real command in its own process
group (as a terminal starts it); the outside node is a plain rclpy node in this process.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2

from multicam_bringup.cli import main
from multicam_bringup.launcher import PROFILE_VARIABLES
from multicam_common import topics
from multicam_metrics import bags
from multicam_metrics.bags.playback import (
    DISCOVERY_SETTLE_S,
    DISCOVERY_TIMEOUT_S,
    PlaybackError,
    PlayOptions,
    Timeline,
    pace,
    played_topics,
    settle_discovery,
)
from multicam_metrics.nodes.bag_publisher import DEFAULT_QOS, rclpy_qos

from helpers.commands import MULTICAM
from helpers.driver_probe import node_env


def play_command(bag: Path, *arguments: str) -> list[str]:
    return [*MULTICAM, "bag", "play", str(bag), *arguments]


def start_player(bag: Path, domain_id: int, log: Path, *arguments: str) -> subprocess.Popen:
    """The player as a terminal starts it: its own process group, SIGINT at its default."""
    with log.open("w") as handle:
        return subprocess.Popen(
            play_command(bag, *arguments),
            env=node_env(domain_id),
            stdout=handle,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


class Outside:
    """A plain node with default QoS (reliable, keep-last ``depth`` = 10, volatile)."""

    def __init__(self, domain_id: int, depth: int = 10) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("outside", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stamps: list[int] = []
        self.raw: list[bytes] = []
        self.clock_ns: list[int] = []
        self.node.create_subscription(PointCloud2, topics.TISSUE_POINTS, self.on_cloud, depth)
        self.node.create_subscription(
            PointCloud2, topics.TISSUE_POINTS, self.raw.append, depth, raw=True
        )
        self.node.create_subscription(Clock, topics.CLOCK, self.on_clock, 10)

    def on_cloud(self, message: PointCloud2) -> None:
        self.stamps.append(message.header.stamp.sec * 10**9 + message.header.stamp.nanosec)

    def on_clock(self, message: Clock) -> None:
        self.clock_ns.append(message.clock.sec * 10**9 + message.clock.nanosec)

    def spin_until(self, condition, timeout_s: float = 120.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not condition():
            self.executor.spin_once(timeout_sec=0.05)
        return condition()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def play_to(
    outside: Outside, clouds: int, bag: Path, domain_id: int, log: Path, *arguments: str
) -> None:
    """Play ``bag`` until ``outside`` has ``clouds`` clouds (raw and decoded); the player
    must then end by itself with status 0."""
    # two subscriptions of the outside node (decoded and raw) read the cloud
    player = start_player(bag, domain_id, log, *arguments, f"--wait-for={topics.TISSUE_POINTS}=2")
    try:
        got = outside.spin_until(
            lambda: len(outside.stamps) >= clouds and len(outside.raw) >= clouds
        )
        assert got, (len(outside.stamps), len(outside.raw), log.read_text()[-2000:])
        assert player.wait(timeout=120) == 0, log.read_text()[-2000:]
    finally:
        if player.poll() is None:
            player.kill()
    outside.executor.spin_once(timeout_sec=0.5)  # nothing more comes


@pytest.fixture
def outside(ros_domain_id: int):
    node = Outside(ros_domain_id)
    yield node
    node.close()


@pytest.fixture
def deep_outside(ros_domain_id: int):
    """Keep-last 200: a replay faster than recorded never overruns this reader's history
    (a keep-last 10 reader on a loaded machine can lose the oldest, as it would live)."""
    node = Outside(ros_domain_id, depth=200)
    yield node
    node.close()


def recorded(bag: Path, topic: str) -> list[tuple[int, bytes]]:
    """(receive time, bytes) of every recorded message of ``topic``."""
    with bags.BagReader(bag) as reader:
        return [(log_ns, raw) for _, _, log_ns, raw in reader.raw_messages([topic])]


def test_an_outside_node_with_default_qos_receives_every_recorded_cloud_as_recorded(
    graph_run_120, outside, ros_domain_id, tmp_path
):
    bag = graph_run_120 / "bag"
    clouds = recorded(bag, topics.TISSUE_POINTS)
    assert len(clouds) == 120
    # The lockstep run was recorded at up to ~200 frames/s; played at a quarter of that
    # pace, a keep-last 10 reader on a loaded machine keeps up (at full pace it can be
    # overrun and lose the oldest clouds, as it would live).
    play_to(outside, 120, bag, ros_domain_id, tmp_path / "play.log", "--rate", "0.25")
    expected_stamps = [bags.header_stamp_ns(topics.TISSUE_POINTS, raw) for _, raw in clouds]
    assert outside.stamps == expected_stamps == [round(f * 1e9 / 30) for f in range(120)]
    assert outside.raw == [raw for _, raw in clouds]  # the recorded bytes, not re-serialised
    assert "played" in (tmp_path / "play.log").read_text()


def test_bag_play_into_a_reader_already_running_loses_nothing_by_default(
    graph_run_120, deep_outside, ros_domain_id, tmp_path
):
    outside = deep_outside  # subscribed before the player starts; no --wait-for
    bag = graph_run_120 / "bag"
    log = tmp_path / "play.log"
    player = start_player(bag, ros_domain_id, log, "--rate", "4")
    try:
        assert outside.spin_until(lambda: len(outside.stamps) >= 120), log.read_text()[-2000:]
        assert player.wait(timeout=120) == 0, log.read_text()[-2000:]
    finally:
        if player.poll() is None:
            player.kill()
    assert outside.stamps == [round(frame * 1e9 / 30) for frame in range(120)]  # 120 of 120
    text = log.read_text()
    # It says what it waited for: the outside node's two cloud readers and its clock reader.
    assert f"for DDS discovery: 2 subscribers of {topics.TISSUE_POINTS}" in text, text
    assert f"1 of {topics.CLOCK}" in text


def test_discovery_settles_when_the_matched_readers_stand_still():
    wall = [0.0]

    def sleep(seconds: float) -> None:
        wall[0] += seconds

    def matched() -> dict[str, int]:  # a reader that matches 1.7 s after the start
        return {topics.TISSUE_POINTS: int(wall[0] >= 1.7), topics.REWARD: 0}

    found = settle_discovery(matched, now=lambda: wall[0], sleep=sleep)
    assert found.settled and found.subscribers == {topics.TISSUE_POINTS: 1, topics.REWARD: 0}
    assert found.waited_s == pytest.approx(1.7 + DISCOVERY_SETTLE_S, abs=0.06)
    assert found.text().endswith(f"1 subscriber of {topics.TISSUE_POINTS}; none on 1 others")
    wall[0] = 0.0
    restless = settle_discovery(lambda: {"/t": int(wall[0] * 10)}, now=lambda: wall[0], sleep=sleep)
    assert not restless.settled and restless.waited_s == pytest.approx(DISCOVERY_TIMEOUT_S, 0.01)


def test_clock_and_start_offset_publish_the_playback_time_and_skip_the_start(
    graph_run_120, deep_outside, ros_domain_id, tmp_path
):
    outside = deep_outside
    bag = graph_run_120 / "bag"
    clouds = recorded(bag, topics.TISSUE_POINTS)
    with bags.BagReader(bag) as reader:
        start_ns, end_ns = reader.start_ns, reader.end_ns
    offset_s = (clouds[60][0] - start_ns) / 1e9  # start at the 61st cloud's receive time
    first_ns = start_ns + round(offset_s * 1e9)
    expected = [raw for log_ns, raw in clouds if log_ns >= first_ns]
    assert 0 < len(expected) < 120
    # A loaded recorder receives clouds in bursts, so the played span can be a few ms: slow
    # the replay (rate <= 2) until it lasts >= 2 s, i.e. >= 100 ticks of the 50 Hz clock.
    # (At 0.5 s a loaded machine once gave the outside node fewer than 2 ticks: its /clock
    # reader had matched the player's writer only near the end, and ticks sent before that
    # never reach a volatile reader.)
    span_s = (clouds[-1][0] - first_ns) / 1e9
    rate = max(min(2.0, span_s / 2.0), 1e-3)
    play_to(
        outside,
        len(expected),
        bag,
        ros_domain_id,
        tmp_path / "play.log",
        "--clock",
        "50",
        "--rate",
        repr(rate),
        "--start-offset",
        repr(offset_s),
        "--topics",
        topics.TISSUE_POINTS,
        topics.CLOCK,
        "--wait-for",
        topics.CLOCK,
    )
    assert outside.raw == expected
    # /clock is the player's (recorded receive time being played), not the bag's sim time.
    # (play_to stops spinning once the clouds are in: clock samples may still be queued.)
    assert outside.spin_until(lambda: len(outside.clock_ns) >= 2, timeout_s=10.0)
    assert outside.clock_ns == sorted(outside.clock_ns)
    assert all(first_ns <= t <= end_ns for t in outside.clock_ns)


def test_ctrl_c_stops_a_looping_player_cleanly(graph_run_120, ros_domain_id, tmp_path):
    log = tmp_path / "play.log"
    player = start_player(graph_run_120 / "bag", ros_domain_id, log, "--loop", "--rate", "20")
    try:
        deadline = time.monotonic() + 120
        while "pass 2" not in log.read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert "pass 2" in log.read_text(), log.read_text()[-2000:]
        os.killpg(player.pid, signal.SIGINT)  # what Ctrl-C in the terminal sends
        assert player.wait(timeout=60) == 130
    finally:
        if player.poll() is None:
            player.kill()
    text = log.read_text()
    assert "stopped by Ctrl-C after" in text and "player shut down" in text
    assert "Traceback" not in text


def test_bad_play_options_name_the_value_and_exit_2(graph_run_120, capsys):
    bag = str(graph_run_120 / "bag")
    assert main(["bag", "play", bag, "--topics", "/nope"]) == 2
    assert "not in the bag: /nope" in capsys.readouterr().err
    assert main(["bag", "play", bag, "--rate", "0"]) == 2
    assert "rate=0.0 must be a number > 0" in capsys.readouterr().err
    assert main(["bag", "play", bag, "--wait-for", f"{topics.TISSUE_POINTS}=x"]) == 2
    assert "expected TOPIC or TOPIC=N" in capsys.readouterr().err


def test_pace_publishes_at_the_recorded_spacing_over_rate_with_clock_ticks():
    wall = [100.0]
    published: list[tuple[float, str]] = []
    ticks: list[tuple[float, int]] = []

    def sleep(seconds: float) -> None:
        assert seconds > 0
        wall[0] += seconds

    messages = [("/a", "t", 10**9 + k * 250_000_000, b"%d" % k) for k in range(5)]
    timeline = Timeline(first_ns=10**9 + 250_000_000, wall_start_s=100.0, rate=2.0)
    count = pace(
        messages,
        timeline,
        lambda topic, _, data: published.append((wall[0], data)),
        clock_hz=10.0,
        publish_clock=lambda ns: ticks.append((wall[0], ns)),
        now=lambda: wall[0],
        sleep=sleep,
    )
    assert count == 4  # the first message is before the start offset
    assert [data for _, data in published] == [b"1", b"2", b"3", b"4"]
    assert [t for t, _ in published] == pytest.approx([100.0, 100.125, 100.25, 100.375])
    assert [t for t, _ in ticks] == pytest.approx([100.0, 100.1, 100.2, 100.3])
    assert [ns for _, ns in ticks] == [1_250_000_000, 1_450_000_000, 1_650_000_000, 1_850_000_000]


def test_played_topics_and_options_are_checked():
    bag_topics = {name: None for name in (topics.TISSUE_POINTS, topics.CLOCK, topics.REWARD)}
    assert played_topics(bag_topics, PlayOptions()) == list(bag_topics)
    assert played_topics(bag_topics, PlayOptions(clock_hz=40.0)) == [
        topics.TISSUE_POINTS,
        topics.REWARD,
    ]
    assert played_topics(bag_topics, PlayOptions(topics=(topics.REWARD,))) == [topics.REWARD]
    with pytest.raises(PlaybackError, match="/x"):
        played_topics(bag_topics, PlayOptions(topics=("/x",)))
    for bad in ({"rate": -1.0}, {"start_offset_s": float("nan")}, {"clock_hz": 0.0}):
        with pytest.raises(PlaybackError):
            PlayOptions(**bad)


def test_recorded_qos_is_what_the_player_offers():
    keep_all = bags.make_qos("reliable", "volatile", "keep_all", 1)
    latched = bags.make_qos("reliable", "transient_local", "keep_last", 1)
    profile = rclpy_qos([keep_all])
    assert (profile.reliability, profile.durability, profile.history) == (
        ReliabilityPolicy.RELIABLE,
        DurabilityPolicy.VOLATILE,
        HistoryPolicy.KEEP_ALL,
    )
    profile = rclpy_qos([latched])
    assert (profile.durability, profile.depth) == (DurabilityPolicy.TRANSIENT_LOCAL, 1)
    assert rclpy_qos([]) == DEFAULT_QOS == QoSProfile(depth=10)
    assert rclpy_qos([keep_all, latched]) == DEFAULT_QOS  # publishers disagreed


def test_a_torn_bag_plays_what_can_be_read(graph_run_120, deep_outside, ros_domain_id, tmp_path):
    outside = deep_outside
    torn = tmp_path / "torn"
    shutil.copytree(graph_run_120 / "bag", torn)
    (torn / "metadata.yaml").unlink()  # what a SIGKILLed recorder leaves
    mcap = torn / "bag.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    readable = recorded(torn, topics.TISSUE_POINTS)
    assert 0 < len(readable) < 120
    play_to(outside, len(readable), torn, ros_domain_id, tmp_path / "play.log", "--rate", "4")
    assert outside.raw == [raw for _, raw in readable]


def test_a_type_not_installed_here_is_named(tmp_path, capsys):
    store = get_typestore(Stores.ROS2_JAZZY)
    message = store.types["tf2_msgs/msg/TFMessage"](transforms=[])
    with bags.BagWriter(tmp_path / "tf") as bag:
        bag.add_topic("/tf", "tf2_msgs/msg/TFMessage")
        bag.write("/tf", 1, bytes(store.serialize_cdr(message, "tf2_msgs/msg/TFMessage")))
    assert main(["bag", "info", str(tmp_path / "tf")]) == 0
    assert "tf2_msgs/msg/TFMessage" in capsys.readouterr().out
    before = {name: os.environ.get(name) for name in PROFILE_VARIABLES}
    assert main(["bag", "play", str(tmp_path / "tf")]) == 2
    error = capsys.readouterr().err
    assert "/tf: message type 'tf2_msgs/msg/TFMessage' is not installed here" in error
    assert "Traceback" not in error
    # The scratch profile of an in-process play is not left named for later graphs.
    assert {name: os.environ.get(name) for name in PROFILE_VARIABLES} == before
