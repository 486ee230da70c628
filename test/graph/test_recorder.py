"""The recorder over real DDS: a bag of every graph topic, SIGINT / SIGTERM / SIGKILL.

A stand-in graph (a real rclpy node in the test) publishes every topic of
``qos.GRAPH_TOPICS`` with the graph's QoS and known contents; the real recorder process
writes the bag; the project's reader and rosbags' and mcap's own readers read it back.
"""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosbags.rosbag2 import Reader
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool, String

from multicam_common import topics
from multicam_common.names import REWARD_TERMS
from multicam_common.record import RunRecord
from multicam_common.ros import convert
from multicam_common.ros.qos import GRAPH_TOPICS, message_class, message_type, topic_qos
from multicam_common.units import quantise_mm
from multicam_metrics import bags
from multicam_metrics.bags.completeness import SIM_FRAME_TOPICS, recording_finished, short_topics
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

from helpers.driver_probe import node_process

RECORDER = "multicam_metrics.nodes.recorder"
FRAMES = 8
FPS = SceneConfig().fps
ONCE = {topics.ESTOP, topics.EPISODE_DONE, topics.EPISODE_INFO}
DIAGNOSTIC_FRAMES = (0, 4)
INFO = {"algorithm": "random", "seed": 1234, "frames": FRAMES, "fps": FPS, "mode": "lockstep"}


def expected_counts() -> dict[str, int]:
    counts = {spec.name: FRAMES for spec in GRAPH_TOPICS}
    counts.update(dict.fromkeys(ONCE, 1))
    counts[topics.DIAGNOSTICS] = len(DIAGNOSTIC_FRAMES)
    return counts


def frame_content(frame: int) -> dict[str, np.ndarray]:
    """The known per-frame arrays the stand-in publishes for ``frame``."""
    rng = np.random.default_rng(frame)
    steps_mm = rng.integers(-1, 2, size=(3, 2)).astype(np.float64)
    return {
        "n_views": rng.integers(0, 4, size=(120, 160)).astype(np.uint8),
        "state": rng.integers(0, 256, size=(120, 160, 3)).astype(np.uint8),
        "points_mm": rng.normal(0.0, 20.0, size=(120, 160, 3)),
        "wall_mm": quantise_mm(start_positions(SceneConfig()) + rng.normal(0.0, 3.0, (3, 2))),
        "tool_tip_mm": quantise_mm(rng.normal(0.0, 10.0, 3)),
        "reward": rng.normal(size=5),
        "steps_mm": steps_mm,
        "metrics": rng.uniform(size=3),
    }


def frame_messages(frame: int) -> dict[str, object]:
    content = frame_content(frame)
    world = convert.header(frame, FPS, topics.WORLD_FRAME)
    wall = convert.header(frame, FPS, topics.WALL_FRAME)
    positions_m = np.column_stack([content["wall_mm"], np.full(3, 95.0)]) / 1000.0
    cloud = convert.tissue_cloud(content["points_mm"], content["n_views"], content["state"])
    metrics = dict(zip(("M_V", "M_R", "M_TR"), content["metrics"], strict=True))
    messages = {
        topics.TISSUE_POINTS: convert.cloud_to_message(cloud, world),
        topics.STATE_IMAGE: convert.image_to_message(content["state"], world),
        topics.CAMERA_POSES: convert.poses_to_message(
            positions_m, np.tile([0, 0, -1.0], (3, 1)), world
        ),
        topics.TOOL_POSE: convert.pose_to_message(
            content["tool_tip_mm"] / 1000.0, (1, 0, 0), world
        ),
        topics.REWARD: convert.named_values_to_message(
            dict(zip(REWARD_TERMS, content["reward"], strict=True)), world
        ),
        topics.CLOCK: Clock(clock=world.stamp),
        topics.METRICS: convert.named_values_to_message(metrics, world),
        topics.HEALTH: convert.named_values_to_message({}, world),
    }
    for camera_id in topics.CAMERA_IDS:
        step_m = content["steps_mm"][camera_id - 1] / 1000.0
        messages[topics.camera_cmd(camera_id)] = convert.vector_to_message(step_m, wall)
        position_m = content["wall_mm"][camera_id - 1] / 1000.0
        messages[topics.magnet_position(camera_id)] = convert.point_to_message(position_m, wall)
    if frame in DIAGNOSTIC_FRAMES:
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name="stand-in", message="ok")
        messages[topics.DIAGNOSTICS] = DiagnosticArray(header=world, status=[status])
    if frame == 0:
        messages[topics.EPISODE_INFO] = String(data=json.dumps(INFO))
        messages[topics.ESTOP] = Bool(data=False)
    if frame == FRAMES - 1:
        messages[topics.EPISODE_DONE] = Bool(data=True)
    return messages


