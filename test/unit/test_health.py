"""The run's health without ROS: which cameras held on a frame and why, and when a run is
flagged (multicam_sim.health, multicam_metrics.health)."""

from __future__ import annotations

import numpy as np

from multicam_common.record import RunRecord
from multicam_metrics.health import STALL_S, health_text, summarise_health
from multicam_sim.health import FrameHealth, held_name, parse_held_name

FPS = 30.0


def record(health: list[dict[str, float]], rejected=None) -> RunRecord:
    frames = len(health)
    return RunRecord(
        algorithm="random",
        seed=1,
        dt_s=1 / FPS,
        camera_wall_mm=np.zeros((frames, 3, 2)),
        n_views=np.zeros((frames, 2, 2), np.uint8),
        tool_weight=np.zeros((frames, 2, 2), np.uint8),
        actions=np.zeros((frames, 6)),
        reward=np.zeros((frames, 5)),
        tool_tip_mm=np.zeros((frames, 3)),
        health=health,
        rejected=rejected or {},
    )


def test_a_camera_with_no_new_position_held_and_its_driver_state_says_why() -> None:
    health = FrameHealth((1, 2, 3))
    assert health.frame(1, {1: 1, 2: 1, 3: 1}) == {}  # every driver answered frame 1
    assert health.frame(2, {1: 1, 2: 2, 3: 2}) == {"camera1_late": 1.0}  # nothing new came
    assert health.frame(3, {1: 2, 2: 3, 3: 3}) == {}  # camera 1 is late, but it moved
    health.driver_state(1, "watchdog")
    assert health.frame(4, {1: 2, 2: 4, 3: 4}) == {"camera1_watchdog": 1.0}
    health.driver_state(3, "estop")
    assert health.frame(5, {1: 5, 2: 5, 3: 5}) == {"camera3_estop": 1.0}  # answered, holding
    statistics = health.statistics()
    assert statistics["late_positions"] == {"camera_1": 3, "camera_2": 0, "camera_3": 0}
    assert statistics["held_frames"] == {"fault": 0, "estop": 1, "watchdog": 1, "late": 1}


def test_held_names_round_trip_and_foreign_names_are_not_held() -> None:
    assert parse_held_name(held_name(2, "watchdog")) == (2, "watchdog")
    assert parse_held_name("camera2_dancing") is None and parse_held_name("M_R") is None


def test_jitter_is_counted_but_only_a_stall_a_fault_or_the_watchdog_flags_a_run() -> None:
    stall = round(STALL_S * FPS)
    jitter = [{"camera1_late": 1.0} if frame % 7 == 0 else {} for frame in range(300)]
    calm = summarise_health(record(jitter))
    assert not calm["flagged"] and calm["held_frames"] == 43 and calm["longest_hold_frames"] == 1
    stalled = summarise_health(record([{}] * 10 + [{"camera2_late": 1.0}] * (stall + 1)))
    assert stalled["flags"] == ["held"] and stalled["stalled_frames"] == stall + 1
    short = summarise_health(record([{"camera2_late": 1.0}] * stall))
    assert not short["flagged"]
    watchdog = summarise_health(record([{}, {"camera3_watchdog": 1.0, "camera1_late": 1.0}]))
    assert watchdog["flagged"] and watchdog["held_frames_by_reason"]["watchdog"] == 1
    assert "FLAGGED: a camera held on 1 frames (watchdog 1, late 1)" == health_text(watchdog)


def test_an_in_process_run_is_healthy_and_skipped_messages_flag_a_run() -> None:
    healthy = summarise_health(record([]))
    assert not healthy["flagged"] and healthy["held_frames"] == 0
    assert health_text(healthy) == "ok: no camera held, nothing skipped"
    rejected = summarise_health(record([{}], {"/multicam/tissue/points": {"malformed": 3}}))
    assert rejected["flags"] == ["rejected"]
    assert "skipped 3 messages that do not conform" in health_text(rejected)
