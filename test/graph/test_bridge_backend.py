"""The bridge backend against stand-in actuation stacks: real rclpy nodes over DDS.

A stand-in stack subscribes to ``camera_i/magnet/setpoint`` and answers on
``camera_i/magnet/feedback`` with the position it "measures", after each setpoint and
every 0.1 s. The ideal one echoes each setpoint; a sluggish one only gets half way. With
the ideal one, a whole lockstep ``multicam run --driver-backend bridge`` equals the
sim-backend run. (The fault-injection suite is test/graph/test_fault_injection.py.)
"""

from __future__ import annotations

import json
import re
import threading
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Header

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.qos import topic_qos
from multicam_common.units import quantise_mm
from multicam_metrics import bags
from multicam_metrics.bags import BagReader
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

from helpers.commands import multicam_run_argv, run_multicam
from helpers.driver_probe import FPS, Probe, node_env, node_process

DRIVER = "multicam_sim.nodes.magnet_driver_node"
START_MM = start_positions(SceneConfig())


class StandInStack:
    """An actuation stack for some cameras: each setpoint answered by one feedback, and
    the measured position published every 0.1 s (stamped with the newest setpoint's stamp).

    ``gain`` 1 echoes the setpoint (an ideal stack); 0.5 moves half way from the last
    measured position (a sluggish one). The magnets start at the start triangle.
    """

    def __init__(self, node: Node, camera_ids: tuple[int, ...], mode: str, gain: float = 1.0):
        self.gain = gain
        self.setpoints: dict[int, list[tuple[int, np.ndarray]]] = {i: [] for i in camera_ids}
        self.measured = {i: START_MM[i - 1].copy() for i in camera_ids}
        self.stamps = {i: convert.stamp_from_frame(0, FPS) for i in camera_ids}
        self.feedback = {}
        for i in camera_ids:
            topic = topics.magnet_feedback(i)
            self.feedback[i] = node.create_publisher(PointStamped, topic, topic_qos(topic, mode))
            node.create_subscription(
                PointStamped,
                topics.magnet_setpoint(i),
                lambda m, i=i: self.on_setpoint(i, m),
                topic_qos(topics.magnet_setpoint(i), mode),
            )
        node.create_timer(0.1, self.publish_all)

    def on_setpoint(self, camera_id: int, message: PointStamped) -> None:
        target_mm = quantise_mm(convert.point_from_message(message)[:2] * 1000.0)
        frame = convert.frame_from_stamp(message.header.stamp, FPS)
        self.setpoints[camera_id].append((frame, target_mm))
        previous = self.measured[camera_id]
        self.measured[camera_id] = quantise_mm(previous + self.gain * (target_mm - previous))
        self.stamps[camera_id] = message.header.stamp
        self.publish(camera_id)

    def publish(self, camera_id: int) -> None:
        header = Header(stamp=self.stamps[camera_id], frame_id=topics.WALL_FRAME)
        reply = convert.point_to_message(self.measured[camera_id] / 1000.0, header)
        self.feedback[camera_id].publish(reply)

    def publish_all(self) -> None:
        for camera_id in self.feedback:
            self.publish(camera_id)


def bridge_driver(domain_id: int, tmp_path: Path, **parameters: object):
    """The driver process of camera 1 on the bridge backend."""
    parameters = {"camera_id": 1, "backend": "bridge", **parameters}
    return node_process(DRIVER, parameters, domain_id, tmp_path, "magnet_driver_1")


def test_ideal_stack_gives_the_sim_backend_positions_and_gets_frame_stamped_setpoints(
    probe: Probe, ros_domain_id: int, tmp_path: Path
) -> None:
    stack = StandInStack(probe.node, (1,), "lockstep")
    with bridge_driver(ros_domain_id, tmp_path):
        assert probe.wait_for_drivers()
        expected = START_MM[0].copy()
        for frame, step in enumerate([(1, 0), (1, 1), (0, -1), (-1, 0), (0, 0)]):
            expected = expected + step
            np.testing.assert_array_equal(
                probe.step_camera_1(frame, np.asarray(step) / 1000.0), expected
            )
    frames = [frame for frame, _ in stack.setpoints[1]]
    assert frames == [1, 2, 3, 4, 5]  # nothing at start-up (at the triangle), then one per
    # frame, stamped with the frame it is for
    np.testing.assert_array_equal(stack.setpoints[1][-1][1], expected)


