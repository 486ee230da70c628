"""Viewing comfort (the paper's Fig. 5, quantified; SPEC section 5, docs/metrics.md).

For one motion metric (M_J or M_S) with per-camera scores ``(T, 3)``:

- the **preferred view** of a frame is the camera with the lowest score (lower is
  smoother). On a tie the previous preferred view is kept if it is among the lowest,
  else the lowest-numbered camera wins, so a tie never counts as a switch;
- a camera is **comfortable** when its score is strictly below the comfort threshold
  (by default the mean "all cameras" score of the q3d run) and it is not sweeping
  (:func:`multicam_metrics.motion_quality.sweeping`: a camera that goes back and forth
  is not a comfortable view, however low its M_J);
- reported: the fraction of frames with at least one comfortable camera and the number
  of preferred-view switches, over the frames from ``first_frame`` on (the frames
  before the metric's first full window, which score 0 by convention, are left out).
"""

from __future__ import annotations

import math

import numpy as np

from multicam_metrics.errors import MetricsError


def _check_scores(scores: np.ndarray) -> np.ndarray:
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.shape[1] < 1:
        raise MetricsError(f"scores must be (T, cameras), got shape {scores.shape}")
    if not np.all(np.isfinite(scores)):
        raise MetricsError("scores must be finite")
    return scores


def preferred_view(scores: np.ndarray) -> np.ndarray:
    """Index (0-based) of the preferred camera of every frame of (T, cameras) scores."""
    scores = _check_scores(scores)
    preferred = np.zeros(scores.shape[0], dtype=np.int64)
    lowest = scores.min(axis=1, keepdims=True)
    is_lowest = scores == lowest
    first_lowest = np.argmax(is_lowest, axis=1)
    previous = -1
    for frame in range(scores.shape[0]):
        if previous >= 0 and is_lowest[frame, previous]:
            preferred[frame] = previous
        else:
            preferred[frame] = first_lowest[frame]
        previous = int(preferred[frame])
    return preferred


def comfortable(scores: np.ndarray, threshold: float) -> np.ndarray:
    """(T, cameras) bool: the camera's score is strictly below ``threshold``."""
    return _check_scores(scores) < _check_threshold(threshold)


def _check_threshold(threshold: float) -> float:
    if not isinstance(threshold, (int, float, np.number)) or not math.isfinite(threshold):
        raise MetricsError(f"comfort threshold must be a finite number, got {threshold!r}")
    return float(threshold)


def comfort(
    scores: np.ndarray,
    threshold: float,
    first_frame: int = 0,
    sweeping: np.ndarray | None = None,
) -> dict:
    """Comfort figures of one motion metric.

    Args:
        scores: (T, cameras) per-camera instantaneous scores.
        threshold: the comfort threshold.
        first_frame: first frame to analyse (the metric's first full window).
        sweeping: (T, cameras) bool, the camera sweeps at that frame (then it is not
            comfortable); None: no camera sweeps.

    Returns:
        ``{"threshold", "frames", "fraction_under_threshold",
        "preferred_view_switches", "preferred_view_share", "sweeping_fraction"}``: the
        fraction of frames with a comfortable camera, the share lists, per camera, the
        fraction of the analysed frames it was the preferred view, and the sweeping
        fraction, per camera, the fraction of them it swept.

    Raises:
        MetricsError: on a bad shape, a non-finite score or threshold, or a
            ``first_frame`` outside the run.
    """
    scores = _check_scores(scores)
    threshold = _check_threshold(threshold)
    if not 0 <= first_frame < scores.shape[0]:
        raise MetricsError(
            f"first_frame={first_frame} leaves no frame of a {scores.shape[0]}-frame run"
        )
    analysed = scores[first_frame:]
    sweeps = np.zeros(scores.shape, dtype=bool)
    if sweeping is not None:
        sweeps = np.asarray(sweeping, dtype=bool)
    if sweeps.shape != scores.shape:
        raise MetricsError(f"sweeping must be {scores.shape} like the scores, got {sweeps.shape}")
    sweeps = sweeps[first_frame:]
    preferred = preferred_view(analysed)
    under = np.any((analysed < threshold) & ~sweeps, axis=1)
    share = np.bincount(preferred, minlength=scores.shape[1]) / analysed.shape[0]
    return {
        "threshold": threshold,
        "frames": int(analysed.shape[0]),
        "fraction_under_threshold": float(np.mean(under)),
        "preferred_view_switches": int(np.count_nonzero(np.diff(preferred))),
        "preferred_view_share": [float(value) for value in share],
        "sweeping_fraction": [float(value) for value in sweeps.mean(axis=0)],
    }
