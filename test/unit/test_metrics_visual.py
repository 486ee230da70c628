"""The four visual metrics (SPEC section 5) on hand-made view maps and random ones."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from multicam_metrics.errors import MetricsError
from multicam_metrics.visual import VisualTracker, frame_visual, visual_series

ROWS, COLS = 120, 160


def quarters_map() -> np.ndarray:
    """Column quarters seen by 0, 1, 2 and 3 cameras."""
    n_views = np.zeros((ROWS, COLS), dtype=np.uint8)
    for quarter in range(4):
        n_views[:, quarter * 40 : (quarter + 1) * 40] = quarter
    return n_views


def test_quarters_map_gives_three_quarters_visible_and_half_reconstructable():
    weight = np.full((ROWS, COLS), 255, dtype=np.uint8)
    visibility, reconstructability, tool_weighted = frame_visual(quarters_map(), weight)
    assert visibility == 0.75
    assert reconstructability == 0.5
    assert tool_weighted == 0.5  # uniform weight: M_T-R equals M_R


def test_tool_weight_on_the_reconstructable_half_only_gives_full_tool_reconstructability():
    weight = np.zeros((ROWS, COLS), dtype=np.uint8)
    weight[:, 80:] = 200
    assert frame_visual(quarters_map(), weight)[2] == 1.0
    weight[:, :80] = 200
    weight[:, 80:] = 0
    assert frame_visual(quarters_map(), weight)[2] == 0.0


def test_tool_weighting_follows_the_b_channel_over_255():
    weight = np.zeros((ROWS, COLS), dtype=np.uint8)
    weight[:, 0:40] = 255  # unseen
    weight[:, 120:160] = 85  # seen by 3 cameras
    expected = (40 * ROWS * 85 / 255) / (40 * ROWS * (255 + 85) / 255)
    assert frame_visual(quarters_map(), weight)[2] == pytest.approx(expected, rel=1e-12)


def test_blind_frame_scores_zero_everywhere():
    zeros = np.zeros((ROWS, COLS), dtype=np.uint8)
    tracker = VisualTracker()
    assert tracker.update(zeros, zeros) == {"M_V": 0.0, "M_R": 0.0, "M_TR": 0.0, "M_AR": 0.0}


def block(rows: slice, cols: slice, views: int = 2) -> np.ndarray:
    n_views = np.zeros((ROWS, COLS), dtype=np.uint8)
    n_views[rows, cols] = views
    return n_views


def test_accumulative_reconstructability_counts_points_of_the_last_five_frames():
    first = block(slice(0, 10), slice(0, 10))  # 100 points
    second = block(slice(50, 60), slice(50, 60))  # 100 other points
    weight = np.zeros((ROWS, COLS), dtype=np.uint8)
    frames = [first] + [second] * 6
    tracker = VisualTracker()
    accumulative = [tracker.update(frame, weight)["M_AR"] for frame in frames]
    # frame 0: only its own points; frames 1..4 still remember frame 0; frame 5 does not.
    assert accumulative == [1.0, 0.5, 0.5, 0.5, 0.5, 1.0, 1.0]


def test_static_views_give_accumulative_reconstructability_one():
    n_views = quarters_map()
    weight = np.zeros_like(n_views)
    series = visual_series(np.stack([n_views] * 12), np.stack([weight] * 12))
    np.testing.assert_array_equal(series["M_AR"], np.ones(12))


def test_a_frame_with_nothing_reconstructable_after_some_scores_zero_accumulative():
    weight = np.zeros((ROWS, COLS), dtype=np.uint8)
    tracker = VisualTracker()
    tracker.update(block(slice(0, 5), slice(0, 5)), weight)
    assert tracker.update(block(slice(0, 5), slice(0, 5), views=1), weight)["M_AR"] == 0.0


def test_reset_forgets_previous_frames():
    weight = np.zeros((ROWS, COLS), dtype=np.uint8)
    tracker = VisualTracker()
    tracker.update(block(slice(0, 10), slice(0, 10)), weight)
    tracker.reset()
    assert tracker.update(block(slice(50, 60), slice(50, 60)), weight)["M_AR"] == 1.0


def test_series_equals_frame_by_frame_tracking():
    rng = np.random.default_rng(7)
    n_views = rng.integers(0, 4, (9, 12, 16), dtype=np.uint8)
    weight = rng.integers(0, 256, (9, 12, 16), dtype=np.uint8)
    series = visual_series(n_views, weight)
    tracker = VisualTracker()
    for index in range(9):
        values = tracker.update(n_views[index], weight[index])
        for name, value in values.items():
            assert series[name][index] == value


@pytest.mark.parametrize(
    ("n_views", "weight", "message"),
    [
        (np.zeros((4, 5), dtype=np.float32), np.zeros((4, 5), dtype=np.uint8), "integer"),
        (np.zeros((4, 5), dtype=np.uint8), np.zeros((4, 5), dtype=np.float64), "uint8"),
        (np.zeros((4, 5), dtype=np.uint8), np.zeros((5, 4), dtype=np.uint8), "differs"),
        (np.zeros(20, dtype=np.uint8), np.zeros(20, dtype=np.uint8), "(H, W)"),
    ],
)
def test_malformed_frames_raise_a_named_error(n_views, weight, message):
    with pytest.raises(MetricsError, match=message):
        frame_visual(n_views, weight)


def test_grid_that_changes_size_mid_run_is_refused():
    tracker = VisualTracker()
    tracker.update(np.zeros((4, 5), dtype=np.uint8), np.zeros((4, 5), dtype=np.uint8))
    with pytest.raises(MetricsError, match="grid changed"):
        tracker.update(np.zeros((5, 5), dtype=np.uint8), np.zeros((5, 5), dtype=np.uint8))


frames_strategy = st.integers(1, 8).flatmap(
    lambda frames: st.tuples(
        arrays(np.uint8, (frames, 6, 7), elements=st.integers(0, 3)),
        arrays(np.uint8, (frames, 6, 7)),
    )
)


@settings(max_examples=60, deadline=None)
@given(frames_strategy)
def test_visual_metrics_stay_ordered_and_in_the_unit_interval(data):
    n_views, weight = data
    series = visual_series(n_views, weight)
    assert np.all(series["M_R"] >= 0.0)
    assert np.all(series["M_R"] <= series["M_V"])
    assert np.all(series["M_V"] <= 1.0)
    for name in ("M_TR", "M_AR"):
        assert np.all((series[name] >= 0.0) & (series[name] <= 1.0))


@settings(max_examples=60, deadline=None)
@given(frames_strategy)
def test_tool_weighted_reconstructability_matches_the_float_formula(data):
    n_views, weight = data
    series = visual_series(n_views, weight)
    w = weight / 255.0
    mask = n_views >= 2
    totals = w.sum(axis=(1, 2))
    expected = np.where(
        totals > 0, (w * mask).sum(axis=(1, 2)) / np.where(totals > 0, totals, 1), 0
    )
    np.testing.assert_allclose(series["M_TR"], expected, rtol=1e-12, atol=0)
