"""The magnet drivers' lifecycle, driven from an outside node through the standard services.

A real driver process (ros2_control backend, against the ros2_control stand-in) started
with ``autostart:=false``; the test's node calls ``~/change_state`` and ``~/get_state``
(:class:`multicam_common.ros.lifecycle.LifecycleClient`, what ``ros2 lifecycle`` calls)
and listens to ``~/transition_event``. Then a realtime graph run in which the outside
node deactivates a driver in the middle of the run and activates it again.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PointStamped
from lifecycle_msgs.msg import TransitionEvent
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.lifecycle import STATES, LifecycleClient

from helpers.commands import MULTICAM, multicam_run_argv
from helpers.driver_probe import START_MM, Probe, node_env, node_process
from helpers.ros2_control_stand_in import CONFIG, GANTRIES, Ros2ControlStack, driver_parameters
from helpers.services import ask_until_answered

DRIVER = "multicam_sim.nodes.magnet_driver_node"
GRID_MM = 1e-6  # the 1 nm grid of reported positions (multicam_common.units.quantise_mm)


class Operator:
    """The outside node's view of one driver: its lifecycle services and events."""

    def __init__(self, node: Node, spin_until, name: str) -> None:
        self.client = LifecycleClient(node, name)
        self.spin_until = spin_until
        self.events: list[tuple[str, str]] = []
        node.create_subscription(
            TransitionEvent,
            f"{name}/transition_event",
            lambda m: self.events.append((m.start_state.label, m.goal_state.label)),
            10,
        )
        assert spin_until(self.client.ready, 60.0), f"no lifecycle services of {name}"

    def state(self) -> str:
        # get_state changes nothing, so it is safe to ask again
        wait = lambda future, timeout_s: self.spin_until(future.done, timeout_s)
        answer = ask_until_answered(self.client.get_state, wait, "get_state")
        return answer.current_state.label

    def change(self, label: str) -> bool:
        future = self.client.change_state(label)
        assert self.spin_until(future.done, 30.0), f"no answer to {label}"
        return future.result().success

    def transitions(self) -> set[str]:
        future = self.client.available_transitions()
        assert self.spin_until(future.done, 30.0)
        return {t.transition.label for t in future.result().available_transitions}


