"""The ros2_control backend and the driver's lifecycle hooks, without ROS.

A stand-in stack in plain Python plays the controller and joint_state_broadcaster: it
takes each command, moves its joints (ideally, or at a limited rate) and reports every
joint it has, in an order of its own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from multicam_sim import magnet
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig
from multicam_sim.magnet.ros2_control import JOINT_TRAJECTORY, PARAMETERS

CONFIG = SceneConfig()
START = start_positions(CONFIG)
NAMES = ["gantry_y", "tool_roll", "gantry_x"]  # not the controller's order, and one more


class Stack:
    """A forward position controller over joints ``gantry_x`` (mm, reversed) and
    ``gantry_y`` (mm) plus one joint of another robot, reported in ``NAMES`` order."""

    def __init__(self, start_mm: np.ndarray, rate_mm: float = math.inf) -> None:
        self.joints = {"gantry_x": -start_mm[0], "gantry_y": start_mm[1], "tool_roll": 0.3}
        self.rate_mm = rate_mm
        self.commands: list[list[float]] = []
        self.handler = None
        self.time_s = 0.0

    def publish_command(self, positions) -> None:
        self.commands.append(list(positions))
        for name, value in zip(("gantry_x", "gantry_y"), positions, strict=True):
            move = np.clip(value - self.joints[name], -self.rate_mm, self.rate_mm)
            self.joints[name] += float(move)

    def subscribe_states(self, handler) -> None:
        self.handler = handler

    def broadcast(self, step_s: float = 0.01, **overrides) -> None:
        self.time_s += step_s
        joints = {**self.joints, **overrides}
        names = [name for name in NAMES if name in joints]
        self.handler(names, [joints[name] for name in names], self.time_s, 0.0)


def backend_for(stack: Stack, **parameters) -> magnet.Ros2ControlBackend:
    settings = magnet.Ros2ControlSettings.from_parameters(
        {
            "joints": ["gantry_x", "gantry_y"],
            "joint_units": "mm",
            "axis_signs": [-1.0, 1.0],
            **parameters,
        },
        camera_id=1,
        fps=CONFIG.fps,
    )
    return magnet.Ros2ControlBackend(settings, stack, config=CONFIG)


def test_the_joint_map_round_trips_exactly_and_holds_the_other_controller_joints() -> None:
    joint_map = magnet.JointMap(("lift", "x", "y"), "x", "y", "m", (1.0, -1.0), (2.5, -1.0))
    wall = np.array([12.345678, -7.000001])
    values = joint_map.axis_values(wall)
    np.testing.assert_array_equal(joint_map.wall_mm(values), wall)
    assert joint_map.command(wall, {"lift": 0.04}) == [0.04, *values.tolist()]


@pytest.mark.parametrize(
    ("parameters", "named"),
    [
        ({"controller_type": "effort"}, "controller_type"),
        ({"x_joint": "elbow"}, "x_joint"),
        ({"joint_units": "inch"}, "joint_units"),
        ({"axis_signs": [2.0, 1.0]}, "axis_signs"),
        ({"joints": ["a", "a"]}, "joints"),
        ({"state_settle_s": 0.0}, "state_settle_s"),
        ({"controller_topic": "relative"}, "controller_topic"),
    ],
)
def test_bad_settings_name_the_parameter(parameters: dict, named: str) -> None:
    with pytest.raises(magnet.DriverParameterError, match=f"ros2_control.{named}"):
        magnet.Ros2ControlSettings.from_parameters(parameters, 1, CONFIG.fps)


def test_default_settings_follow_the_camera_and_the_controller_type() -> None:
    settings = magnet.Ros2ControlSettings.from_parameters({}, 2, CONFIG.fps)
    assert settings.command_topic == "/camera_2_magnet_controller/commands"
    assert settings.joint_map.axis_joints == ("camera_2_magnet_x", "camera_2_magnet_y")
    trajectory = magnet.Ros2ControlSettings.from_parameters(
        {"controller_type": JOINT_TRAJECTORY}, 2, CONFIG.fps
    )
    assert trajectory.command_topic == "/camera_2_magnet_controller/joint_trajectory"
    assert trajectory.trajectory_duration_s == pytest.approx(1.0 / CONFIG.fps)
    assert {name for name, _, _ in PARAMETERS} >= {"joints", "x_joint", "joint_units"}


def test_the_backend_reads_first_and_answers_a_command_only_with_a_newer_state() -> None:
    stack = Stack(START[0])
    backend = backend_for(stack)
    assert backend.position_mm(0.0) is None  # nothing measured yet
    stack.broadcast()
    np.testing.assert_array_equal(backend.position_mm(0.0), START[0])
    old_time = stack.time_s
    backend.command(START[0] + [1.0, 0.0], 0.0)
    assert stack.commands[-1] == [-(START[0][0] + 1.0), START[0][1]]  # controller order, mm
    assert backend.position_mm(0.0) is None
    stack.handler(NAMES, [START[0][1], 0.3, -START[0][0]], old_time, 0.0)  # an old state
    assert backend.position_mm(0.0) is None
    stack.broadcast()
    np.testing.assert_array_equal(backend.position_mm(0.0), START[0] + [1.0, 0.0])


def test_a_stack_that_stops_short_is_reported_where_it_stood_still_for_the_settle_time() -> None:
    stack = Stack(START[0], rate_mm=0.25)
    backend = backend_for(stack, state_settle_s=0.05)
    stack.broadcast()
    backend.command(START[0] + [1.0, 0.0], 0.0)  # it moves 0.25 mm and stops there
    stack.broadcast(0.01)
    stack.broadcast(0.04)
    assert backend.position_mm(0.0) is None  # off target, still for 0.04 s only
    stack.broadcast(0.01)
    np.testing.assert_array_equal(backend.position_mm(0.0), START[0] + [0.25, 0.0])


def test_a_magnet_still_on_its_way_answers_nothing_however_long_it_takes() -> None:
    stack = Stack(START[0])
    backend = backend_for(stack, state_settle_s=0.05)
    stack.broadcast()
    backend.command(START[0] + [1.0, 0.0], 0.0)
    for step in range(1, 10):  # 0.1 mm per state, for ever longer than the settle time
        stack.joints["gantry_x"] = -(START[0][0] + 0.1 * step)
        stack.broadcast(0.05)
        assert backend.position_mm(0.0) is None
    stack.joints["gantry_x"] = -(START[0][0] + 1.0)
    stack.broadcast(0.05)
    np.testing.assert_array_equal(backend.position_mm(0.0), START[0] + [1.0, 0.0])


def test_a_command_the_transport_still_keeps_is_answered_by_no_state() -> None:
    stack = Stack(START[0], rate_mm=0.0)  # the controller has not subscribed: no motion
    backend = backend_for(stack, state_settle_s=0.05)
    stack.broadcast()
    stack.pending = True
    backend.command(START[0] + [1.0, 0.0], 0.0)
    for _ in range(20):
        stack.broadcast(0.05)
    assert backend.position_mm(0.0) is None  # standing still, but the command never went
    stack.pending = False
    stack.broadcast(0.05)
    stack.broadcast(0.05)
    np.testing.assert_array_equal(backend.position_mm(0.0), START[0])  # sent: it stood still


def test_implausible_partial_or_reordered_states_are_counted_and_ignored() -> None:
    stack = Stack(START[0])
    backend = backend_for(stack)
    stack.broadcast()
    stack.broadcast(gantry_x=math.nan)
    stack.broadcast(gantry_y=START[0][1] * 1000.0)  # m where mm are due
    stack.handler(["gantry_x"], [0.0], stack.time_s + 1.0, 0.0)  # y missing
    stack.handler(["gantry_x", "gantry_y"], [0.0], stack.time_s + 1.0, 0.0)  # malformed
    stack.handler(NAMES, [0.0, 0.0, 0.0], stack.time_s - 1.0, 0.0)  # older than the newest
    stack.handler(["another_robot"], [1.0], stack.time_s + 1.0, 0.0)  # not ours: skipped
    assert dict(backend.rejected_feedback) == {
        magnet.NOT_FINITE: 1,
        magnet.OUT_OF_RANGE: 1,
        "missing_joint": 1,
        "malformed": 1,
        magnet.OUT_OF_ORDER: 1,
    }
    np.testing.assert_array_equal(backend.position_mm(0.0), START[0])
    assert backend.state_count == 1


class IdealGraph:
    """Three drivers, each on the ros2_control backend of its own ideal stand-in stack."""

    def __init__(self, **options) -> None:
        self.stacks = [Stack(START[i]) for i in range(3)]
        self.drivers = []
        for i, stack in enumerate(self.stacks):
            backend = backend_for(stack)
            driver = magnet.MagnetDriver(
                i + 1, backend, CONFIG, backend_name="ros2_control", **options
            )
            backend._notify = lambda d=driver: self.deliver(d, d.on_measurement(0.0))
            self.drivers.append(driver)
        self.reports: dict[int, dict[int, np.ndarray]] = {1: {}, 2: {}, 3: {}}
        for driver in self.drivers:
            self.deliver(driver, driver.start(0.0))
        self.broadcast()

    def broadcast(self) -> None:
        for stack in self.stacks:
            stack.broadcast()

    def deliver(self, driver, reports) -> None:
        for report in reports:
            self.reports[driver.camera_id][report.frame] = report.position_mm
            for peer in self.drivers:
                if peer is not driver:
                    self.deliver(
                        peer,
                        peer.on_peer_position(
                            driver.camera_id, report.frame, report.position_mm, 0.0
                        ),
                    )

    def command(self, frame: int, steps_mm: np.ndarray) -> np.ndarray:
        for camera_id in (1, 2, 3):
            for driver in self.drivers:
                step_m = np.asarray(steps_mm[camera_id - 1], dtype=np.float64) / 1000.0
                self.deliver(driver, driver.on_command(camera_id, frame, step_m, 0.0))
        self.broadcast()
        return np.array([self.reports[i].get(frame + 1, [np.nan] * 2) for i in (1, 2, 3)])


def test_drivers_on_ideal_ros2_control_stacks_move_exactly_as_on_the_sim_backend() -> None:
    from test_magnet_core import Graph

    stacks, sim = IdealGraph(), Graph()
    rng = np.random.default_rng(11)
    for frame in range(200):
        steps = rng.integers(-1, 2, size=(3, 2)).astype(np.float64)
        np.testing.assert_array_equal(stacks.command(frame, steps), sim.command(frame, steps))
    for stack, driver in zip(stacks.stacks, stacks.drivers, strict=True):
        real = np.array([-stack.joints["gantry_x"], stack.joints["gantry_y"]])
        np.testing.assert_array_equal(real, driver.position_mm)


def test_an_inactive_driver_reads_but_neither_walks_nor_is_ready_until_activated() -> None:
    stack = Stack(START[0] + [3.0, 0.0])
    driver = magnet.MagnetDriver(1, backend_for(stack), CONFIG, active=False)
    backend = driver.backend
    backend._notify = lambda: driver.on_measurement(0.0)
    assert driver.start(0.0) == []
    stack.broadcast()
    for camera_id in (2, 3):  # the peers' frame-0 reports (the walk keeps away from them)
        driver.on_peer_position(camera_id, 0, START[camera_id - 1], 0.0)
    driver.tick(0.5)
    assert stack.commands == [] and not driver.ready and driver.state == "inactive"
    driver.activate(1.0)
    assert len(stack.commands) == 1  # the walk to the start corner begins, at the limit
    assert stack.commands[0][0] == pytest.approx(-(START[0][0] + 2.0))


def test_deactivate_holds_once_then_answers_by_holding_and_activate_goes_on_from_there() -> None:
    graph = IdealGraph()
    graph.command(0, np.ones((3, 2)))
    driver, stack = graph.drivers[1], graph.stacks[1]
    held = driver.position_mm
    sent = len(stack.commands)
    driver.deactivate(0.0)
    assert len(stack.commands) == sent + 1  # the hold, at the measured position
    np.testing.assert_array_equal(stack.commands[-1], [-held[0], held[1]])
    for frame in (1, 2, 3):
        positions = graph.command(frame, np.ones((3, 2)))
        np.testing.assert_array_equal(positions[1], held)
    assert len(stack.commands) == sent + 1  # nothing while inactive
    assert driver.counters.inactive_frames == 3 and driver.state == "inactive"
    assert driver.status().level == 1 and driver.status().values["active"] == "false"
    driver.activate(0.0)
    positions = graph.command(4, np.ones((3, 2)))
    np.testing.assert_array_equal(positions[1], held + 1.0)  # one step on from the hold


@pytest.mark.parametrize(("mode", "moves"), [("lockstep", True), ("realtime", False)])
def test_realtime_setpoints_keep_two_peer_steps_more_than_the_separation(mode, moves) -> None:
    driver = magnet.MagnetDriver(1, magnet.SimBackend(), CONFIG, mode=mode)
    driver.start(0.0)
    for camera_id in (1, 2, 3):
        driver.on_command(camera_id, 0, np.zeros(2), 0.0)
    peer = START[0] - [0.0, 13.5]  # camera 2, 13.5 mm from camera 1: 12.5 after the step
    driver.on_peer_position(2, 1, peer, 0.0)
    driver.on_peer_position(3, 1, START[2], 0.0)
    for camera_id, step in ((2, 0.0), (3, 0.0), (1, -1e-3)):
        reports = driver.on_command(camera_id, 1, np.array([0.0, step]), 0.0)
    expected = START[0] - [0.0, 1.0] if moves else START[0]
    np.testing.assert_array_equal(reports[-1].position_mm, expected)
    assert driver.keep_away_mm == pytest.approx(12.0 + (2.0 * math.sqrt(2.0) if not moves else 0))
