"""Realtime: the sim holds 30 Hz; late or missing commands are counted, never waited for."""

from __future__ import annotations

import json

import numpy as np
import pytest

from multicam_bringup import cli
from multicam_bringup.launcher import Launcher, NodeSpec
from multicam_metrics.bagio import read_run
from multicam_sim import topics
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

FRAMES = 90


@pytest.fixture(scope="module")
def realtime_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("realtime")
    status = cli.main(
        ["run", "--algorithm", "random", "--mode", "realtime", "--frames", str(FRAMES),
         "--out", str(out)]
    )  # fmt: skip
    logs = {path.name: path.read_text()[-500:] for path in (out / "logs").glob("*.log")}
    assert status == 0, logs
    return out


def test_realtime_run_publishes_every_frame_and_counts_what_was_late(realtime_run):
    stats = json.loads((realtime_run / "sim_stats.json").read_text())
    assert stats["mode"] == "realtime" and stats["frames"] == FRAMES
    late = stats["late_positions"]
    assert set(late) == {f"camera_{i}" for i in topics.CAMERA_IDS}
    assert all(isinstance(n, int) and 0 <= n <= FRAMES - 1 for n in late.values())
    assert isinstance(stats["missed_ticks"], int) and stats["missed_ticks"] >= 0
    summary = json.loads((realtime_run / "summary.json").read_text())
    assert set(summary) == {"algorithm", "seed", "frames", "visual", "motion", "comfort"}
    assert 0.0 < summary["visual"]["M_V"] <= 1.0


def test_realtime_commands_move_the_cameras(realtime_run):
    record = read_run(realtime_run / "bag")
    assert record.complete and record.n_frames > FRAMES // 2
    travelled_mm = np.abs(np.diff(record.camera_wall_mm, axis=0)).sum(axis=(0, 2))
    assert np.all(travelled_mm > 0)  # every random-walking camera left its start
    steps = np.abs(np.diff(record.camera_wall_mm, axis=0))
    assert steps.max() <= SceneConfig().max_step_mm + 1e-9  # the drivers' speed limit held


def test_realtime_sim_finishes_on_its_own_when_no_driver_answers(ros_domain_id, tmp_path):
    stats_path = tmp_path / "stats.json"
    sim = NodeSpec("sim_node", "multicam_sim", "sim_node", "multicam_sim.nodes.sim_node",
                   {"mode": "realtime", "frames": 30, "stats_path": str(stats_path)},
                   ends_episode=True)  # fmt: skip
    with Launcher([sim], ros_domain_id, tmp_path / "logs") as launcher:
        launcher.wait_for_episode(timeout_s=120)
    stats = json.loads(stats_path.read_text())
    assert stats["frames"] == 30
    # Nobody answered: every frame after the first went ahead with the held positions.
    assert stats["late_positions"] == {f"camera_{i}": 29 for i in topics.CAMERA_IDS}


def test_start_positions_are_what_a_static_realtime_graph_holds(tmp_path):
    out = tmp_path / "static"
    assert cli.main(["run", "--algorithm", "static", "--mode", "realtime", "--frames", "30",
                     "--out", str(out)]) == 0  # fmt: skip
    record = read_run(out / "bag")
    start = start_positions(SceneConfig())
    np.testing.assert_array_equal(record.camera_wall_mm, np.repeat(start[None], record.n_frames, 0))