def test_an_outside_node_takes_a_driver_through_every_transition_and_finds_each_state(
    probe: Probe, ros_domain_id: int, tmp_path: Path
) -> None:
    stack = Ros2ControlStack(probe.node)
    parameters = driver_parameters(tmp_path / "drivers.yaml")
    arguments = {
        "camera_id": 1,
        "backend": "ros2_control",
        "autostart": "false",
        "watchdog_s": 30.0,
    }
    command = [
        sys.executable,
        "-m",
        DRIVER,
        "--ros-args",
        "--params-file",
        str(parameters),
        "-r",
        "__node:=magnet_driver_1",
        *[a for k, v in arguments.items() for a in ("-p", f"{k}:={v}")],
    ]
    with (tmp_path / "driver.log").open("w") as log:
        process = subprocess.Popen(
            command, env=node_env(ros_domain_id), stdout=log, stderr=subprocess.STDOUT
        )
    try:
        operator = Operator(probe.node, probe.spin_until, "/multicam/magnet_driver_1")
        assert operator.state() == "unconfigured"
        assert operator.transitions() == {"configure", "shutdown"}
        assert operator.change("configure") and operator.state() == "inactive"
        start = probe.wait_position(1, 0)  # it read the magnet (frame 0) ...
        np.testing.assert_array_equal(start, stack.real_mm(GANTRIES[0]))
        assert stack.commands[1] == []  # ... and commanded nothing
        assert operator.change("activate") and operator.state() == "active"
        assert probe.wait_for_drivers()
        moved = probe.step_camera_1(0, (1e-3, 0.0))
        moved = probe.step_camera_1(1, (0.0, 1e-3))
        np.testing.assert_array_equal(moved, start + [1.0, 1.0])

        before = len(stack.commands[1])
        assert operator.change("deactivate") and operator.state() == "inactive"
        assert probe.spin_until(lambda: len(stack.commands[1]) == before + 1)
        held = stack.commands[1][-1]  # deactivating sent one hold, where the magnet was
        np.testing.assert_array_equal(held[1], held[2])
        for frame in (2, 3, 4):  # answered by holding; nothing reaches the controller
            np.testing.assert_array_equal(probe.step_camera_1(frame, (1e-3, 1e-3)), moved)
        assert len(stack.commands[1]) == before + 1
        np.testing.assert_array_equal(stack.real_mm(GANTRIES[0]), moved)
        status = probe.spin_until(lambda: probe.latest_diagnostics(1).get("inactive_frames") == "3")
        assert status and probe.latest_diagnostics(1)["lifecycle"] == "inactive"

        assert operator.change("activate") and operator.state() == "active"
        resumed = probe.step_camera_1(5, (-1e-3, 0.0))  # on from the measured position
        np.testing.assert_array_equal(resumed, moved + [-1.0, 0.0])
        first = stack.commands[1][before + 1]
        assert np.max(np.abs(first[1] - first[2])) <= CONFIG.max_step_mm + 1e-9

        assert operator.transitions() == {"deactivate", "shutdown"}
        assert operator.change("deactivate") and operator.state() == "inactive"
        assert operator.change("cleanup") and operator.state() == "unconfigured"
        controller = f"{GANTRIES[0].controller}/commands"
        assert probe.spin_until(lambda: probe.node.count_publishers(controller) == 0)
        assert operator.change("shutdown") and operator.state() == "finalized"
        goals = [goal for _, goal in operator.events if goal in STATES]
        assert goals == [
            "inactive",
            "active",
            "inactive",
            "active",
            "inactive",
            "unconfigured",
            "finalized",
        ]
        assert process.poll() is None  # finalized, not dead: it waits to be stopped
    finally:
        process.terminate()
        process.wait(timeout=20)


def test_a_bad_parameter_fails_configure_with_the_reason_and_the_driver_stays_up(
    probe: Probe, ros_domain_id: int, tmp_path: Path
) -> None:
    parameters = {
        "camera_id": 1,
        "backend": "ros2_control",
        "autostart": "false",
        "ros2_control.joint_units": "inch",
    }
    with node_process(DRIVER, parameters, ros_domain_id, tmp_path, "magnet_driver_1") as process:
        operator = Operator(probe.node, probe.spin_until, "/multicam/magnet_driver_1")
        assert not operator.change("configure")
        assert operator.state() == "unconfigured"
        assert probe.spin_until(
            lambda: "joint_units" in probe.latest_diagnostics(1).get("fault", "")
        )
        status = probe.latest_diagnostics(1)
        assert status["level"] == "2" and "m, mm" in status["message"]
        assert process.poll() is None


