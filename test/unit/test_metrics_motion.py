"""The motion metrics M_J and M_S (SPEC section 5): the SPEC checks and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from multicam_metrics.errors import MetricsError
from multicam_metrics.motion import (
    MotionTracker,
    camera_means,
    camera_steps_mm,
    jerk_series,
    path_summary,
    sparc,
    sparc_series,
    window_speeds,
)

DT_S = 1.0 / 30.0


def minimum_jerk_speed(samples: int) -> np.ndarray:
    tau = np.linspace(0.0, 1.0, samples)
    return 30 * tau**2 - 60 * tau**3 + 30 * tau**4


@pytest.mark.parametrize(("fs", "duration_s"), [(100.0, 1.0), (100.0, 2.0), (1000.0, 2.0)])
def test_minimum_jerk_speed_profile_has_spectral_arc_length_1_40_to_1_41(fs, duration_s):
    score = sparc(minimum_jerk_speed(int(fs * duration_s)), fs)
    assert 1.40 <= score <= 1.41


def test_a_jerkier_profile_has_a_longer_arc_than_minimum_jerk():
    smooth = minimum_jerk_speed(200)
    wobbly = smooth * (1.0 + 0.3 * np.sin(np.linspace(0, 12 * np.pi, 200)) ** 2)
    assert sparc(wobbly, 100.0) > sparc(smooth, 100.0) + 0.1


@pytest.mark.parametrize("axis", [0, 1])
def test_start_from_rest_scores_jerk_64(axis):
    positions_m = np.zeros((4, 2))
    positions_m[3, axis] = 1e-3
    scores = jerk_series(positions_m, DT_S)
    assert scores[3] == pytest.approx(64.0, rel=1e-12)
    np.testing.assert_array_equal(scores[:3], 0.0)  # no full window yet


def test_jerk_equals_equation_2_evaluated_literally():
    rng = np.random.default_rng(3)
    positions_m = np.cumsum(rng.normal(0, 1e-3, (40, 2)), axis=0)
    scores = jerk_series(positions_m, DT_S)
    for frame in range(3, 40):
        window = positions_m[frame - 3 : frame + 1]
        jerk = (window[3] - 3 * window[2] + 3 * window[1] - window[0]) / DT_S**3
        peak_speed = max(np.linalg.norm(np.diff(window, axis=0), axis=1)) / DT_S
        literal = np.dot(jerk, jerk) * DT_S * (4 * DT_S) ** 3 / peak_speed**2
        assert scores[frame] == pytest.approx(literal, rel=1e-9)


# Windows on a 1 um grid (the system's positions live on a 1 nm grid): a step of a few ulp
# of the position, which no trajectory has, is not "still" unscaled but is after scaling.
window_strategy = arrays(np.int64, (4, 2), elements=st.integers(-60_000, 60_000)).map(
    lambda window: window * 1e-6
)


@settings(max_examples=100, deadline=None)
@given(window_strategy, st.floats(1e-3, 1e3))
def test_jerk_of_any_window_is_scale_free(window, scale):
    np.testing.assert_allclose(
        jerk_series(window * scale, DT_S), jerk_series(window, DT_S), rtol=1e-9, atol=1e-9
    )


def test_still_camera_scores_zero_jerk_and_zero_arc_length():
    positions_m = np.tile([0.01, -0.02], (120, 1))
    np.testing.assert_array_equal(jerk_series(positions_m, DT_S), 0.0)
    np.testing.assert_array_equal(sparc_series(positions_m, DT_S), 0.0)
    assert sparc(np.zeros(60), 30.0) == 0.0


def test_a_window_still_again_after_motion_scores_zero():
    positions_m = np.zeros((10, 2))
    positions_m[:3] = [[0.0, 0.0], [1e-3, 0.0], [2e-3, 0.0]]
    positions_m[3:] = [2e-3, 0.0]
    scores = jerk_series(positions_m, DT_S)
    assert scores[3] > 0
    np.testing.assert_array_equal(scores[6:], 0.0)


def one_sided_sparc(speed: np.ndarray, fs: float, threshold: float = 0.05) -> float:
    """SPARC from an explicit DFT over bins 0..nfft/2 only (0 Hz to Nyquist)."""
    samples = 2 ** (math.ceil(math.log2(speed.size)) + 4)
    bins = np.arange(samples // 2 + 1)
    times = np.arange(speed.size)
    spectrum = np.exp(-2j * np.pi * np.outer(bins, times) / samples) @ speed
    magnitude = np.abs(spectrum) / abs(spectrum[0])
    frequency = bins * fs / samples
    last = np.flatnonzero(magnitude >= threshold)[-1]
    frequency, magnitude = frequency[: last + 1], magnitude[: last + 1]
    return float(np.sum(np.hypot(np.diff(frequency) / frequency[-1], np.diff(magnitude))))


def two_sided_sparc(speed: np.ndarray, fs: float, cutoff_hz: float) -> float:
    """The usual reference code with fc = 20 Hz, which reads bins past Nyquist at 30 fps."""
    samples = 2 ** (math.ceil(math.log2(speed.size)) + 4)
    frequency = np.arange(0, fs, fs / samples)
    magnitude = np.abs(np.fft.fft(speed, samples))
    magnitude = magnitude / magnitude.max()
    keep = frequency <= cutoff_hz
    frequency, magnitude = frequency[keep], magnitude[keep]
    above = np.flatnonzero(magnitude >= 0.05)
    frequency, magnitude = frequency[: above[-1] + 1], magnitude[: above[-1] + 1]
    return float(np.sum(np.hypot(np.diff(frequency) / frequency[-1], np.diff(magnitude))))


def test_cutoff_above_nyquist_reads_only_the_one_sided_spectrum():
    rng = np.random.default_rng(11)
    speed = np.abs(rng.normal(0.03, 0.03, 60))  # random-action speeds: broadband
    score = sparc(speed, 30.0, max_cutoff_rad_s=40 * math.pi)
    assert score == pytest.approx(one_sided_sparc(speed, 30.0), rel=1e-9)
    assert score == sparc(speed, 30.0, max_cutoff_rad_s=30 * math.pi)  # = Nyquist
    # the mirrored bins would have changed the answer:
    assert abs(two_sided_sparc(speed, 30.0, 20.0) - score) > 0.05


def test_a_low_maximum_cutoff_shortens_the_spectrum_read():
    rng = np.random.default_rng(12)
    speed = np.abs(rng.normal(0.03, 0.03, 60))
    assert sparc(speed, 30.0, max_cutoff_rad_s=2 * math.pi) != sparc(speed, 30.0)


def test_sparc_series_scores_the_trailing_two_second_window():
    rng = np.random.default_rng(5)
    positions_m = np.cumsum(rng.integers(-1, 2, (130, 2)) * 1e-3, axis=0)
    scores = sparc_series(positions_m, DT_S, window_s=2.0)
    np.testing.assert_array_equal(scores[:60], 0.0)
    speeds = np.linalg.norm(np.diff(positions_m, axis=0), axis=1) / DT_S
    for frame in (60, 97, 129):
        assert scores[frame] == pytest.approx(sparc(speeds[frame - 60 : frame], 30.0), rel=1e-12)
    assert np.all(scores[60:] >= 1.0)


def sparc_of_one_window(speed: np.ndarray, fs: float) -> float:
    """Equation (4) window by window, as written before sparc_series batched its FFTs."""
    samples = 2 ** (math.ceil(math.log2(speed.size)) + 4)
    magnitude = np.abs(np.fft.rfft(speed, samples))
    if magnitude[0] <= 0.0:
        return 0.0
    magnitude = magnitude / magnitude[0]
    frequency = 2.0 * math.pi * np.fft.rfftfreq(samples, 1.0 / fs)
    last_above = int(np.flatnonzero(magnitude >= 0.05)[-1])
    selected = frequency <= min(40.0 * math.pi, math.pi * fs, frequency[last_above])
    frequency, magnitude = frequency[selected], magnitude[selected]
    if frequency.size < 2:
        return 0.0
    frequency_step = np.diff(frequency) / frequency[-1]
    magnitude_step = np.diff(magnitude)
    return float(np.sum(np.sqrt(frequency_step * frequency_step + magnitude_step * magnitude_step)))


@settings(max_examples=30, deadline=None)
@given(
    steps=arrays(np.int64, (150, 2), elements=st.integers(-3, 3)),
    still=arrays(np.bool_, 150),
    scale_mm=st.sampled_from([0.01, 1.0, 7.5]),
)
def test_sparc_series_equals_the_one_window_definition_bit_for_bit(steps, still, scale_mm):
    steps[still] = 0  # still stretches: windows of zero speed and ones partly still
    positions_m = np.cumsum(steps * scale_mm * 1e-3, axis=0)
    speeds = window_speeds(positions_m, DT_S)
    expected = [sparc_of_one_window(speeds[t - 60 : t], 30.0) for t in range(60, 150)]
    scores = sparc_series(positions_m, DT_S)
    assert scores[60:].tolist() == expected
    assert [sparc(speeds[t - 60 : t], 30.0) for t in range(60, 150)] == expected


def test_tracker_streams_the_offline_series_exactly():
    rng = np.random.default_rng(9)
    trajectory = np.cumsum(rng.integers(-1, 2, (150, 3, 2)) * 1e-3, axis=0)
    tracker = MotionTracker(DT_S)
    jerk = np.stack([jerk_series(trajectory[:, i], DT_S) for i in range(3)], axis=1)
    arc = np.stack([sparc_series(trajectory[:, i], DT_S) for i in range(3)], axis=1)
    for frame in range(150):
        frame_jerk, frame_arc = tracker.update(trajectory[frame])
        np.testing.assert_array_equal(frame_jerk, jerk[frame])
        np.testing.assert_array_equal(frame_arc, arc[frame])


def test_camera_means_average_each_camera_and_all_cameras():
    scores = np.array([[1.0, 2.0, 6.0], [3.0, 4.0, 0.0]])
    means = camera_means(scores)
    assert [means[key] for key in ("camera1", "camera2", "camera3")] == [2.0, 3.0, 3.0]
    assert means["all"] == pytest.approx(8 / 3, rel=1e-15)


trajectory_strategy = st.integers(1, 80).flatmap(
    lambda frames: arrays(np.float64, (frames, 2), elements=st.floats(-1e3, 1e3, allow_nan=False))
)


@settings(max_examples=80, deadline=None)
@given(trajectory_strategy)
def test_any_finite_trajectory_gives_finite_bounded_scores(positions_m):
    jerk = jerk_series(positions_m, DT_S)
    arc = sparc_series(positions_m, DT_S, window_s=0.5)
    assert np.all(np.isfinite(jerk)) and np.all(np.isfinite(arc))
    assert np.all((jerk >= 0.0) & (jerk <= 1024.0 * (1 + 1e-12)))
    assert np.all(arc >= 0.0)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.integers(2, 90), elements=st.floats(0, 10, allow_nan=False)))
def test_a_moving_profile_has_arc_length_at_least_one(speed):
    score = sparc(speed, 30.0)
    if np.any(speed > 0):
        assert score >= 1.0 - 1e-9
    else:
        assert score == 0.0


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: jerk_series(np.array([[0.0, 0.0], [np.nan, 0.0]]), DT_S), "frame 1"),
        (lambda: jerk_series(np.zeros((5, 3)), DT_S), r"\(T, 2\)"),
        (lambda: jerk_series(np.zeros((5, 2)), 0.0), "dt_s"),
        (lambda: sparc_series(np.zeros((5, 2)), DT_S, window_s=-1.0), "window_s"),
        (lambda: sparc(np.array([1.0, -1.0]), 30.0), ">= 0"),
        (lambda: sparc(np.array([]), 30.0), "non-empty"),
        (lambda: MotionTracker(DT_S).update(np.zeros((2, 2))), r"\(3, 2\)"),
    ],
)
def test_bad_input_raises_a_named_error(call, message):
    with pytest.raises(MetricsError, match=message):
        call()


def test_window_speeds_are_step_lengths_over_dt():
    positions_m = np.array([[0.0, 0.0], [3e-3, 4e-3]])
    assert window_speeds(positions_m, 0.5)[0] == pytest.approx(1e-2)


def _wall(frames: int) -> np.ndarray:
    return np.zeros((frames, 3, 2))


def test_path_counts_each_cameras_distance_and_all_is_their_mean():
    wall = _wall(10)
    wall[1:, 0, 0] = np.arange(1, 10)  # camera 1: 1 mm/frame along x for 9 frames
    wall[5:, 1] = [3.0, 4.0]  # camera 2: one 5 mm jump into frame 5
    summary = path_summary(camera_steps_mm(wall))
    assert summary["path_mm"] == {"camera1": 9.0, "camera2": 5.0, "camera3": 0.0, "all": 14 / 3}
    assert summary["moving_fraction"]["camera1"] == 1.0
    assert summary["moving_fraction"]["camera2"] == pytest.approx(1 / 9)
    assert summary["moving_fraction"]["camera3"] == 0.0


def test_one_early_move_then_holding_shows_no_path_after_frame_200():
    wall = _wall(1000)
    wall[11:, :, 1] = 13.0  # every camera makes one 13 mm move into frame 11, then holds
    wall[600:, 2, 0] = 2.0  # camera 3 moves again into frame 600
    summary = path_summary(camera_steps_mm(wall))
    assert summary["path_mm"]["camera1"] == 13.0
    assert summary["path_mm_after_frame_200"]["camera1"] == 0.0
    assert summary["path_mm_after_frame_200"]["camera3"] == 2.0
    assert summary["moving_fraction"]["camera3"] == pytest.approx(2 / 999)


def test_a_move_into_frame_201_is_after_frame_200_and_one_into_200_is_not():
    wall = _wall(300)
    wall[200:, 0, 0] = 1.0
    wall[201:, 1, 0] = 1.0
    after = path_summary(camera_steps_mm(wall))["path_mm_after_frame_200"]
    assert (after["camera1"], after["camera2"]) == (0.0, 1.0)


def test_path_of_a_bad_trajectory_is_a_named_error():
    with pytest.raises(MetricsError, match="camera_wall_mm"):
        camera_steps_mm(np.zeros((5, 2, 2)))
