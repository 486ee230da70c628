"""Motion quality on hand-made trajectories whose values are known by hand (docs/metrics.md).

A camera's wall coordinate in mm, 1000 frames at 30 fps (33.3 s):

- a line at 1 mm/frame along x: no reversal, efficiency 1 in every window;
- a triangle wave of 15 mm up, 15 mm down (1 Hz): 2 reversals a second on x, efficiency 0
  in every 1-s window (each holds one whole period);
- a step and hold (10 mm in 10 frames, then still): no reversal, one qualifying window
  with efficiency 1;
- a random walk of +-1 mm steps: about two thirds of consecutive moves change sign.
"""

from __future__ import annotations

import numpy as np
import pytest

from multicam_metrics.motion_quality import (
    QualityTracker,
    camera_moves_mm,
    quality_series,
    quality_summary,
    reversal_flags,
    sweeping,
    window_efficiencies,
)

FRAMES = 1000
DT_S = 1.0 / 30.0
DURATION_S = FRAMES * DT_S


def trajectories() -> np.ndarray:
    """(1000, 3, 2) wall positions: camera 1 a triangle wave, 2 a line then a hold,
    3 a step and hold."""
    wall = np.zeros((FRAMES, 3, 2))
    period = np.r_[np.ones(15), -np.ones(15)]
    wall[1:, 0, 0] = np.cumsum(np.tile(period, FRAMES // 30 + 1)[: FRAMES - 1])
    wall[:, 1, 0] = np.minimum(np.arange(FRAMES), 120.0)  # 120 mm in 4 s, then held
    wall[:, 2, 1] = np.clip(np.arange(FRAMES) - 500, 0, 10)  # 10 mm at frames 501-510
    return wall


def test_a_triangle_wave_reverses_twice_a_second_and_goes_nowhere():
    summary = quality_summary(camera_moves_mm(trajectories()), DT_S)
    # 66 sign changes on x in 999 moves (one every 15 frames after the first 15).
    assert summary["reversals_per_s"]["camera1"] == pytest.approx(66 / DURATION_S)
    assert summary["path_efficiency"]["camera1"] == 0.0


def test_a_line_and_a_step_and_hold_never_reverse_and_are_straight():
    summary = quality_summary(camera_moves_mm(trajectories()), DT_S)
    assert summary["reversals_per_s"]["camera2"] == summary["reversals_per_s"]["camera3"] == 0.0
    assert summary["path_efficiency"]["camera2"] == summary["path_efficiency"]["camera3"] == 1.0
    windows = window_efficiencies(camera_moves_mm(trajectories()))
    assert [frame for frame, _ in windows[1]] == [30, 60, 90, 120]  # the line's 4 s
    assert windows[2] == [(510, 1.0)]  # frames 481-510 hold the whole step
    assert summary["reversals_per_s"]["all"] == pytest.approx(66 / DURATION_S / 3)
    # all: the median of every camera's windows: 33 zeros of camera 1, five ones.
    assert summary["path_efficiency"]["all"] == 0.0


def test_a_random_walk_reverses_about_two_moves_in_three():
    rng = np.random.default_rng(7)
    wall = np.zeros((FRAMES, 3, 2))
    wall[1:] = np.cumsum(rng.choice([-1.0, 1.0], (FRAMES - 1, 3, 2)), axis=0)
    rate = quality_summary(camera_moves_mm(wall), DT_S)["reversals_per_s"]["camera1"]
    # Each of 998 consecutive pairs of moves on each axis changes sign with probability 1/2.
    assert rate == pytest.approx(2 * 998 * 0.5 / DURATION_S, rel=0.1)


def test_holds_between_moves_are_skipped_and_a_still_camera_has_no_efficiency():
    wall = np.zeros((8, 3, 2))
    wall[:, 0, 0] = [0, 1, 1, 1, 0, 0, 1, 1]  # +1, hold, hold, -1, hold, +1: two reversals
    flags = reversal_flags(camera_moves_mm(wall))
    assert flags[:, 0].tolist() == [0, 0, 0, 0, 1, 0, 1, 0]
    summary = quality_summary(camera_moves_mm(wall), DT_S)
    assert summary["path_efficiency"] == dict.fromkeys(("camera1", "camera2", "camera3", "all"))


def test_the_running_values_end_at_the_summary_and_stream_identically():
    moves = camera_moves_mm(trajectories())
    series = quality_series(moves, DT_S)
    summary = quality_summary(moves, DT_S)
    for index, key in enumerate(("camera1", "camera2", "camera3", "all")):
        assert series["reversals_per_s"][-1, index] == pytest.approx(
            summary["reversals_per_s"][key]
        )
        assert series["path_efficiency"][-1, index] == summary["path_efficiency"][key]
    assert np.isnan(series["path_efficiency"][:30]).all()  # no window completed yet
    tracker = QualityTracker(DT_S)
    streamed = [tracker.update(wall) for wall in trajectories()]
    np.testing.assert_array_equal([s[0] for s in streamed], series["reversals_per_s"])
    np.testing.assert_array_equal([s[1] for s in streamed], series["path_efficiency"])


def test_a_sweeping_camera_is_flagged_and_a_purposeful_one_is_not():
    flags = sweeping(camera_moves_mm(trajectories()))
    assert flags[30:, 0].all()  # the triangle wave, once a full window has passed
    assert not flags[:, 1].any() and not flags[:, 2].any()