def test_driver_reports_what_a_sluggish_stack_measures_not_what_it_asked_for(
    probe: Probe, ros_domain_id: int, tmp_path: Path
) -> None:
    StandInStack(probe.node, (1,), "lockstep", gain=0.5)
    with bridge_driver(ros_domain_id, tmp_path):
        assert probe.wait_for_drivers()
        first = probe.step_camera_1(0, np.array([1, 0]) / 1000.0)
        np.testing.assert_array_equal(first, START_MM[0] + [0.5, 0.0])
        # The next target starts from the measured position: half way again.
        second = probe.step_camera_1(1, np.array([1, 0]) / 1000.0)
        np.testing.assert_array_equal(second, START_MM[0] + [1.0, 0.0])


def test_watchdog_sends_the_measured_position_as_a_hold_setpoint(
    probe: Probe, ros_domain_id: int, tmp_path: Path
) -> None:
    stack = StandInStack(probe.node, (1,), "lockstep", gain=0.5)
    with bridge_driver(ros_domain_id, tmp_path, watchdog_s=0.3):
        assert probe.wait_for_drivers()
        measured = probe.step_camera_1(0, np.array([1, 0]) / 1000.0)
        sent = len(stack.setpoints[1])
        assert probe.spin_until(lambda: len(stack.setpoints[1]) > sent, timeout_s=30.0)
        np.testing.assert_array_equal(stack.setpoints[1][sent][1], measured)
        assert probe.spin_until(lambda: probe.latest_diagnostics(1).get("state") == "watchdog")
        assert probe.latest_diagnostics(1)["backend"] == "bridge"


def multicam_run(out: Path, domain_id: int, backend: str, frames: int, check: bool = True):
    """``multicam run --compose`` as a user starts it, with ROS_DOMAIN_ID exported (no
    --domain-id); the stack is what is under test, not the process boundaries."""
    argv = multicam_run_argv(out, seed=1000, frames=frames, driver_backend=backend, compose=True)
    result = run_multicam(argv, env=node_env(domain_id))
    if not check:
        return result
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"ROS_DOMAIN_ID={domain_id} (from the environment)" in result.stderr
    return json.loads((out / "summary.json").read_text())


def test_a_bridge_run_with_no_stack_says_so_within_the_feedback_timeout(
    ros_domain_id: int, tmp_path: Path
) -> None:
    result = multicam_run(tmp_path / "run", ros_domain_id, "bridge", 30, check=False)
    assert result.returncode == 2
    # Whichever driver gives up first (all three time out alike) names its own topic.
    silent = (
        r"no actuation stack answers on /multicam/camera_[123]/magnet/setpoint "
        rf"\(domain {ros_domain_id}\)"
    )
    assert re.search(silent, result.stderr), result.stderr[-2000:]


def test_lockstep_run_on_the_bridge_with_an_ideal_stack_equals_the_sim_backend_run(
    ros_domain_id: int, tmp_path: Path
) -> None:
    frames = 60
    sim_summary = multicam_run(tmp_path / "sim", ros_domain_id, "sim", frames)

    probe = Probe(ros_domain_id, drivers=(1, 2, 3))
    stack = StandInStack(probe.node, topics.CAMERA_IDS, "lockstep")
    executor = SingleThreadedExecutor(context=probe.context)
    executor.add_node(probe.node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        bridge_summary = multicam_run(tmp_path / "bridge", ros_domain_id, "bridge", frames)
    finally:
        stop.set()
        spinner.join()
        executor.shutdown()
        probe.close()

    assert bridge_summary == sim_summary
    sim_run = bags.read_run(tmp_path / "sim" / "bag")
    bridge_run = bags.read_run(tmp_path / "bridge" / "bag")
    for i in topics.CAMERA_IDS:  # each frame's new position was the stack's setpoint
        targets = {frame: target for frame, target in stack.setpoints[i]}
        for frame in range(1, frames):
            np.testing.assert_array_equal(targets[frame], bridge_run.camera_wall_mm[frame, i - 1])
    with BagReader(tmp_path / "bridge" / "bag") as bag:  # the audit trail
        for i in topics.CAMERA_IDS:
            for topic in (topics.magnet_setpoint(i), topics.magnet_feedback(i)):
                assert bag.topics[topic].message_count >= frames - 1, topic
    assert bridge_run.frames_present == sim_run.frames_present == frames
    np.testing.assert_array_equal(bridge_run.camera_wall_mm, sim_run.camera_wall_mm)
    np.testing.assert_array_equal(bridge_run.actions, sim_run.actions)
    np.testing.assert_array_equal(bridge_run.n_views, sim_run.n_views)
    assert np.any(sim_run.camera_wall_mm != sim_run.camera_wall_mm[0])  # the cameras did move
