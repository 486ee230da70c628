"""Lockstep: the ROS graph (every node its own process, real DDS) equals the in-process run.

``multicam run`` and ``multicam episode --json`` are run as the user runs them; the
summaries must be equal to the last digit, and the bag read back must hold the same
per-frame arrays and the same per-frame metrics as the in-process episode.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from multicam_bringup import cli
from multicam_bringup.launcher import Launcher, NodeSpec
from multicam_common import topics
from multicam_common.ros.qos import GRAPH_TOPICS
from multicam_metrics.bags import BagReader, read_run
from multicam_metrics.summary import run_series
from multicam_policy.algorithms import make_policy
from multicam_sim.episode import run_episode

from helpers.checkpoints import save_untrained_checkpoint
from helpers.commands import cli_options, log_tails, multicam_run_argv
from helpers.domains import leased_domain

FRAMES = 200
PER_FRAME_TOPICS = (
    topics.TISSUE_POINTS,
    topics.STATE_IMAGE,
    topics.CAMERA_POSES,
    topics.TOOL_POSE,
    topics.REWARD,
    topics.CLOCK,
    topics.METRICS,
)


@pytest.fixture(scope="module", params=["static", "random", "planner"])
def runs(request, tmp_path_factory):
    """One graph run and one in-process episode of the same algorithm, seed and frames."""
    algorithm = request.param
    out = tmp_path_factory.mktemp(f"graph_{algorithm}")
    with leased_domain() as domain_id:  # a domain of its own
        graph_status = cli.main(
            multicam_run_argv(
                out, algorithm=algorithm, seed=1000, frames=FRAMES, domain_id=domain_id
            )
        )
    episode = ["episode", *cli_options(algorithm=algorithm, seed=1000, frames=FRAMES)]
    episode_status = cli.main([*episode, "--quiet", "--json", str(out / "episode.json")])
    assert (graph_status, episode_status) == (0, 0), log_tails(out)
    record = run_episode(make_policy(algorithm, 1000), 1000, FRAMES)
    return algorithm, out, record


def test_lockstep_summary_equals_in_process_episode_json(runs):
    _, out, _ = runs
    graph = json.loads((out / "summary.json").read_text())
    episode = json.loads((out / "episode.json").read_text())
    assert graph == episode
    assert set(graph) == {"algorithm", "seed", "frames", "visual", "motion", "comfort", "health"}
    assert graph["health"]["flagged"] is False and graph["health"]["held_frames"] == 0


def test_lockstep_bag_holds_the_in_process_frames_bit_for_bit(runs):
    algorithm, out, record = runs
    bag = read_run(out / "bag")
    assert bag.complete and bag.warnings == []
    assert (bag.algorithm, bag.seed, bag.frames_present) == (algorithm, 1000, FRAMES)
    np.testing.assert_array_equal(bag.camera_wall_mm, record.camera_wall_mm)
    np.testing.assert_array_equal(bag.n_views, record.n_views)
    np.testing.assert_array_equal(bag.tool_weight, record.tool_weight)
    np.testing.assert_array_equal(bag.reward, record.reward)
    np.testing.assert_array_equal(bag.actions, record.actions.astype(np.float64))
    if algorithm == "random":
        assert np.abs(np.diff(record.camera_wall_mm, axis=0)).sum() > 0  # the cameras moved


def test_lockstep_per_frame_metrics_topic_equals_offline_series(runs):
    _, out, record = runs
    online = read_run(out / "bag").metrics_online
    offline = run_series(record).per_frame()
    assert len(online) == FRAMES
    for name, series in offline.items():
        np.testing.assert_array_equal([frame[name] for frame in online], series, err_msg=name)


def test_lockstep_bag_has_every_topic_with_its_type_and_one_message_per_frame(runs):
    _, out, _ = runs
    with BagReader(out / "bag") as bag:
        recorded = {name: (info.type_name, info.message_count) for name, info in bag.topics.items()}
    for spec in GRAPH_TOPICS:
        assert recorded[spec.name][0] == spec.type_name, spec.name
    for topic in PER_FRAME_TOPICS:
        assert recorded[topic][1] == FRAMES, topic
    for camera_id in topics.CAMERA_IDS:  # the policy answers every frame it sees
        assert recorded[topics.camera_cmd(camera_id)][1] == FRAMES
        assert recorded[topics.magnet_position(camera_id)][1] >= FRAMES - 1
    assert recorded[topics.EPISODE_DONE][1] == 1
    assert recorded[topics.EPISODE_INFO][1] == 1


def test_lockstep_run_leaves_its_statistics_and_every_node_exits_cleanly(runs):
    _, out, _ = runs
    run_info = json.loads((out / "run.json").read_text())
    stats = json.loads((out / "sim_stats.json").read_text())
    assert run_info.get("unclean_exits") is None, run_info["unclean_exits"]  # who and why
    assert all(code == 0 for code in run_info["returncodes"].values()), run_info["returncodes"]
    assert run_info["escalations"] == {}  # nobody needed SIGTERM or SIGKILL
    assert run_info["metrics_node_agrees"] is True
    assert stats["frames"] == FRAMES
    assert stats["late_positions"] == {"camera_1": 0, "camera_2": 0, "camera_3": 0}


def test_lockstep_sim_without_drivers_fails_naming_what_it_waited_for(ros_domain_id, tmp_path):
    sim = NodeSpec(
        "sim_node",
        "multicam_sim",
        "sim_node",
        "multicam_sim.nodes.sim_node",
        {"mode": "lockstep", "start_timeout_s": 0.5},
        ends_episode=True,
    )
    with Launcher([sim], ros_domain_id, tmp_path) as launcher:
        status = launcher.processes["sim_node"].wait(timeout=120)
    assert status == 1
    log = (tmp_path / "sim_node.log").read_text()
    assert "graph not ready" in log and topics.magnet_status(1) in log  # the start handshake


@pytest.mark.parametrize("algorithm", ["jerk", "q3d"])
def test_lockstep_learned_policy_equals_in_process_episode(algorithm, tmp_path, ros_domain_id):
    """The motion-history (jerk) and key-point (q3d) observations cross the wire exactly."""
    checkpoint = save_untrained_checkpoint(tmp_path / f"{algorithm}.pt", algorithm)
    common = cli_options(algorithm=algorithm, seed=1000, frames=60, checkpoint=checkpoint)
    domain = ["--domain-id", str(ros_domain_id)]
    assert cli.main(["run", *common, *domain, "--out", str(tmp_path / "graph")]) == 0
    assert cli.main(["episode", *common, "--quiet", "--json", str(tmp_path / "episode.json")]) == 0
    graph = json.loads((tmp_path / "graph" / "summary.json").read_text())
    assert graph == json.loads((tmp_path / "episode.json").read_text())
    record = run_episode(make_policy(algorithm, 1000, checkpoint=str(checkpoint)), 1000, 60)
    bag = read_run(tmp_path / "graph" / "bag")
    np.testing.assert_array_equal(bag.camera_wall_mm, record.camera_wall_mm)
    assert np.abs(np.diff(record.camera_wall_mm, axis=0)).sum() > 0  # the network moved them
