"""multicam_sim.magnet without ROS: validation, backends, discovery, the lockstep driver."""

from __future__ import annotations

import math
import sys
import textwrap
from importlib import invalidate_caches
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from multicam_sim import magnet
from multicam_sim.cameras import clamp_moves, start_positions
from multicam_sim.config import SceneConfig

CONFIG = SceneConfig()
START = start_positions(CONFIG)


class Graph:
    """Three in-process drivers whose position reports reach each other immediately."""

    def __init__(self, backends: list[magnet.MagnetBackend] | None = None, **options) -> None:
        backends = backends or [magnet.SimBackend() for _ in range(3)]
        self.drivers = [
            magnet.MagnetDriver(i + 1, backend, CONFIG, **options)
            for i, backend in enumerate(backends)
        ]
        self.reports: dict[int, dict[int, np.ndarray]] = {1: {}, 2: {}, 3: {}}
        for driver in self.drivers:
            self.deliver(driver.camera_id, driver.start(0.0))

    def deliver(self, camera_id: int, reports: list[magnet.PositionReport]) -> None:
        for report in reports:
            self.reports[camera_id][report.frame] = report.position_mm
            for peer in self.drivers:
                if peer.camera_id != camera_id:
                    self.deliver(
                        peer.camera_id,
                        peer.on_peer_position(camera_id, report.frame, report.position_mm, 0.0),
                    )

    def command(self, frame: int, steps_mm: np.ndarray, now_s: float = 0.0) -> np.ndarray:
        """Every driver gets all three commands of ``frame``; the (3, 2) positions of frame + 1."""
        for camera_id in (1, 2, 3):
            for driver in self.drivers:
                step_m = np.asarray(steps_mm[camera_id - 1], dtype=np.float64) / 1000.0
                self.deliver(driver.camera_id, driver.on_command(camera_id, frame, step_m, now_s))
        return np.array([self.reports[i].get(frame + 1, [np.nan, np.nan]) for i in (1, 2, 3)])


@given(
    dx=st.floats(allow_nan=True, allow_infinity=True, width=64),
    dy=st.floats(min_value=-1e-3, max_value=1e-3),
)
def test_validate_step_accepts_exactly_the_finite_steps_within_the_speed_limit(dx, dy) -> None:
    step_mm, reason = magnet.validate_step(np.array([dx, dy, 0.0]), CONFIG.max_step_mm)
    if not math.isfinite(dx):
        assert reason == magnet.NOT_FINITE
    elif abs(dx) * 1000.0 > CONFIG.max_step_mm + 1e-9:
        assert reason == magnet.OVERSIZED
    else:
        assert reason is None
        np.testing.assert_allclose(step_mm, [dx * 1000.0, dy * 1000.0], atol=1e-6)
    if reason is not None:
        np.testing.assert_array_equal(step_mm, [0.0, 0.0])


def test_three_drivers_in_lockstep_agree_with_the_joint_clamp_frame_by_frame() -> None:
    graph = Graph()
    rng = np.random.default_rng(3)
    expected = START.copy()
    clamped = 0
    for frame in range(300):
        steps = rng.integers(-1, 2, size=(3, 2)).astype(np.float64)
        result = clamp_moves(expected, steps, CONFIG)
        expected, clamped = result.positions_mm, clamped + int(result.clamped[0])
        np.testing.assert_array_equal(graph.command(frame, steps), expected)
    assert graph.drivers[0].counters.clamped == clamped


def test_a_command_that_arrives_before_the_peers_positions_waits_for_them() -> None:
    driver = magnet.MagnetDriver(1, magnet.SimBackend(), CONFIG)
    driver.start(0.0)
    answers = [driver.on_command(i, 0, np.array([1e-3, 0.0]), 0.0) for i in (1, 2, 3)]
    assert answers[0] == answers[1] == [] and answers[2][0].frame == 1  # frame 0: start triangle
    for camera_id in (1, 2, 3):
        assert driver.on_command(camera_id, 1, np.array([1e-3, 0.0]), 0.0) == []
    driver.on_peer_position(2, 1, START[1] + [1.0, 0.0], 0.0)
    (report,) = driver.on_peer_position(3, 1, START[2] + [1.0, 0.0], 0.0)
    assert report.frame == 2
    np.testing.assert_array_equal(report.position_mm, START[0] + [2.0, 0.0])


