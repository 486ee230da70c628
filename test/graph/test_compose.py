"""`multicam run --compose`: the sim, the drivers and the policy in one container process,
the same topics and the same results as a process per node."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from multicam_bringup import cli
from multicam_bringup.container import ContainerError, makers, node_class
from multicam_bringup.graph import RunOptions, graph_nodes
from multicam_metrics.bags import read_run
from multicam_policy.algorithms import make_policy
from multicam_sim.episode import run_episode
from multicam_sim.nodes.sim_node import SimNode

from helpers.commands import multicam_run_argv

FRAMES = 120


def test_a_composed_graph_is_one_core_process_beside_the_recorder_and_metrics(tmp_path):
    nodes = graph_nodes(RunOptions(tmp_path, algorithm="c3", compose=True))
    names = ["core", "recorder", "metrics_node", "lifecycle_manager"]
    assert [node.name for node in nodes] == names
    core = nodes[0]
    assert core.ends_episode
    assert [m.name for m in core.members] == [
        "sim_node",
        "magnet_driver_1",
        "magnet_driver_2",
        "magnet_driver_3",
        "policy_node",
    ]
    members = json.loads(core.command()[-1])
    assert members[0]["module"] == "multicam_sim.nodes.sim_node"
    assert "__node:=policy_node" in members[-1]["ros_args"]
    assert "-p" in members[-1]["ros_args"]  # each member keeps its own parameters


def test_the_container_finds_each_module_s_node_class_and_refuses_bad_members():
    assert node_class("multicam_sim.nodes.sim_node") is SimNode
    with pytest.raises(ContainerError, match="0 node classes"):
        node_class("multicam_common.topics")
    with pytest.raises(ContainerError, match="JSON list"):
        makers('[{"module": "multicam_sim.nodes.sim_node"}]')
    with pytest.raises(ContainerError, match="at least one"):
        makers("[]")
    result = subprocess.run(
        [sys.executable, "-m", "multicam_bringup.container", "not json"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "error: members must be" in result.stderr


def test_a_composed_lockstep_run_equals_the_in_process_episode(tmp_path):
    out = tmp_path / "run"
    status = cli.main(multicam_run_argv(out, frames=FRAMES, compose=True))
    logs = {path.name: path.read_text()[-400:] for path in (out / "logs").glob("*.log")}
    assert status == 0, logs
    assert set(logs) == {"core.log", "recorder.log", "metrics_node.log", "lifecycle_manager.log"}
    record = run_episode(make_policy("random", 1000), 1000, FRAMES)
    bag = read_run(out / "bag")
    assert bag.complete and bag.frames_present == FRAMES
    np.testing.assert_array_equal(bag.camera_wall_mm, record.camera_wall_mm)
    np.testing.assert_array_equal(bag.n_views, record.n_views)
    np.testing.assert_array_equal(bag.reward, record.reward)
    np.testing.assert_array_equal(bag.actions, record.actions.astype(np.float64))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames_received"] == FRAMES
