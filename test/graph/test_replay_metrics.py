"""Online == offline through a replay: the metrics node on `multicam bag play` of a bag
computes, frame by frame, what `multicam evaluate --per-frame` computes from that bag.

The bag is what a real system would record: only the tissue cloud and the camera poses
(no reward, no episode info), cut out of a real graph run. The metrics node is started
by hand, as its console script; the player is the real command; the test's own node
collects ``/multicam/metrics`` with default QoS but a history as deep as the run (a
keep-last 10 reader on a loaded machine once lost 7 of them: the run's outcome, not
the metrics node's, is what this test checks).
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from multicam_bringup.cli import main
from multicam_common import topics
from multicam_metrics import bags
from multicam_metrics.online import METRIC_NAMES

from helpers.commands import MULTICAM
from helpers.driver_probe import node_env
from helpers.metrics_records import same_value

FRAMES = 120
NEEDED = (topics.TISSUE_POINTS, topics.CAMERA_POSES)


def real_system_bag(graph_bag: Path, out: Path) -> Path:
    """A bag of only the tissue cloud and camera poses, bytes and QoS as recorded."""
    with bags.BagReader(graph_bag) as source, bags.BagWriter(out) as bag:
        for name in NEEDED:
            info = source.topics[name]
            bag.add_topic(name, info.type_name, info.offered_qos)
        for topic, _, log_ns, raw in source.raw_messages(NEEDED):
            bag.write(topic, log_ns, raw)
    return out


def test_metrics_node_on_a_replay_equals_evaluate_per_frame(
    graph_run_120, ros_domain_id, tmp_path, capsys
):
    bag = real_system_bag(graph_run_120 / "bag", tmp_path / "real_system")
    assert (
        main(
            [
                "evaluate",
                str(bag),
                "--out",
                str(tmp_path / "offline"),
                "--per-frame",
                "--no-figures",
            ]
        )
        == 0
    )
    assert "no /multicam/episode/info" in capsys.readouterr().err  # said, not fatal
    with (tmp_path / "offline" / "per_frame" / "unknown_-1.csv").open() as handle:
        offline = [{k: float(v) for k, v in row.items()} for row in csv.DictReader(handle)]
    assert [int(row["frame"]) for row in offline] == list(range(FRAMES))

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = Node("replay_check", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    online: dict[int, dict[str, float]] = {}

    def on_metrics(message: JointState) -> None:
        frame = round((message.header.stamp.sec * 10**9 + message.header.stamp.nanosec) * 30 / 1e9)
        online[frame] = dict(zip(message.name, message.position, strict=True))

    subscription = node.create_subscription(JointState, topics.METRICS, on_metrics, FRAMES)
    summary_path = tmp_path / "metrics.json"
    metrics_node = Path(sys.executable).parent / "metrics_node"  # the console script
    logs = tmp_path / "logs"
    logs.mkdir()
    with (logs / "metrics_node.log").open("w") as log:
        metrics = subprocess.Popen(
            [
                str(metrics_node),
                "--ros-args",
                "-p",
                f"frames:={FRAMES}",
                "-p",
                f"summary_path:={summary_path}",
                "-p",
                "exit_when_done:=true",
            ],
            env=node_env(ros_domain_id),
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    player = None
    try:
        deadline = time.monotonic() + 120
        while subscription.get_publisher_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert subscription.get_publisher_count() == 1, (logs / "metrics_node.log").read_text()
        with (logs / "play.log").open("w") as log:
            player = subprocess.Popen(
                [*MULTICAM, "bag", "play", str(bag), *(f"--wait-for={name}" for name in NEEDED)],
                env=node_env(ros_domain_id),
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        while len(online) < FRAMES and time.monotonic() < deadline + 120:
            executor.spin_once(timeout_sec=0.05)
        assert player.wait(timeout=120) == 0, (logs / "play.log").read_text()[-2000:]
        assert metrics.wait(timeout=120) == 0, (logs / "metrics_node.log").read_text()[-2000:]
    finally:
        for process in (player, metrics):
            if process is not None and process.poll() is None:
                process.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)

    assert sorted(online) == list(range(FRAMES))
    for frame, row in enumerate(offline):
        assert tuple(online[frame]) == METRIC_NAMES
        for name in METRIC_NAMES:
            assert same_value(online[frame][name], float(row[name])), (frame, name)
    # The metrics node's own summary equals evaluate's table and the original run's.
    own = json.loads(summary_path.read_text())
    table = json.loads((tmp_path / "offline" / "table.json").read_text())
    assert own["frames_received"] == FRAMES
    assert own["visual"]["M_R"] == table["rows"][0]["values"]["M_R"]
    assert own["visual"] == json.loads((graph_run_120 / "summary.json").read_text())["visual"]
