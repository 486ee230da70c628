"""The Foxglove live view: a WebSocket client against `multicam run --foxglove` and
`multicam bag play --foxglove`, the shipped layout, and recorded MCAPs as a Foxglove source.

The client (:class:`multicam_metrics.bags.foxglove_client.FoxgloveClient`) speaks the Foxglove
WebSocket protocol as the Foxglove app does (subprotocol ``foxglove.sdk.v1``, the one
foxglove-sdk's server accepts): it reads the server's channel advertisements, subscribes
to every channel, and keeps the binary message frames.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from multicam_bringup.commands.common import FOXGLOVE_PORT
from multicam_common import topics
from multicam_common.ros.qos import GRAPH_TOPICS
from multicam_metrics import bags
from multicam_metrics.bags.foxglove_client import FoxgloveClient
from multicam_metrics.bags.foxglove_view import (
    DEFAULT_PORT,
    layout,
    layout_json,
    ros2msg_schema,
)
from multicam_metrics.online import METRIC_NAMES

from helpers.commands import MULTICAM
from helpers.driver_probe import node_env
from helpers.repo import ROOT

STORE = get_typestore(Stores.ROS2_JAZZY)
WINDOW_S = 5.0
# Every graph topic that carries something in a normal run (nobody presses the e-stop,
# episode/done comes at the end).
FLOWING = {spec.name for spec in GRAPH_TOPICS} - {topics.ESTOP, topics.EPISODE_DONE}


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start(command: list[str], domain_id: int, log: Path) -> subprocess.Popen:
    with log.open("w") as handle:
        return subprocess.Popen(
            [*MULTICAM, *command],
            env=node_env(domain_id),
            stdout=handle,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def stop(process: subprocess.Popen) -> int:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGINT)
        try:
            process.wait(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return process.returncode


def assert_ros2_channel(channel: dict, type_name: str) -> None:
    assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg")
    assert channel["schemaName"] == type_name
    assert channel["schema"] == ros2msg_schema(type_name)


def test_run_with_foxglove_streams_every_graph_topic_within_5_s_of_the_first_frame(
    ros_domain_id, tmp_path
):
    port = free_port()
    log = tmp_path / "run.log"
    run = start(
        [
            "run",
            "--algorithm",
            "random",
            "--frames",
            "1000",
            "--foxglove",
            str(port),
            "--domain-id",
            str(ros_domain_id),
            "--out",
            str(tmp_path / "run"),
        ],
        ros_domain_id,
        log,
    )
    client = None
    try:
        client = FoxgloveClient(port, gave_up=lambda: run.poll() is not None)
        # The first frame: the sim's first tissue cloud (the drivers' start positions
        # and the episode info may come seconds earlier, while the sim starts up).
        assert client.pump_until(lambda: topics.TISSUE_POINTS in client.first, 180), (
            log.read_text()[-3000:]
        )
        first_frame = client.first[topics.TISSUE_POINTS]
        client.pump(first_frame + WINDOW_S)
    finally:
        if client is not None:
            client.close()
        stop(run)
    assert client.server_info["name"] == "multicam"
    advertised = client.advertised
    assert FLOWING <= set(advertised), sorted(FLOWING - set(advertised))
    silent = sorted(topic for topic in advertised if topic not in client.messages)
    assert silent == [], silent
    late = {t: s - first_frame for t, s in client.first.items() if s - first_frame > WINDOW_S}
    assert late == {}
    types = {spec.name: spec.type_name for spec in GRAPH_TOPICS}
    for topic, channel in advertised.items():
        assert_ros2_channel(channel, types[topic])
    # The bytes are CDR as the graph published them: they decode to the graph's messages.
    cloud = STORE.deserialize_cdr(
        client.messages[topics.TISSUE_POINTS][-1], types[topics.TISSUE_POINTS]
    )
    assert [f.name for f in cloud.fields] == list(topics.TISSUE_FIELDS)
    assert (cloud.height, cloud.width) == (120, 160)
    info = STORE.deserialize_cdr(client.messages[topics.EPISODE_INFO][0], "std_msgs/msg/String")
    assert json.loads(info.data)["algorithm"] == "random"  # latched: sent again on subscribe
    assert "Foxglove view on ws://127.0.0.1" in log.read_text()


def test_bag_play_with_foxglove_streams_the_recorded_bytes(graph_run_120, ros_domain_id, tmp_path):
    bag = graph_run_120 / "bag"
    with bags.BagReader(bag) as reader:
        recorded = {}
        for topic, _, _, raw in reader.raw_messages():
            recorded.setdefault(topic, set()).add(raw)
    port = free_port()
    log = tmp_path / "play.log"
    player = start(
        ["bag", "play", str(bag), "--rate", "0.25", "--foxglove", str(port)], ros_domain_id, log
    )
    client = None
    try:
        client = FoxgloveClient(port, gave_up=lambda: player.poll() is not None)
        wanted = {topics.TISSUE_POINTS, topics.CAMERA_POSES, topics.EPISODE_INFO}
        assert client.pump_until(lambda: wanted <= set(client.messages), 120), log.read_text()[
            -3000:
        ]
    finally:
        if client is not None:
            client.close()
        assert stop(player) == 130, log.read_text()[-3000:]
    for topic, payloads in client.messages.items():
        assert set(payloads) <= recorded[topic], topic
    with bags.BagReader(bag) as reader:
        for topic, channel in client.advertised.items():
            assert_ros2_channel(channel, reader.topics[topic].type_name)


def test_recorded_mcap_opens_as_a_foxglove_source_ros2msg_schemas_and_chunk_indexes(
    graph_run_120,
):
    mcap_file = graph_run_120 / "bag" / "bag.mcap"
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert len(summary.chunk_indexes) > 0
        assert sum(index.message_index_length > 0 for index in summary.chunk_indexes) > 0
        assert {channel.message_encoding for channel in summary.channels.values()} == {"cdr"}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == ros2msg_schema(schema.name)
        # An indexed read of one topic (what a viewer seeking in the file does).
        clouds = list(reader.iter_messages(topics=[topics.TISSUE_POINTS]))
    assert len(clouds) == 120
    assert summary.statistics.channel_message_counts[clouds[0][1].id] == 120


def test_the_shipped_layout_is_the_generated_one_and_names_real_topics():
    shipped = (ROOT / "docs" / "foxglove_layout.json").read_text()
    assert shipped == layout_json()
    text = json.dumps(json.loads(shipped))
    graph = {spec.name for spec in GRAPH_TOPICS}
    for topic in (topics.TISSUE_POINTS, topics.CAMERA_POSES, topics.STATE_IMAGE, topics.METRICS):
        assert f'"{topic}' in text and topic in graph
    scene = json.loads(layout().to_json())["content"]["items"][0]["content"]["config"]
    cloud = scene["topics"][topics.TISSUE_POINTS]
    assert cloud["colorField"] == "n_views" and "n_views" in topics.TISSUE_FIELDS
    assert f"{topics.METRICS}.position[{METRIC_NAMES.index('M_R')}]" in text
    assert f"{topics.METRICS}.position[{METRIC_NAMES.index('M_J_all')}]" in text


def test_foxglove_is_loaded_only_when_asked_for():
    code = (
        "import sys\n"
        "from multicam_bringup import cli\n"
        "cli.build_parser()\n"
        "import multicam_metrics.nodes.player, multicam_metrics.bags.foxglove_view\n"
        "assert 'foxglove' not in sys.modules, 'foxglove imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    assert FOXGLOVE_PORT == DEFAULT_PORT


def test_a_taken_port_is_a_named_error(graph_run_120, tmp_path, capsys):
    from multicam_bringup.cli import main

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["bag", "play", str(graph_run_120 / "bag"), "--foxglove", str(port)]) == 2
    error = capsys.readouterr().err
    assert f"cannot serve Foxglove on 127.0.0.1:{port}" in error and "Traceback" not in error


pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def test_the_live_view_joins_the_graph_only_with_a_port(tmp_path):
    from multicam_bringup.graph import GraphOptionsError, RunOptions, graph_nodes, subscriber_counts

    assert "live_view" not in [n.name for n in graph_nodes(RunOptions(tmp_path))]
    plain = subscriber_counts(RunOptions(tmp_path))
    watched = subscriber_counts(RunOptions(tmp_path, foxglove_port=9000))
    assert watched == {topic: count + 1 for topic, count in plain.items()}  # frame 0 too
    nodes = {n.name: n for n in graph_nodes(RunOptions(tmp_path, foxglove_port=9000))}
    view = nodes["live_view"]
    assert dict(view.parameters) == {"mode": "lockstep", "port": 9000}
    assert (
        f'"{view.executable} = {view.module}:main"'
        in (ROOT / "src" / view.package / "setup.py").read_text()
    )
    assert list(nodes)[0] == "sim_node" and not view.ends_episode  # the sim starts first
    with pytest.raises(GraphOptionsError, match="foxglove_port=70000"):
        RunOptions(tmp_path, foxglove_port=70000)
