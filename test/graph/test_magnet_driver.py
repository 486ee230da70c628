"""magnet_driver_node over real DDS: rejections, e-stop, watchdog, parameters.

One real driver process (camera 1, sim backend, lockstep) per test; the probe node plays
the policy, the other two drivers and the e-stop button.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Bool

from multicam_common import topics
from multicam_common.ros import convert
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

from helpers.driver_probe import FPS, Probe, node_env, node_process

DRIVER = "multicam_sim.nodes.magnet_driver_node"
START_MM = start_positions(SceneConfig())
STILL = (0.0, 0.0)


def diagnostics_when(probe: Probe, condition) -> dict[str, str]:
    assert probe.spin_until(lambda: condition(probe.latest_diagnostics(1)), timeout_s=30.0), (
        f"diagnostics never matched; last: {probe.latest_diagnostics(1)}"
    )
    return probe.latest_diagnostics(1)


def test_driver_rejects_nan_inf_and_oversized_commands_and_keeps_its_last_valid_position(
    probe: Probe, ros_domain_id: int, tmp_path
) -> None:
    with node_process(DRIVER, {"camera_id": 1}, ros_domain_id, tmp_path, "magnet_driver_1"):
        assert probe.wait_for_drivers()
        moved = probe.step_camera_1(0, (1e-3, 0.0))
        np.testing.assert_array_equal(moved, START_MM[0] + [1.0, 0.0])
        bad_steps = [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0), (2e-3, 0.0), (0.0, -1e3)]
        for frame, step in enumerate(bad_steps, start=1):
            # Every rejected command is still answered (lockstep must not stall), held.
            np.testing.assert_array_equal(probe.step_camera_1(frame, step), moved)
        after = probe.step_camera_1(len(bad_steps) + 1, (0.0, -1e-3))
        np.testing.assert_array_equal(after, moved + [0.0, -1.0])

        status = diagnostics_when(probe, lambda d: d.get("rejected_total") == "5")
        assert status["rejected_not_finite"] == "3"
        assert status["rejected_oversized"] == "2"
        assert status["commands_applied"] == str(len(bad_steps) + 2)


def test_estop_holds_position_until_released(probe: Probe, ros_domain_id: int, tmp_path) -> None:
    with node_process(DRIVER, {"camera_id": 1}, ros_domain_id, tmp_path, "magnet_driver_1"):
        assert probe.wait_for_drivers()
        moved = probe.step_camera_1(0, (0.0, 1e-3))
        probe.estop.publish(Bool(data=True))
        status = diagnostics_when(probe, lambda d: d.get("estop") == "true")
        assert status["level"] == "1" and status["state"] == "estop"
        for frame in (1, 2, 3):
            np.testing.assert_array_equal(probe.step_camera_1(frame, (1e-3, 1e-3)), moved)
        probe.estop.publish(Bool(data=False))
        status = diagnostics_when(probe, lambda d: d.get("estop") == "false")
        assert status["estop_frames"] == "3"
        np.testing.assert_array_equal(probe.step_camera_1(4, (1e-3, 0.0)), moved + [1.0, 0.0])


def test_watchdog_holds_position_when_commands_stop_and_clears_on_the_next(
    probe: Probe, ros_domain_id: int, tmp_path
) -> None:
    with node_process(
        DRIVER, {"camera_id": 1, "watchdog_s": 0.3}, ros_domain_id, tmp_path, "magnet_driver_1"
    ):
        assert probe.wait_for_drivers()
        moved = probe.step_camera_1(0, (-1e-3, 0.0))
        status = diagnostics_when(probe, lambda d: d.get("state") == "watchdog")
        assert status["level"] == "1" and status["watchdog_trips"] == "1"
        assert (float(status["x_mm"]), float(status["y_mm"])) == pytest.approx(
            tuple(moved), abs=1e-6
        )
        np.testing.assert_array_equal(probe.step_camera_1(1, STILL), moved)
        assert diagnostics_when(probe, lambda d: d.get("state") == "running")["watchdog"] == "false"


def test_bad_parameter_at_start_up_exits_with_the_reason(ros_domain_id: int) -> None:
    result = subprocess.run(
        [sys.executable, "-m", DRIVER, "--ros-args", "-p", "camera_id:=7"],
        check=False,
        env=node_env(ros_domain_id),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "camera_id" in result.stderr and "[1, 3]" in result.stderr


def test_bad_parameter_set_at_run_time_is_rejected_with_a_reason(
    probe: Probe, ros_domain_id: int, tmp_path
) -> None:
    with node_process(DRIVER, {"camera_id": 1}, ros_domain_id, tmp_path, "magnet_driver_1"):
        assert probe.wait_for_drivers()
        client = AsyncParameterClient(probe.node, "/multicam/magnet_driver_1")
        assert probe.spin_until(lambda: client.services_are_ready(), timeout_s=60.0)

        def set_one(name: str, value: object):
            future = client.set_parameters([Parameter(name, value=value)])
            assert probe.spin_until(future.done, timeout_s=60.0)
            return future.result().results[0]

        negative = set_one("watchdog_s", -1.0)
        assert not negative.successful and "watchdog_s" in negative.reason
        read_only = set_one("camera_id", 2)
        assert not read_only.successful and "read-only" in read_only.reason.lower()
        accepted = set_one("watchdog_s", 0.2)
        assert accepted.successful
        # The accepted value is in force: the watchdog now trips after 0.2 s.
        probe.step_camera_1(0, STILL)
        status = diagnostics_when(probe, lambda d: d.get("state") == "watchdog")
        assert "0.2 s" in status["message"]


def test_lag_time_constant_gives_the_first_order_step_response(
    probe: Probe, ros_domain_id: int, tmp_path
) -> None:
    parameters = {"camera_id": 1, "lag_time_constant_s": 0.1}
    with node_process(DRIVER, parameters, ros_domain_id, tmp_path, "magnet_driver_1"):
        assert probe.wait_for_drivers()
        reached = probe.step_camera_1(0, (1e-3, 0.0)) - START_MM[0]
        # One frame (1/30 s) of a 0.1 s lag towards a 1 mm step: 1 - exp(-1/3) of it.
        assert reached[0] == pytest.approx(1.0 - math.exp(-1.0 / 3.0), abs=1e-6)
        assert reached[1] == 0.0


@pytest.mark.realtime
def test_realtime_driver_answers_a_frame_whose_peer_commands_never_come(
    ros_domain_id: int, tmp_path
) -> None:
    probe = Probe(ros_domain_id, mode="realtime", drivers=(1,))
    try:
        parameters = {"camera_id": 1, "mode": "realtime"}
        with node_process(DRIVER, parameters, ros_domain_id, tmp_path, "magnet_driver_1"):
            assert probe.wait_for_drivers()
            for camera_id in (2, 3):  # fresh peer positions (a stale peer means hold)
                probe.publish_peer(camera_id, 0, START_MM[camera_id - 1])
            header = convert.header(0, FPS, topics.WALL_FRAME)
            probe.cmd[1].publish(convert.vector_to_message((0.0, 1e-3), header))
            np.testing.assert_array_equal(probe.wait_position(1, 1), START_MM[0] + [0.0, 1.0])
            status = diagnostics_when(probe, lambda d: d.get("late_frames") == "1")
            assert status["commands_applied"] == "1"
    finally:
        probe.close()


def test_a_hand_started_driver_obeys_a_default_qos_publisher(
    probe: Probe, ros_domain_id: int, tmp_path
) -> None:
    """What ``ros2 topic pub`` or a plain ``create_publisher(type, topic, 10)`` offers:
    reliable, volatile, keep-last 10. The driver's control topics must accept it."""
    node = probe.node
    cmd = {i: node.create_publisher(Vector3Stamped, topics.camera_cmd(i), 10) for i in (1, 2, 3)}
    peers = {i: node.create_publisher(PointStamped, topics.magnet_position(i), 10) for i in (2, 3)}
    with node_process(DRIVER, {"camera_id": 1}, ros_domain_id, tmp_path, "magnet_driver_1"):
        assert probe.spin_until(
            lambda: all(p.get_subscription_count() >= 1 for p in [*cmd.values(), *peers.values()])
        )
        expected = START_MM[0]
        for frame in range(3):
            if frame:
                for i in (2, 3):
                    header = convert.header(frame, FPS, topics.WALL_FRAME)
                    peers[i].publish(convert.point_to_message(START_MM[i - 1] / 1000.0, header))
            for i in (1, 2, 3):
                step = (1e-3, 0.0) if i == 1 else STILL
                header = convert.header(frame, FPS, topics.WALL_FRAME)
                cmd[i].publish(convert.vector_to_message(step, header))
            expected = expected + [1.0, 0.0]
            np.testing.assert_array_equal(probe.wait_position(1, frame + 1), expected)
    log = (tmp_path / "magnet_driver_1.log").read_text()
    assert "incompatible" not in log.lower()


