"""The drivers obey the graph's policy only (``command_source``, docs/safety.md).

A foreign node (the probe, /multicam/probe) joins a live lockstep graph and publishes a
valid command for the frame the drivers are at, on all three ``camera_i/cmd``, as soon as
the drivers report that frame. The run must still equal the in-process episode, and each
driver must count the foreign commands and name their sender.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.context import Context
from rclpy.node import Node

from multicam_bringup import cli
from multicam_bringup.graph import POLICY_NODE, RunOptions, graph_nodes
from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros import convert
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.qos import topic_qos
from multicam_metrics.bags import read_run
from multicam_policy.algorithms import make_policy
from multicam_sim.episode import run_episode
from multicam_sim.nodes.command_source import CommandSource, split_node_name

from helpers.driver_probe import FPS, Probe

FRAMES = 400  # outlasts the probe's discovery under load (it matched the drivers at frame 144 once)
FOREIGN_STEP_M = (1e-3, 0.0)  # valid (1 mm), and not what the static policy sends (0, 0)


def foreign_key(camera_id: int) -> str:
    return f"input_rejected_multicam_camera_{camera_id}_cmd_foreign_source"


def driver_diagnostics(
    probe: Probe, camera_id: int, input_too: bool = False
) -> list[dict[str, str]]:
    """The driver's 1 Hz status entries (and, with ``input_too``, its input guard's, which
    is published at once on the first rejection: a short run may end before the next
    status)."""
    name = f"multicam/magnet_driver_{camera_id}"
    names = {name, f"/{name}: input"} if input_too else {name}
    return [entry for entry in probe.diagnostics if entry["name"] in names]


@pytest.mark.parametrize("compose", [False, True], ids=["processes", "composed"])
def test_a_foreign_node_s_current_frame_commands_do_not_move_a_live_lockstep_graph(
    compose: bool, ros_domain_id: int, tmp_path
) -> None:
    out = tmp_path / "run"
    probe = Probe(ros_domain_id, drivers=topics.CAMERA_IDS)
    sent: set[int] = set()

    reported: dict[int, set[int]] = {}

    def intrude(camera_id: int, message: PointStamped) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, FPS)
        reported.setdefault(frame, set()).add(camera_id)
        # Every reader of a cmd topic: the three drivers and the recorder (with >= 3, the
        # recorder and two drivers could be matched while one driver is not yet).
        matched = all(p.get_subscription_count() >= 4 for p in probe.cmd.values())
        if len(reported[frame]) == len(topics.CAMERA_IDS) and frame < FRAMES - 1 and matched:
            # The drivers are all at `frame` now: command it before the policy does.
            probe.command(frame, [FOREIGN_STEP_M] * len(topics.CAMERA_IDS))
            sent.add(frame)

    for i in topics.CAMERA_IDS:
        position = topics.magnet_position(i)
        probe.node.create_subscription(
            PointStamped, position, lambda m, i=i: intrude(i, m), topic_qos(position, "lockstep")
        )
    spinning = threading.Event()

    def spin() -> None:
        while not spinning.is_set():
            probe.executor.spin_once(timeout_sec=0.01)

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    try:
        status = cli.main(
            [
                "run",
                "--algorithm",
                "static",
                "--frames",
                str(FRAMES),
                "--domain-id",
                str(ros_domain_id),
                "--out",
                str(out),
                *(["--compose"] if compose else []),
            ]
        )
    finally:
        spinning.set()
        spinner.join(timeout=10)
        diagnostics = {i: driver_diagnostics(probe, i) for i in topics.CAMERA_IDS}
        rejections = {i: driver_diagnostics(probe, i, input_too=True) for i in topics.CAMERA_IDS}
        probe.close()
    logs = {path.name: path.read_text() for path in (out / "logs").glob("*.log")}
    assert status == 0, {name: text[-500:] for name, text in logs.items()}
    # Commanded on enough frames to mean something: from the frame its writers had matched
    # every driver (test/conftest.py gives the probe the graph's fast announcements).
    assert len(sent) >= 10, (sorted(reported)[:3], sorted(sent)[:3])

    # Not obeyed: the run equals the in-process episode.
    episode = out / "episode.json"
    assert (
        cli.main(
            [
                "episode",
                "--algorithm",
                "static",
                "--frames",
                str(FRAMES),
                "--quiet",
                "--json",
                str(episode),
            ]
        )
        == 0
    )
    summary, alone = json.loads((out / "summary.json").read_text()), json.loads(episode.read_text())
    health = summary.pop("health")
    assert summary == {key: value for key, value in alone.items() if key != "health"}
    # The run's health counts what the drivers rejected; nothing was held for it.
    assert not health["flagged"] and health["held_frames"] == 0
    assert any(
        foreign_key(1).removeprefix("input_rejected_") in kinds
        for kinds in health["rejected_by_nodes"].values()
    )
    record = run_episode(make_policy("static", 1000), 1000, FRAMES)
    np.testing.assert_array_equal(read_run(out / "bag").camera_wall_mm, record.camera_wall_mm)

    # Counted (diagnostics) and named (the drivers' logs).
    for camera_id in topics.CAMERA_IDS:
        counts = [int(entry.get(foreign_key(camera_id), "0")) for entry in rejections[camera_id]]
        assert max(counts) > 0, rejections[camera_id][-1]
        assert diagnostics[camera_id][-1]["command_source"] == POLICY_NODE
    log = "".join(logs.values())
    assert f"from /multicam/probe (command_source is {POLICY_NODE})" in log


def test_every_starter_s_drivers_obey_the_graph_s_policy_node() -> None:
    for compose in (False, True):
        nodes = graph_nodes(RunOptions("out", algorithm="random", compose=compose))
        flat = [member for node in nodes for member in (node.members or (node,))]
        names = {f"{topics.NAMESPACE}/{node.name}": node for node in flat}
        assert POLICY_NODE in names  # the node the drivers obey is in the graph
        drivers = [node for node in flat if node.name.startswith("magnet_driver_")]
        assert len(drivers) == 3
        assert {node.parameters["command_source"] for node in drivers} == {POLICY_NODE}


def test_the_sender_check_asks_the_graph_only_for_unknown_publishers(ros_domain_id) -> None:
    """Real nodes on one context: the policy's GIDs are obeyed and cached, another node's
    are counted as foreign, a GID the graph does not know waits for the next tick."""
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        driver = Node("magnet_driver_1", namespace=topics.NAMESPACE, context=context)
        policy = Node("policy_node", namespace=topics.NAMESPACE, context=context)
        other = Node("teleop", namespace=topics.NAMESPACE, context=context)
        guard = InputGuard(driver)
        source = CommandSource(driver, POLICY_NODE, guard)
        cmd = topics.camera_cmd(1)
        obeyed: list[object] = []
        source.subscribe(Vector3Stamped, cmd, topic_qos(cmd, "lockstep"), obeyed.append)
        publishers = {
            node.get_name(): node.create_publisher(Vector3Stamped, cmd, topic_qos(cmd, "lockstep"))
            for node in (policy, other)
        }
        gids = {}
        deadline = time.monotonic() + 30
        while len(gids) < 2 and time.monotonic() < deadline:
            endpoints = driver.get_publishers_info_by_topic(cmd)
            gids = {e.node_name: bytes(e.endpoint_gid) for e in endpoints}
            time.sleep(0.05)
        assert set(gids) == set(publishers), gids
        for _ in range(5):
            source.admit(cmd, "from the policy", gids["policy_node"], obeyed.append)
            source.admit(cmd, "from teleop", gids["teleop"], obeyed.append)
        assert obeyed == ["from the policy"] * 5
        assert guard.rejected["multicam_camera_1_cmd_foreign_source"] == 5
        assert source.lookups == 1  # one graph query for both, then the cache
        unknown = bytes(16)
        source.admit(cmd, "from nobody known", unknown, obeyed.append)
        assert len(source.pending) == 1 and source.lookups == 2
        source.retry_pending()  # still unknown: it keeps waiting, nothing obeyed
        assert len(source.pending) == 1 and len(obeyed) == 5
        assert source.values()["command_source"] == POLICY_NODE
        source.destroy()
    finally:
        rclpy.shutdown(context=context)


def test_a_command_source_that_is_not_a_fully_qualified_node_name_is_refused() -> None:
    with pytest.raises(ParameterError, match="command_source='policy_node'"):
        split_node_name("policy_node")
    assert split_node_name(POLICY_NODE) == (topics.NAMESPACE, "policy_node")
    assert split_node_name("/teleop") == ("/", "teleop")
