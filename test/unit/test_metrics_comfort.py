"""Comfort (SPEC section 5): preferred view, frames under the threshold, view switches."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from multicam_metrics.comfort import comfort, comfortable, preferred_view
from multicam_metrics.errors import MetricsError


def test_preferred_view_is_the_camera_with_the_lowest_score():
    scores = np.array([[3.0, 1.0, 2.0], [0.5, 1.0, 2.0], [5.0, 4.0, 3.0]])
    np.testing.assert_array_equal(preferred_view(scores), [1, 0, 2])


def test_a_tie_keeps_the_previous_preferred_view_and_is_not_a_switch():
    scores = np.array([[2.0, 1.0, 3.0], [1.0, 1.0, 1.0], [0.0, 0.0, 5.0], [0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(preferred_view(scores), [1, 1, 1, 0])
    assert comfort(scores, threshold=10.0)["preferred_view_switches"] == 1


def test_static_cameras_never_switch_and_are_always_comfortable():
    result = comfort(np.zeros((50, 3)), threshold=1.0)
    assert result["preferred_view_switches"] == 0
    assert result["fraction_under_threshold"] == 1.0
    assert result["preferred_view_share"] == [1.0, 0.0, 0.0]


def test_fraction_counts_frames_with_at_least_one_camera_strictly_under_threshold():
    scores = np.array([[5.0, 5.0, 5.0], [5.0, 4.9, 6.0], [4.0, 9.0, 9.0], [5.0, 6.0, 7.0]])
    result = comfort(scores, threshold=5.0)
    assert result["fraction_under_threshold"] == 0.5
    assert result["frames"] == 4
    np.testing.assert_array_equal(comfortable(scores, 5.0)[1], [False, True, False])


def test_first_frame_leaves_out_the_frames_before_the_first_full_window():
    scores = np.vstack([np.zeros((3, 3)), np.full((2, 3), 9.0)])
    result = comfort(scores, threshold=1.0, first_frame=3)
    assert result["frames"] == 2
    assert result["fraction_under_threshold"] == 0.0


def test_switches_count_every_change_of_preferred_view():
    scores = np.array([[0, 1, 2], [1, 0, 2], [2, 1, 0], [0, 1, 2], [0, 1, 2]], dtype=float)
    assert comfort(scores, 0.5)["preferred_view_switches"] == 3


@pytest.mark.parametrize(
    ("scores", "threshold", "first_frame", "message"),
    [
        (np.zeros((4, 3)), float("nan"), 0, "threshold"),
        (np.zeros(4), 1.0, 0, "shape"),
        (np.full((4, 3), np.inf), 1.0, 0, "finite"),
        (np.zeros((4, 3)), 1.0, 4, "first_frame"),
    ],
)
def test_bad_input_raises_a_named_error(scores, threshold, first_frame, message):
    with pytest.raises(MetricsError, match=message):
        comfort(scores, threshold, first_frame)


@settings(max_examples=80, deadline=None)
@given(
    arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=st.floats(0, 100)),
    st.floats(0, 100),
)
def test_comfort_figures_are_consistent_with_the_preferred_views(scores, threshold):
    result = comfort(scores, threshold)
    preferred = preferred_view(scores)
    assert np.all(scores[np.arange(len(scores)), preferred] == scores.min(axis=1))
    assert 0.0 <= result["fraction_under_threshold"] <= 1.0
    assert 0 <= result["preferred_view_switches"] <= len(scores) - 1
    assert sum(result["preferred_view_share"]) == pytest.approx(1.0)
    # a frame is under the threshold exactly when its preferred view is
    under = scores[np.arange(len(scores)), preferred] < threshold
    assert result["fraction_under_threshold"] == pytest.approx(np.mean(under))