def test_a_driver_restarted_into_a_live_lockstep_graph_replays_no_history(
    probe: Probe, ros_domain_id: int, tmp_path
) -> None:
    with node_process(DRIVER, {"camera_id": 1}, ros_domain_id, tmp_path, "magnet_driver_1"):
        assert probe.wait_for_drivers()
        for frame in range(4):
            probe.step_camera_1(frame, (0.0, 1e-3))
    probe.positions[1].clear()
    probe.diagnostics.clear()
    restart = tmp_path / "restart"
    restart.mkdir()
    with node_process(DRIVER, {"camera_id": 1}, ros_domain_id, restart, "magnet_driver_1"):
        assert probe.wait_for_drivers()
        probe.wait_position(1, 0)  # the new driver's start-up report
        for camera_id in (2, 3):  # the live graph is at frame 4
            probe.publish_peer(camera_id, 4, START_MM[camera_id - 1])
        probe.command(4, [(0.0, 1e-3), STILL, STILL])
        status = diagnostics_when(probe, lambda d: d.get("rejected_out_of_sequence") == "1")
        assert status["commands_applied"] == "0"
        # Nothing old was replayed to it (volatile topics), and it acted on nothing.
        assert sorted(probe.positions[1]) == [0]
        np.testing.assert_array_equal(probe.positions[1][0], START_MM[0])


def test_a_stopped_driver_leaves_the_graph_at_once(
    probe: Probe, ros_domain_id: int, tmp_path
) -> None:
    # Its process shuts its executor, nodes and context down before it exits
    # (runtime.run_nodes): the probe sees its writer go at once, not when its 20 s lease
    # runs out.
    position = topics.magnet_position(1)
    with node_process(
        DRIVER, {"camera_id": 1}, ros_domain_id, tmp_path, "magnet_driver_1"
    ) as driver:
        assert probe.wait_for_drivers()
        assert probe.node.count_publishers(position) == 1
        driver.send_signal(signal.SIGINT)
        assert driver.wait(timeout=10) == 0
    assert probe.spin_until(lambda: probe.node.count_publishers(position) == 0, timeout_s=10.0)
