"""The graph's sim core without ROS: when a frame comes and from what (multicam_sim.graph_episode,
multicam_sim.timing.RealtimeSchedule), on an injected clock."""

from __future__ import annotations

import numpy as np
import pytest

from multicam_common.errors import ParameterError
from multicam_common.units import MM_PER_M
from multicam_sim.config import SceneConfig
from multicam_sim.graph_episode import GraphEpisode
from multicam_sim.simulation import Simulation
from multicam_sim.timing import RealtimeSchedule

CONFIG = SceneConfig()
FPS = CONFIG.fps


def started(mode: str, frames: int = 5) -> GraphEpisode:
    episode = GraphEpisode(CONFIG, mode, seed=1000, frames=frames, algorithm="static")
    for camera_id in (1, 2, 3):
        episode.driver_status(camera_id, {"ready": "true", "state": "running"})
    episode.start(now_s=100.0, unix_s=0.0)
    return episode


def answer(episode: GraphEpisode, frame: int, wall_mm: np.ndarray, now_s: float, cameras=(1, 2, 3)):
    results = [
        episode.add_position(camera_id, frame, wall_mm[camera_id - 1] / MM_PER_M, now_s)
        for camera_id in cameras
    ]
    return results[-1], results[:-1]


def test_lockstep_steps_once_all_three_drivers_answered_exactly_as_the_in_process_episode():
    episode = started("lockstep", frames=6)
    reference = Simulation(CONFIG, 1000)
    expected = reference.reset()
    rng = np.random.default_rng(3)
    for frame in range(1, 6):
        expected = reference.step(rng.integers(-1, 2, size=6))
        stepped, earlier = answer(episode, frame, expected.camera_wall_mm, now_s=100.0 + frame)
        assert earlier == [None, None]  # nothing until the third driver answers
        assert stepped.index == frame
        np.testing.assert_array_equal(stepped.state, expected.state)
        np.testing.assert_array_equal(stepped.n_views, expected.n_views)
        assert stepped.reward.total == expected.reward.total
    assert episode.over
    last, _ = answer(episode, 6, expected.camera_wall_mm, now_s=110.0)
    assert last is None  # the answer to the last frame: no frame follows it


def test_frame_zero_waits_in_lockstep_for_every_driver_and_in_realtime_for_none():
    lockstep = GraphEpisode(CONFIG, "lockstep", seed=1, frames=5, algorithm="static")
    lockstep.driver_status(2, {"ready": "true"})
    assert [text.split(" (")[0] for text in lockstep.drivers_not_ready()] == [
        "magnet driver 1",
        "magnet driver 3",
    ]
    realtime = GraphEpisode(CONFIG, "realtime", seed=1, frames=5, algorithm="static")
    assert realtime.drivers_not_ready() == []
    assert lockstep.driver_status(1, {"fault": "silent stack"}) == "silent stack"


def test_lockstep_without_an_answer_for_too_long_is_overdue_naming_the_silent_cameras():
    episode = started("lockstep")
    wall_mm = episode.simulation.frame.camera_wall_mm
    episode.add_position(2, 1, wall_mm[1] / MM_PER_M, now_s=100.5)
    assert episode.overdue(now_s=105.0, timeout_s=10.0) is None
    reason = episode.overdue(now_s=111.0, timeout_s=10.0)
    assert "frame 1" in reason and "cameras [1, 3]" in reason


def test_realtime_steps_to_the_newest_positions_and_counts_late_cameras_and_missed_ticks():
    episode = started("realtime", frames=0)
    wall_mm = episode.simulation.frame.camera_wall_mm.copy()
    moved = wall_mm.copy()
    moved[0] += (1.0, 0.0)
    answer(episode, 1, moved, now_s=100.01, cameras=(1,))  # cameras 2 and 3 stay silent
    frame = episode.tick(now_s=100.0 + 1.2 / FPS)  # on time
    assert frame.index == 1
    np.testing.assert_allclose(frame.camera_wall_mm, moved, atol=1e-9)
    assert episode.held == {"camera2_late": 1.0, "camera3_late": 1.0}
    assert episode.schedule.missed_ticks == 0
    frame = episode.tick(now_s=100.0 + 4.5 / FPS)  # frame 2, two periods behind its slot
    assert frame.index == 2 and episode.schedule.missed_ticks == 2
    stats = episode.statistics(now_s=101.0, unix_s=5.0)
    assert stats["missed_ticks"] == 2 and stats["late_positions"]["camera_2"] == 2
    assert stats["finished_at_unix_s"] == 5.0 and stats["wall_time_s"] == pytest.approx(1.0)


def test_the_realtime_schedule_counts_the_most_whole_periods_it_fell_behind():
    schedule = RealtimeSchedule(fps=10.0)
    schedule.start(now_s=50.0)
    assert schedule.tick(1, now_s=50.15) == 0
    assert schedule.tick(2, now_s=50.55) == 3
    assert schedule.tick(3, now_s=50.35) == 0
    assert schedule.missed_ticks == 3


def test_frames_zero_needs_realtime():
    with pytest.raises(ParameterError, match="frames=0"):
        GraphEpisode(CONFIG, "lockstep", seed=1, frames=0, algorithm="static")