def test_stale_duplicate_and_far_future_commands_are_counted_and_ignored() -> None:
    graph = Graph()
    graph.command(0, np.zeros((3, 2)))
    driver = graph.drivers[0]
    assert driver.on_command(1, 0, np.zeros(2), 0.0) == []  # frame 0 was answered
    driver.on_command(1, 1, np.zeros(2), 0.0)
    driver.on_command(1, 1, np.array([1e-3, 0.0]), 0.0)
    driver.on_command(1, 1 + magnet.MAX_PENDING_FRAMES, np.zeros(2), 0.0)
    rejected = driver.counters.rejected
    reasons = (magnet.STALE, magnet.DUPLICATE, magnet.OUT_OF_SEQUENCE)
    assert [rejected[reason] for reason in reasons] == [1, 1, 1]


def test_rejected_commands_hold_in_every_driver_so_the_three_still_agree() -> None:
    graph = Graph()
    steps = np.array([[math.nan, 0.0], [1.0, 0.0], [0.0, 5.0]])
    positions = graph.command(0, steps)
    np.testing.assert_array_equal(positions, START + [[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    assert graph.drivers[0].counters.rejected[magnet.NOT_FINITE] == 1
    assert graph.drivers[2].counters.rejected[magnet.OVERSIZED] == 1
    assert graph.drivers[1].counters.rejected.total() == 0


def test_estop_holds_every_camera_and_counts_the_frames() -> None:
    graph = Graph()
    for driver in graph.drivers:
        driver.set_estop(True, 0.0)
    for frame in range(3):
        np.testing.assert_array_equal(graph.command(frame, np.ones((3, 2))), START)
    assert graph.drivers[0].status().values["estop_frames"] == "3"
    assert graph.drivers[0].status().level == 1
    for driver in graph.drivers:
        driver.set_estop(False, 0.0)
    np.testing.assert_array_equal(graph.command(3, np.ones((3, 2))), START + 1.0)


class RecordingBackend(magnet.SimBackend):
    def __init__(self, lag_s: float = 0.0) -> None:
        super().__init__(lag_s)
        self.holds: list[float] = []

    def hold(self, time_s: float) -> None:
        self.holds.append(time_s)
        super().hold(time_s)


class ShortOfTarget(magnet.SimBackend):
    """A stack that answers its first command where the magnet was (it stood still there:
    the command reached the controller late) and records every target sent to it."""

    def __init__(self) -> None:
        super().__init__()
        self.targets: list[np.ndarray] = []

    def command(self, target_mm: np.ndarray, time_s: float) -> None:
        self.targets.append(np.array(target_mm, dtype=np.float64))
        if len(self.targets) > 1:  # the first one is still on its way to the controller
            super().command(target_mm, time_s)


def test_a_setpoint_keeps_within_the_step_of_one_the_stack_may_still_be_executing() -> None:
    backend = ShortOfTarget()
    graph = Graph([backend, magnet.SimBackend(), magnet.SimBackend()])
    right, left = np.array([[1.0, 0.0], [0, 0], [0, 0]]), np.array([[-1.0, 0.0], [0, 0], [0, 0]])
    np.testing.assert_array_equal(graph.command(0, right)[0], START[0])  # answered short
    graph.command(1, left)  # 1 mm left of where it was measured, 2 mm from the first target
    first, second = backend.targets
    np.testing.assert_array_equal(first, START[0] + [1.0, 0.0])
    # held: were the first command executed late, the magnet would be 1 mm from it
    np.testing.assert_array_equal(second, START[0])
    assert graph.drivers[0].counters.limited["step"] == 1
    graph.command(2, left)  # the hold was executed: moving on from there
    assert np.max(np.abs(backend.targets[-1] - (START[0] - [1.0, 0.0]))) < 1e-9


def test_watchdog_trips_after_watchdog_s_without_a_command_and_clears_on_the_next() -> None:
    backend = RecordingBackend()
    graph = Graph([backend, magnet.SimBackend(), magnet.SimBackend()], watchdog_s=0.5)
    driver = graph.drivers[0]
    assert driver.tick(100.0) == [] and not driver.watchdog_holding  # not armed before a command
    graph.command(0, np.ones((3, 2)), now_s=100.0)
    driver.tick(100.4)
    assert not driver.watchdog_holding
    driver.tick(100.6)
    assert driver.watchdog_holding and backend.holds == [1 / CONFIG.fps]
    assert driver.status().values["state"] == "watchdog"
    driver.tick(200.0)
    assert driver.counters.watchdog_trips == 1  # one trip per silence
    graph.command(1, np.zeros((3, 2)), now_s=200.1)
    assert not driver.watchdog_holding


def test_sim_backend_lag_follows_the_first_order_step_response_and_hold_freezes_it() -> None:
    backend = magnet.SimBackend(lag_time_constant_s=0.1)
    backend.start(np.array([0.0, 0.0]), 0.0)
    backend.command(np.array([1.0, -2.0]), 0.0)
    for t in (0.0, 0.05, 0.1, 0.3):
        expected = np.array([1.0, -2.0]) * (1.0 - math.exp(-t / 0.1))
        np.testing.assert_allclose(backend.position_mm(t), expected, atol=1e-6)
    backend.hold(0.1)
    np.testing.assert_allclose(backend.position_mm(5.0), backend.position_mm(0.1))
    ideal = magnet.SimBackend()
    ideal.start(np.array([3.0, 4.0]), 0.0)
    ideal.command(np.array([4.0, 4.0]), 0.0)
    np.testing.assert_array_equal(ideal.position_mm(0.0), [4.0, 4.0])


def test_sim_backend_refuses_a_negative_lag() -> None:
    with pytest.raises(magnet.DriverParameterError, match="lag_time_constant_s"):
        magnet.SimBackend(lag_time_constant_s=-1.0)


class EchoTransport:
    """An actuation stack that answers each setpoint with itself, when told to."""

    def __init__(self) -> None:
        self.setpoints: list[tuple[np.ndarray, float]] = []
        self.handler = None

    def publish_setpoint(self, target_mm: np.ndarray, time_s: float) -> None:
        self.setpoints.append((np.array(target_mm), time_s))

    def subscribe_feedback(self, handler) -> None:
        self.handler = handler

    def place(self, position_mm, stamp_s: float = 0.0) -> None:
        """Unprompted feedback: the magnet is at ``position_mm``."""
        self.handler(np.asarray(position_mm, dtype=np.float64), stamp_s)

    def answer(self) -> None:
        target, stamp = self.setpoints[-1]
        self.handler(target, stamp)


def bridge_driver(**options) -> tuple[magnet.MagnetDriver, EchoTransport]:
    transport = EchoTransport()
    context = magnet.BackendContext(camera_id=1, config=CONFIG, transport=transport)
    driver = magnet.MagnetDriver(
        1, magnet.load_backend("bridge", context), CONFIG, backend_name="bridge", **options
    )
    return driver, transport


def test_bridge_backend_reads_first_then_waits_for_the_feedback_answering_its_setpoint() -> None:
    transport = EchoTransport()
    context = magnet.BackendContext(camera_id=1, config=CONFIG, transport=transport)
    backend = magnet.load_backend("bridge", context)
    backend.start(START[0], 0.0)
    assert transport.setpoints == []  # start-up sends nothing: the magnet is read first
    assert backend.position_mm(0.0) is None
    transport.place(START[0])
    np.testing.assert_array_equal(backend.position_mm(0.0), START[0])
    backend.command(START[0] + [1.0, 0.0], 0.0)
    assert transport.setpoints[-1][1] == pytest.approx(1 / 30)  # due at frame 1
    assert backend.position_mm(1 / 30) is None  # the old feedback does not answer this one
    transport.handler(START[0], 0.0)  # a periodic measurement from before the setpoint
    assert backend.position_mm(1 / 30) is None
    transport.answer()
    np.testing.assert_array_equal(backend.position_mm(1 / 30), START[0] + [1.0, 0.0])
    transport.handler(np.array([math.nan, 0.0]), 5.0)
    transport.handler(START[0] * 1000.0, 5.0)  # mm sent as m
    transport.handler(START[0], 0.0)  # older than the newest: reordered
    backend.on_feedback(START[0], 5.0, frame_id="map")
    assert dict(backend.rejected_feedback) == {
        magnet.NOT_FINITE: 1,
        magnet.OUT_OF_RANGE: 1,
        magnet.OUT_OF_ORDER: 1,
        magnet.WRONG_FRAME_ID: 1,
    }
    np.testing.assert_array_equal(backend.position_mm(1 / 30), START[0] + [1.0, 0.0])


@given(
    target=st.tuples(*[st.floats(-80, 80)] * 2),
    measured=st.tuples(st.floats(-70, 70), st.floats(-60, 60)),
    peer=st.tuples(st.floats(-70, 70), st.floats(-60, 60)),
)
def test_safe_setpoint_keeps_the_step_the_workspace_and_the_separation(
    target, measured, peer
) -> None:
    measured, peer = np.round(measured, 6), np.array(peer)
    result = magnet.safe_setpoint(np.array(target), measured, peer[None, :], CONFIG)
    moved = result.position_mm
    assert np.all(np.abs(moved - measured) <= CONFIG.max_step_mm + 1e-9)
    limits = np.array([CONFIG.workspace_x_mm, CONFIG.workspace_y_mm])
    assert np.all(np.abs(moved) <= np.maximum(limits, np.abs(measured)) + 1e-9)
    if np.any(moved != measured):
        after, before = np.linalg.norm(moved - peer), np.linalg.norm(measured - peer)
        assert after >= CONFIG.min_separation_mm or after >= before
    held = magnet.safe_setpoint(np.array(target), measured, None, CONFIG)  # a stale peer
    np.testing.assert_array_equal(held.position_mm, measured)
    assert held.limited == magnet.STALE_PEER


def test_a_magnet_measured_outside_the_workspace_walks_back_at_the_limit_not_in_one_jump():
    outside = np.array([CONFIG.workspace_x_mm + 7.0, 0.0])
    result = magnet.safe_setpoint(outside + [1.0, 0.0], outside, np.zeros((0, 2)), CONFIG)
    np.testing.assert_array_equal(result.position_mm, outside - [1.0, 0.0])
    assert result.limited == magnet.STEP_LIMITED
    # clamp_moves alone would have jumped 7 mm to the boundary:
    assert (
        clamp_moves(np.array([outside, START[1], START[2]]), np.zeros((3, 2)), CONFIG).positions_mm[
            0
        ][0]
        == CONFIG.workspace_x_mm
    )


def test_start_up_reads_the_magnet_and_walks_it_to_the_start_triangle_at_the_limit() -> None:
    driver, stack = bridge_driver()
    assert driver.start(0.0) == [] and stack.setpoints == []
    for camera_id in (1, 2, 3):  # frame 0's commands arrive while it is still off
        driver.on_command(camera_id, 0, np.array([1e-3, 0.0]), 0.0)
    off = START[0] + [7.0, -8.0]
    (first,) = driver.on_measurement(stack.place(off) or 0.0)
    np.testing.assert_array_equal(first.position_mm, off)  # frame 0: where it really is
    assert stack.setpoints == []  # no peer position yet: hold
    driver.on_peer_position(2, 0, START[1], 0.0)
    reports = driver.on_peer_position(3, 0, START[2], 0.0)
    measured, walked = off, 0
    while not driver.ready and walked < 20:
        target, stamp = stack.setpoints[-1]
        assert np.all(np.abs(target - measured) <= CONFIG.max_step_mm + 1e-9)
        assert stamp == 0.0  # start-up setpoints are due before frame 0
        stack.answer()
        reports = driver.on_measurement(0.1 * walked)
        measured, walked = target, walked + 1
    assert walked == 8 and driver.ready
    np.testing.assert_array_equal(measured, START[0])
    # Ready: frame 0's waiting commands are answered at once (a setpoint due at frame 1).
    np.testing.assert_array_equal(stack.setpoints[-1][0], START[0] + [1.0, 0.0])
    assert [r.frame for r in reports] == [0]
    stack.answer()
    (report,) = driver.on_measurement(1.0)
    assert report.frame == 1


def test_estop_sends_no_motion_even_to_a_magnet_that_lags_its_setpoints() -> None:
    driver, stack = bridge_driver()
    driver.start(0.0)
    stack.place(START[0])
    driver.on_measurement(0.0)
    for camera_id in (1, 2, 3):
        driver.on_command(camera_id, 0, np.array([1e-3, 1e-3]), 0.0)
    stack.handler(START[0] + [0.4, 0.4], stack.setpoints[-1][1])  # it got 0.4 mm far
    driver.on_measurement(0.1)
    driver.set_estop(True, 0.2)
    np.testing.assert_array_equal(stack.setpoints[-1][0], START[0] + [0.4, 0.4])
    driver.on_peer_position(2, 1, START[1], 0.3)
    driver.on_peer_position(3, 1, START[2], 0.3)
    for camera_id in (1, 2, 3):
        driver.on_command(camera_id, 1, np.array([1e-3, 0.0]), 0.3)
    np.testing.assert_array_equal(stack.setpoints[-1][0], START[0] + [0.4, 0.4])
    assert driver.counters.max_setpoint_step_mm <= CONFIG.max_step_mm


def test_a_silent_stack_is_a_fault_the_driver_holds_and_resumes_once_measured_again() -> None:
    driver, stack = bridge_driver(feedback_timeout_s=0.5)
    driver.start(10.0)
    assert driver.tick(10.6) == [] and driver.fault is not None
    assert "does not answer" in driver.fault and driver.status().level == 2
    stack.place(START[0])
    (start,) = driver.on_measurement(10.7)
    assert start.frame == 0 and driver.fault is None
    for camera_id in (1, 2, 3):
        driver.on_command(camera_id, 0, np.array([1e-3, 0.0]), 10.8)
    sent = len(stack.setpoints)
    assert driver.tick(11.0) == []
    assert len(stack.setpoints) == sent  # no resend before RESEND_AFTER_S
    assert driver.tick(11.4) == [] and len(stack.setpoints) == sent + 1  # resent
    assert driver.tick(11.4) == []
    assert driver.tick(11.35 + 0.5) == []  # silent for longer than the timeout
    status = driver.status()
    assert status.values["state"] == "fault" and status.level == 2
    assert "frame 1" in driver.fault
    np.testing.assert_array_equal(stack.setpoints[-1][0], START[0])  # holding where measured
    assert driver.counters.feedback_timeouts == 2  # start-up, then frame 1
    stack.handler(START[0], stack.setpoints[-1][1])
    (late,) = driver.on_measurement(12.0)
    assert late.frame == 1 and driver.fault is None


def test_a_realtime_stack_that_stops_sending_feedback_is_a_fault_within_the_timeout() -> None:
    driver, stack = bridge_driver(mode="realtime", feedback_timeout_s=0.5)
    driver.start(0.0)
    stack.place(START[0])
    driver.on_measurement(0.0)
    driver.tick(0.4)
    assert driver.fault is None
    driver.tick(0.6)
    assert driver.fault is not None and "silent" in driver.fault


def test_the_watchdog_does_not_fire_while_a_measurement_is_due() -> None:
    driver, stack = bridge_driver(watchdog_s=0.2, feedback_timeout_s=5.0)
    driver.start(0.0)
    stack.place(START[0])
    driver.on_measurement(0.0)
    for camera_id in (1, 2, 3):
        driver.on_command(camera_id, 0, np.array([1e-3, 0.0]), 0.0)
    in_flight = stack.setpoints[-1]
    driver.tick(1.0)  # (resends the setpoint in flight, unchanged)
    assert not driver.watchdog_holding
    np.testing.assert_array_equal(stack.setpoints[-1][0], in_flight[0])
    stack.answer()
    driver.on_measurement(1.1)
    driver.tick(1.5)
    assert driver.watchdog_holding
    held, stamp = stack.setpoints[-1]
    np.testing.assert_array_equal(held, START[0] + [1.0, 0.0])  # where it was measured
    assert stamp == in_flight[1]  # stamped like the answered setpoint: no new exchange


def test_lockstep_acts_only_on_the_frame_it_is_at() -> None:
    graph = Graph()
    driver = graph.drivers[0]
    assert driver.on_command(1, 5, np.zeros(2), 0.0) == []  # a restarted driver's view
    assert driver.counters.rejected[magnet.OUT_OF_SEQUENCE] == 1
    assert driver.on_command(2, 0, np.zeros(2), 0.0, frame_id="map") == []
    graph.command(0, np.ones((3, 2)))
    assert driver.counters.rejected[magnet.WRONG_FRAME_ID] == 0  # counted for its own camera


def test_driver_refuses_a_speed_limit_or_separation_out_of_range() -> None:
    for name, value in (
        ("max_step_mm", 0.0),
        ("max_step_mm", 50.0),
        ("min_separation_mm", 0.0),
        ("min_separation_mm", math.nan),
    ):
        options = {"max_step_mm": 1.0, "min_separation_mm": 12.0, name: value}
        with pytest.raises(magnet.DriverParameterError, match=name):
            magnet.check_driver_parameters(1, "lockstep", 1.0, 0.0, 1.0, **options)


def test_realtime_answers_an_incomplete_frame_after_its_deadline() -> None:
    driver = magnet.MagnetDriver(1, magnet.SimBackend(), CONFIG, mode="realtime")
    driver.start(0.0)
    assert driver.on_command(1, 0, np.array([0.0, 1e-3]), 0.0) == []
    (report,) = driver.tick(1.0)
    assert report.frame == 1
    np.testing.assert_array_equal(report.position_mm, START[0] + [0.0, 1.0])
    assert driver.counters.late_frames == 1


def test_an_unknown_backend_names_the_registered_ones() -> None:
    context = magnet.BackendContext(camera_id=1, config=CONFIG)
    with pytest.raises(magnet.BackendNotFoundError, match="bridge, ros2_control, sim"):
        magnet.load_backend("warp_drive", context)
    with pytest.raises(magnet.BackendLoadError, match="transport"):
        magnet.load_backend("bridge", context)


def test_a_third_party_backend_is_found_by_its_entry_point(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "acme_magnets.py").write_text(
        textwrap.dedent("""
        import numpy as np
        from multicam_sim.magnet import SimBackend

        class Stuck(SimBackend):
            '''Never moves.'''
            def command(self, target_mm, time_s):
                pass

        def make(context):
            return Stuck()

        def make_nothing(context):
            return object()
    """)
    )
    dist_info = tmp_path / "acme_magnets-1.0.dist-info"
    dist_info.mkdir()
    (dist_info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-magnets\nVersion: 1.0\n")
    (dist_info / "entry_points.txt").write_text(
        "[multicam.magnet_backends]\n"
        "stuck = acme_magnets:make\n"
        "broken = acme_magnets:make_nothing\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    invalidate_caches()
    assert {"stuck", "broken", "sim", "bridge"} <= set(magnet.available_backends())
    context = magnet.BackendContext(camera_id=1, config=CONFIG)
    backend = magnet.load_backend("stuck", context)
    backend.start(START[0], 0.0)
    backend.command(START[0] + 1.0, 0.0)
    np.testing.assert_array_equal(backend.position_mm(1.0), START[0])
    with pytest.raises(magnet.BackendLoadError, match="lacks start/command"):
        magnet.load_backend("broken", context)
    sys.modules.pop("acme_magnets", None)


def test_driver_parameters_out_of_range_name_the_parameter() -> None:
    with pytest.raises(magnet.DriverParameterError, match="camera_id"):
        magnet.check_driver_parameters(4, "lockstep", 1.0, 0.0, 1.0)
    with pytest.raises(magnet.DriverParameterError, match="mode"):
        magnet.check_driver_parameters(1, "turbo", 1.0, 0.0, 1.0)
    with pytest.raises(magnet.DriverParameterError, match="watchdog_s"):
        magnet.check_driver_parameters(1, "lockstep", 0.0, 0.0, 1.0)


def test_realtime_drivers_resync_to_a_complete_frame_far_ahead_at_the_speed_limit() -> None:
    graph = Graph(mode="realtime")
    for frame in range(5):
        graph.command(frame, np.ones((3, 2)))
    before = np.array([graph.reports[i][5] for i in (1, 2, 3)])
    # The graph went on without them (a stalled policy): its commands are 200 frames ahead.
    positions = graph.command(205, np.array([[1.0, 0.0], [0.0, -1.0], [-1.0, 1.0]]))
    np.testing.assert_array_equal(positions, before + [[1.0, 0.0], [0.0, -1.0], [-1.0, 1.0]])
    for driver in graph.drivers:
        assert (driver.counters.resyncs, driver.counters.resync_skipped_frames) == (1, 200)
        assert driver.counters.max_setpoint_step_mm <= CONFIG.max_step_mm
        assert driver.next_frame == 206
        assert driver.counters.rejected[magnet.OUT_OF_SEQUENCE] == 0
    np.testing.assert_array_equal(graph.command(206, np.zeros((3, 2))), positions)


def test_a_lone_command_far_ahead_never_moves_a_realtime_driver() -> None:
    graph = Graph(mode="realtime")
    graph.command(0, np.zeros((3, 2)))
    driver = graph.drivers[0]
    assert driver.on_command(1, 500, np.array([1e-3, 0.0]), 0.0) == []  # a wrong stamp
    positions = graph.command(1, np.ones((3, 2)))
    np.testing.assert_array_equal(positions, START + 1.0)
    assert driver.counters.resyncs == 0 and driver.next_frame == 2


def test_a_resync_clears_the_watchdog_of_a_driver_whose_policy_stalled() -> None:
    graph = Graph(mode="realtime", watchdog_s=1.0)
    graph.command(0, np.ones((3, 2)), now_s=0.0)
    for driver in graph.drivers:
        driver.tick(3.0)  # three silent seconds (the peers' positions are 3 s old)
    assert all(driver.state == "watchdog" for driver in graph.drivers)
    positions = graph.command(90, np.ones((3, 2)), now_s=3.1)
    np.testing.assert_array_equal(positions, START + 2.0)
    assert all(driver.state == "running" for driver in graph.drivers)
    # After feedback_timeout_s of silence the peers are stale: the first frame holds.
    for driver in graph.drivers:
        driver.tick(9.0)
    np.testing.assert_array_equal(graph.command(270, np.ones((3, 2)), now_s=9.1), positions)
    assert graph.drivers[0].counters.limited[magnet.STALE_PEER] == 1