@pytest.mark.realtime
def test_deactivate_in_the_middle_of_a_realtime_run_holds_and_activate_resumes_without_a_jump(
    ros_domain_id: int, tmp_path: Path
) -> None:
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = Node("operator", namespace=topics.NAMESPACE, context=context)
    stack = Ros2ControlStack(node, "ideal")
    positions: dict[int, np.ndarray] = {}
    node.create_subscription(
        PointStamped,
        topics.magnet_position(2),
        lambda m: positions.__setitem__(
            convert.frame_from_stamp(m.header.stamp, CONFIG.fps),
            convert.point_from_message(m)[:2] * 1000.0,
        ),
        QoSProfile(depth=100),
    )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    lock = threading.Lock()
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            with lock:
                executor.spin_once(timeout_sec=0.01)

    def spin_until(condition, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition() and time.monotonic() < deadline:
            time.sleep(0.01)
        return condition()

    def newest() -> int:
        return max(positions, default=-1)

    parameters = driver_parameters(tmp_path / "drivers.yaml")
    spinner = threading.Thread(target=spin)
    spinner.start()
    argv = multicam_run_argv(
        tmp_path / "run",
        mode="realtime",
        frames=300,
        driver_backend="ros2_control",
        driver_params=parameters,
    )
    run = subprocess.Popen(
        [*MULTICAM, *argv],
        env=node_env(ros_domain_id),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        with lock:
            operator = Operator(node, spin_until, "/multicam/magnet_driver_2")
        assert spin_until(lambda: newest() >= 60, 120.0), run.poll()
        assert operator.state() == "active"
        assert operator.change("deactivate")
        deactivated_at = newest()
        assert operator.state() == "inactive"
        assert spin_until(lambda: newest() >= deactivated_at + 15, 60.0)
        quiet_from, real_before = len(stack.commands[2]), stack.real_mm(GANTRIES[1])
        assert spin_until(lambda: newest() >= deactivated_at + 75, 60.0)
        quiet = stack.commands[2][quiet_from:]
        real_after = stack.real_mm(GANTRIES[1])
        assert operator.state() == "inactive"
        assert operator.change("activate")
        activated_at = newest()
        assert operator.state() == "active"
        output, _ = run.communicate(timeout=240)
    finally:
        if run.poll() is None:
            run.terminate()
            run.wait(timeout=60)
        stop.set()
        spinner.join()
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert run.returncode == 0, output[-3000:]
    assert quiet == [], quiet  # no command at all while inactive
    np.testing.assert_array_equal(real_after, real_before)  # the magnet held
    frames = sorted(positions)
    # The magnet held while inactive: 45 frames or more in a row at the held position. The
    # stretch is found in the positions, not placed by deactivated_at: this process hears the
    # graph late under load (0.5 s once: frames of the move before the hold fell inside).
    # "At" is within the 1 nm grid of the reported positions: the stand-in's own position of
    # the held magnet once differed from the reported one in its last bits (a fresh run's
    # every window frame printed as the same -15.990381, -6.5 and compared unequal).
    window = [t for t in frames if deactivated_at <= t <= deactivated_at + 90]
    longest = run_length = 0
    for t in window:
        held = np.allclose(positions[t], real_before, rtol=0.0, atol=GRID_MM)
        run_length = run_length + 1 if held else 0
        longest = max(longest, run_length)
    assert longest >= 45, (real_before, [positions[t] for t in window])
    later = [positions[t] for t in frames if t > activated_at]
    assert later and any(not np.array_equal(p, real_before) for p in later)  # it moves again
    steps = np.abs(np.diff([positions[t] for t in frames], axis=0)).max(axis=1)
    assert steps.max() <= CONFIG.max_step_mm + 1e-9  # no jump, before, during or after
    assert stack.max_step_mm <= CONFIG.max_step_mm + 1e-6
    assert stack.min_separation_mm >= CONFIG.min_separation_mm - 1e-6


PLUGIN = '''
from pathlib import Path
from multicam_sim.magnet import SimBackend

class Overcurrent(SimBackend):
    """A magnet whose amplifier trips on its third command; it records every hold."""
    commands = 0

    def command(self, target_mm, time_s):
        Overcurrent.commands += 1
        if Overcurrent.commands == 3:
            raise RuntimeError("amplifier overcurrent")
        super().command(target_mm, time_s)

    def hold(self, time_s):
        Path(__file__).with_name("holds.txt").open("a").write(f"{self.position_mm(time_s)}\\n")
        super().hold(time_s)
'''


def test_an_error_while_active_goes_through_errorprocessing_holds_and_reports_the_cause(
    probe: Probe, ros_domain_id: int, tmp_path: Path
) -> None:
    (tmp_path / "acme_magnets.py").write_text(PLUGIN)
    dist_info = tmp_path / "acme_magnets-1.0.dist-info"
    dist_info.mkdir()
    (dist_info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-magnets\nVersion: 1.0\n")
    (dist_info / "entry_points.txt").write_text(
        "[multicam.magnet_backends]\novercurrent = acme_magnets:Overcurrent\n"
    )
    env = {**node_env(ros_domain_id), "PYTHONPATH": str(tmp_path)}
    command = [
        sys.executable,
        "-m",
        DRIVER,
        "--ros-args",
        "-r",
        "__node:=magnet_driver_1",
        "-p",
        "camera_id:=1",
        "-p",
        "backend:=overcurrent",
        "-p",
        "autostart:=false",
    ]
    with (tmp_path / "driver.log").open("w") as log:
        process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
    try:
        operator = Operator(probe.node, probe.spin_until, "/multicam/magnet_driver_1")
        assert operator.change("configure") and operator.change("activate")
        assert probe.wait_for_drivers()
        moved = probe.step_camera_1(0, (1e-3, 0.0))
        probe.step_camera_1(1, (1e-3, 0.0))
        probe.command(2, [(1e-3, 0.0), (0.0, 0.0), (0.0, 0.0)])  # the third command trips
        for camera_id in (2, 3):
            probe.publish_peer(camera_id, 2, START_MM[camera_id - 1])
        assert probe.spin_until(
            lambda: "amplifier overcurrent" in probe.latest_diagnostics(1).get("fault", "")
        ), (tmp_path / "driver.log").read_text()[-2000:]
        status = probe.latest_diagnostics(1)
        assert status["level"] == "2" and status["lifecycle"] == "unconfigured"
        assert operator.state() == "unconfigured"
        assert ("active", "deactivating") in operator.events
        assert ("deactivating", "errorprocessing") in operator.events
        assert ("errorprocessing", "unconfigured") in operator.events
        assert (tmp_path / "holds.txt").read_text().strip()  # it held before it let go
        held = moved + [1.0, 0.0]  # where the magnet was when the amplifier tripped
        np.testing.assert_array_equal(probe.positions[1][2], held)
        assert all(np.array_equal(probe.positions[1][t], held) for t in probe.positions[1] if t > 2)
        assert operator.change("configure")  # and can be configured again
        assert probe.spin_until(lambda: probe.latest_diagnostics(1).get("fault") == "")
        assert process.poll() is None
    finally:
        process.terminate()
        process.wait(timeout=20)


def test_multicam_lifecycle_gets_and_changes_a_driver_s_state_from_the_command_line(
    ros_domain_id: int, tmp_path: Path
) -> None:
    def lifecycle(*arguments: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [*MULTICAM, "lifecycle", *arguments],
            env=node_env(ros_domain_id),
            capture_output=True,
            text=True,
            timeout=120,
        )

    parameters = {"camera_id": 1, "autostart": "false"}
    with node_process(DRIVER, parameters, ros_domain_id, tmp_path, "magnet_driver_1"):
        result = lifecycle("--timeout", "60", "magnet_driver_1", "get", "configure", "activate")
        assert result.returncode == 0, result.stderr
        lines = result.stdout.strip().splitlines()
        assert lines[0].startswith("/multicam/magnet_driver_1: unconfigured [1]")
        assert lines[1].startswith("/multicam/magnet_driver_1: inactive [2]")
        assert lines[2] == (
            "/multicam/magnet_driver_1: active [3]; transitions: deactivate, shutdown"
        )
        refused = lifecycle("/multicam/magnet_driver_1", "cleanup")  # not from active
        assert refused.returncode == 1 and "refused cleanup" in refused.stderr
    missing = lifecycle("--timeout", "1", "magnet_driver_9")
    assert missing.returncode == 2 and "no lifecycle services" in missing.stderr
    assert lifecycle("magnet_driver_1", "reboot").returncode == 2