class StandInGraph:
    """Every graph topic's publisher, with the graph's (lockstep) QoS."""

    def __init__(self, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("stand_in_graph", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.publishers = {
            spec.name: self.node.create_publisher(
                message_class(spec.type_name), spec.name, topic_qos(spec.name, "lockstep")
            )
            for spec in GRAPH_TOPICS
        }

    def wait_for_recorder(self, timeout_s: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.publishers.values()):
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return False

    def publish_episode(self) -> None:
        for frame in range(FRAMES):
            for topic, message in frame_messages(frame).items():
                self.publishers[topic].publish(message)
        for publisher in self.publishers.values():
            assert publisher.wait_for_all_acked(Duration(seconds=10.0))

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def graph(ros_domain_id: int):
    graph = StandInGraph(ros_domain_id)
    yield graph
    graph.close()


def wait_until_flushed(bag_dir: Path, timeout_s: float = 60.0) -> dict[str, int]:
    """Read the live (unclosed) bag until every message is in it; the counts then."""
    wanted = expected_counts()
    deadline = time.monotonic() + timeout_s
    counts: dict[str, int] = {}
    while time.monotonic() < deadline:
        if any(bag_dir.glob("*.mcap")):
            with bags.BagReader(bag_dir) as bag:
                counts = {name: info.message_count for name, info in bag.topics.items()}
            if all(counts.get(name, 0) >= n for name, n in wanted.items()):
                return counts
        time.sleep(0.2)
    return counts


def assert_run_matches_what_was_published(record: RunRecord) -> None:
    contents = [frame_content(frame) for frame in range(FRAMES)]
    assert record.frames_present == FRAMES
    np.testing.assert_array_equal(record.n_views, [c["n_views"] for c in contents])
    # The cloud carries B / 255 as float32; the reader gets the uint8 B channel back exactly.
    np.testing.assert_array_equal(record.tool_weight, [c["state"][..., 2] for c in contents])
    np.testing.assert_array_equal(record.camera_wall_mm, [c["wall_mm"] for c in contents])
    np.testing.assert_array_equal(record.tool_tip_mm, [c["tool_tip_mm"] for c in contents])
    np.testing.assert_array_equal(record.reward, [c["reward"] for c in contents])
    actions = np.array([c["steps_mm"].reshape(6) for c in contents])
    actions[-1] = 0.0  # no action from the last frame
    np.testing.assert_array_equal(record.actions, actions)
    recorded = [list(m.values()) for m in record.metrics_online]
    sent = [list(c["metrics"]) for c in contents]
    np.testing.assert_array_equal(recorded, sent)  # (NaN equal to NaN)
    assert (record.algorithm, record.seed, record.frames_requested) == ("random", 1234, FRAMES)
    assert record.dt_s == pytest.approx(1.0 / FPS)


def record_the_episode_then_signal(
    graph: StandInGraph, domain_id: int, tmp_path: Path, stop_signal: signal.Signals
) -> int:
    """A recorder writes ``tmp_path/bag`` while ``graph`` publishes its episode; once every
    message is flushed it gets ``stop_signal``: its exit code."""
    bag_dir = tmp_path / "bag"
    with node_process(RECORDER, {"output": str(bag_dir)}, domain_id, tmp_path, "recorder") as rec:
        assert graph.wait_for_recorder()
        graph.publish_episode()
        assert wait_until_flushed(bag_dir) == expected_counts()
        rec.send_signal(stop_signal)
        return rec.wait(timeout=60)


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_recorder_writes_every_topic_with_types_counts_and_qos_and_closes_on_signal(
    graph: StandInGraph, ros_domain_id: int, tmp_path: Path, stop_signal: signal.Signals
) -> None:
    bag_dir = tmp_path / "bag"
    assert record_the_episode_then_signal(graph, ros_domain_id, tmp_path, stop_signal) == 0

    assert (bag_dir / "metadata.yaml").exists()
    with bags.BagReader(bag_dir) as bag:
        assert bag.complete and bag.warnings == []
        assert {name: info.type_name for name, info in bag.topics.items()} == {
            spec.name: spec.type_name for spec in GRAPH_TOPICS
        }
        assert {name: info.message_count for name, info in bag.topics.items()} == expected_counts()
        estop_qos = bag.topics[topics.ESTOP].offered_qos[0]
        assert estop_qos.durability.name == "TRANSIENT_LOCAL" and estop_qos.depth == 1
        cloud_qos = bag.topics[topics.TISSUE_POINTS].offered_qos[0]
        assert (cloud_qos.reliability.name, cloud_qos.history.name) == ("RELIABLE", "KEEP_ALL")

    # Independent readers agree: rosbags through metadata.yaml, mcap through the summary.
    with Reader(bag_dir) as reader:
        assert reader.message_count == sum(expected_counts().values())
    with (bag_dir / "bag.mcap").open("rb") as stream:
        summary = make_reader(stream).get_summary()
        assert summary is not None
        assert summary.statistics.message_count == sum(expected_counts().values())

    record = bags.read_run(bag_dir)
    assert record.complete and record.warnings == []
    assert_run_matches_what_was_published(record)


def test_bag_left_by_sigkill_is_read_up_to_its_last_chunk_and_flagged_not_closed(
    graph: StandInGraph, ros_domain_id: int, tmp_path: Path
) -> None:
    bag_dir = tmp_path / "bag"
    exit_code = record_the_episode_then_signal(graph, ros_domain_id, tmp_path, signal.SIGKILL)
    assert exit_code == -signal.SIGKILL

    assert not (bag_dir / "metadata.yaml").exists()
    record = bags.read_run(bag_dir)
    assert record.complete is False
    assert any(warning.startswith(bags.NOT_CLOSED) for warning in record.warnings)
    assert_run_matches_what_was_published(record)


def test_recorder_after_done_waits_for_missing_frames_up_to_the_drain_timeout() -> None:
    counts = dict.fromkeys(SIM_FRAME_TOPICS, 60)
    for camera_id in topics.CAMERA_IDS:  # no command from the last frame
        counts |= {topics.camera_cmd(camera_id): 59, topics.magnet_position(camera_id): 60}
    assert short_topics(counts, 60) == [] and short_topics(counts, None) == []
    counts[topics.CAMERA_POSES] = 25
    short = short_topics(counts, 60)
    assert short == [topics.CAMERA_POSES]
    counts[topics.METRICS] = 59  # a lagging metrics node: waited for while it publishes
    assert short_topics(counts, 60, (topics.METRICS,)) == [topics.CAMERA_POSES, topics.METRICS]
    counts[topics.CAMERA_POSES] = 60
    counts[topics.camera_cmd(2)] = 51  # commands still on their way (a lost sample repaired)
    counts[topics.magnet_position(3)] = 59
    assert short_topics(counts, 60) == [topics.camera_cmd(2), topics.magnet_position(3)]
    counts[topics.camera_cmd(2)], counts[topics.magnet_position(3)] = 59, 60
    bridge = {topics.magnet_setpoint(i): 59 for i in topics.CAMERA_IDS}
    counts |= bridge | {topics.magnet_feedback(i): 70 for i in topics.CAMERA_IDS}
    assert short_topics(counts, 60, bridge=True) == []
    counts[topics.magnet_setpoint(1)] = 41  # the audit trail still on its way
    assert short_topics(counts, 60, bridge=True) == [topics.magnet_setpoint(1)]
    assert short_topics(counts, 60) == []  # not waited for when the bridge is not recorded
    assert not recording_finished(False, 100.0, 1.0, 10.0, [])  # no episode/done yet
    assert recording_finished(True, 1.5, 1.0, 10.0, [])
    assert not recording_finished(True, 1.5, 1.0, 10.0, short)  # frames still due
    assert recording_finished(True, 10.5, 1.0, 10.0, short)  # given up on them
    assert not recording_finished(True, 100.0, 0.0, 10.0, [])  # linger_s 0: until a signal


def test_recorder_subscribes_keep_last_topics_deep_enough_not_to_lose_realtime_commands():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy

    from multicam_common.ros.qos import RECORDING_DEPTH, recording_qos, topic_qos

    command = topic_qos(topics.camera_cmd(1), "realtime")  # offered keep-last 1
    deep = recording_qos(command)
    assert command.depth == 1 and deep.depth == RECORDING_DEPTH
    assert (deep.reliability, deep.durability) == (command.reliability, command.durability)
    latched = recording_qos(topic_qos(topics.EPISODE_INFO, "realtime"))
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL
    keep_all = topic_qos(topics.TISSUE_POINTS, "lockstep")
    assert recording_qos(keep_all) is keep_all and keep_all.history == HistoryPolicy.KEEP_ALL


def test_a_lockstep_bag_closes_once_the_whole_episode_is_in_a_realtime_one_once_quiet(tmp_path):
    from rclpy.serialization import serialize_message

    from multicam_metrics.nodes.recorder_episode import RecordedEpisode, RecorderSettings
    from multicam_metrics.nodes.recorder_topics import recorded_topics

    def episode(mode: str, linger_s: float) -> RecordedEpisode:
        settings = RecorderSettings(
            compression="none",
            compression_level=0,
            flush_interval_s=0.5,
            linger_s=linger_s,
            drain_timeout_s=10.0,
            record_bridge=False,
            study=False,
            lockstep=mode == "lockstep",
        )
        recorded = recorded_topics(mode, bridge=False)
        made = RecordedEpisode(str(tmp_path / f"{mode}_{linger_s}"), recorded, settings, 0.0)
        made.frames, made.fps = FRAMES, FPS
        return made

    def send(bags_: list[RecordedEpisode], topic: str, frame: int, now_s: float) -> None:
        message = message_type(topic)()
        if hasattr(message, "header"):
            message.header.stamp = convert.stamp_from_frame(frame, FPS)
        for made in bags_:
            made.write(topic, frame, serialize_message(message), now_s)

    runs = [episode("lockstep", 1.0), episode("realtime", 1.0), episode("lockstep", 0.0)]
    for frame in range(FRAMES):
        for topic in SIM_FRAME_TOPICS:
            send(runs, topic, frame, 0.0)
        for camera_id in topics.CAMERA_IDS:
            send(runs, topics.magnet_position(camera_id), frame, 0.0)
            if frame < FRAMES - 1:
                send(runs, topics.camera_cmd(camera_id), frame, 0.0)
    send(runs, topics.EPISODE_DONE, FRAMES, 0.0)
    lockstep, realtime, until_signal = runs
    # Every per-frame topic is in, the last frame's commands and answers are not, and the
    # second of quiet is not over: neither bag closes yet.
    assert lockstep.closing(0.5, ()) == (False, "") and realtime.closing(0.5, ())[0] is False
    for camera_id in topics.CAMERA_IDS:
        send(runs, topics.camera_cmd(camera_id), FRAMES - 1, 0.6)
        send(runs, topics.magnet_position(camera_id), FRAMES, 0.6)
    assert lockstep.closing(0.6, ()) == (True, "")  # at once: what the linger would hold
    assert realtime.closing(0.6, ())[0] is False and realtime.closing(1.6, ()) == (True, "")
    assert until_signal.closing(100.0, ())[0] is False  # linger_s 0: until a signal
    for made in runs:
        made.close(0, None)
