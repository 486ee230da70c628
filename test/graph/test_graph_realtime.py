"""Realtime: the sim holds 30 Hz; late or missing commands are counted, never waited for."""

from __future__ import annotations

import json

import numpy as np
import pytest

from multicam_bringup import cli
from multicam_bringup.launcher import Launcher, NodeSpec
from multicam_common import topics
from multicam_common.ros import convert
from multicam_metrics.bags import BagReader
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

from helpers.commands import graph_run
from helpers.domains import leased_domain

pytestmark = pytest.mark.realtime  # timing assertions: no graph test beside it

FRAMES = 90


@pytest.fixture(scope="module")
def realtime_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("realtime")
    with leased_domain() as domain_id:  # a domain of its own
        return graph_run(out, mode="realtime", frames=FRAMES, domain_id=domain_id)


def test_realtime_run_publishes_every_frame_and_counts_what_was_late(realtime_run):
    stats = json.loads((realtime_run / "sim_stats.json").read_text())
    assert stats["mode"] == "realtime" and stats["frames"] == FRAMES
    late = stats["late_positions"]
    assert set(late) == {f"camera_{i}" for i in topics.CAMERA_IDS}
    assert all(isinstance(n, int) and 0 <= n <= FRAMES - 1 for n in late.values())
    assert isinstance(stats["missed_ticks"], int) and stats["missed_ticks"] >= 0
    summary = json.loads((realtime_run / "summary.json").read_text())
    assert set(summary) == {"algorithm", "seed", "frames", "visual", "motion", "comfort", "health"}
    assert summary["health"]["stalled_frames"] == 0  # realtime jitter is no stall
    assert 0.0 < summary["visual"]["M_V"] <= 1.0


def recorded_wall_mm(bag_dir, topic: str = topics.CAMERA_POSES) -> tuple[np.ndarray, np.ndarray]:
    """Frame indices and wall positions (mm) of every message of ``topic`` the bag kept.

    ``cameras/poses`` gives (frames, 3, 2), a ``camera_i/magnet/position`` (frames, 2).
    """
    frames, walls = [], []
    with BagReader(bag_dir) as bag:
        for item in bag.messages([topic]):
            message = item.message
            frames.append(convert.frame_from_stamp(message.header.stamp, 30.0))
            if topic == topics.CAMERA_POSES:
                walls.append([[p.position.x, p.position.y] for p in message.poses])
            else:
                walls.append([message.point.x, message.point.y])
    order = np.argsort(frames, kind="stable")
    return np.asarray(frames)[order], np.asarray(walls)[order] * 1000.0


def test_realtime_commands_move_the_cameras(realtime_run):
    frames, wall_mm = recorded_wall_mm(realtime_run / "bag")
    assert len(frames) > FRAMES // 2  # realtime may lose some, not most
    travelled_mm = np.abs(np.diff(wall_mm, axis=0)).sum(axis=(0, 2))
    assert np.all(travelled_mm > 0)  # every random-walking camera left its start


def test_realtime_drivers_keep_their_speed_limit(realtime_run):
    limit_mm = SceneConfig().max_step_mm
    for camera_id in topics.CAMERA_IDS:
        frames, wall_mm = recorded_wall_mm(realtime_run / "bag", topics.magnet_position(camera_id))
        assert len(frames) > FRAMES // 2
        gaps = np.maximum(np.diff(frames), 1)[:, None]  # a re-sent position has gap 0
        assert np.all(np.abs(np.diff(wall_mm, axis=0)) <= limit_mm * gaps + 1e-6), camera_id


def test_realtime_sim_finishes_on_its_own_when_no_driver_answers(ros_domain_id, tmp_path):
    stats_path = tmp_path / "stats.json"
    sim = NodeSpec(
        "sim_node",
        "multicam_sim",
        "sim_node",
        "multicam_sim.nodes.sim_node",
        {"mode": "realtime", "frames": 30, "stats_path": str(stats_path)},
        ends_episode=True,
    )
    with Launcher([sim], ros_domain_id, tmp_path / "logs") as launcher:
        launcher.wait_for_episode(timeout_s=120)
    stats = json.loads(stats_path.read_text())
    assert stats["frames"] == 30
    # Nobody answered: every frame after the first went ahead with the held positions.
    assert stats["late_positions"] == {f"camera_{i}": 29 for i in topics.CAMERA_IDS}


def test_a_static_realtime_graph_holds_the_start_positions(tmp_path, ros_domain_id):
    out = tmp_path / "static"
    assert (
        cli.main(
            [
                "run",
                "--algorithm",
                "static",
                "--mode",
                "realtime",
                "--frames",
                "30",
                "--domain-id",
                str(ros_domain_id),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    frames, wall_mm = recorded_wall_mm(out / "bag")
    assert len(frames) >= 15
    start = start_positions(SceneConfig())
    np.testing.assert_allclose(wall_mm, np.repeat(start[None], len(frames), 0), atol=1e-9)
