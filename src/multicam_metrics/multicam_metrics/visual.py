"""The four visual metrics of the paper (SPEC section 5, docs/metrics.md).

Per frame t, over the tissue grid (120 x 160 = 19200 points):

==========  =====================================================================
``M_V``     visibility: fraction of points with ``n_views >= 1``
``M_R``     reconstructability: fraction with ``n_views >= 2``
``M_TR``    tool-weighted reconstructability: ``sum(w [n_views >= 2]) / sum(w)``,
            ``w = B / 255`` (0 when every weight is 0)
``M_AR``    accumulative reconstructability: ``|R_t| / |R_{t-4} u ... u R_t|``, R_k the
            reconstructable set of frame k (0 when the union is empty; the first
            frames use the frames there are)
==========  =====================================================================

Every ratio is formed from integer counts (the 1/255 of the weight cancels), so the
streaming :class:`VisualTracker` and :func:`visual_series` give the same bits.
"""

from __future__ import annotations

import numpy as np

from multicam_metrics.config import ACCUMULATION_FRAMES, RECONSTRUCTABLE_VIEWS
from multicam_metrics.errors import MetricsError

VISUAL_NAMES = ("M_V", "M_R", "M_TR", "M_AR")


def _check_frame(n_views: np.ndarray, tool_weight_u8: np.ndarray) -> None:
    if n_views.ndim != 2 or n_views.size == 0:
        raise MetricsError(f"n_views must be a non-empty (H, W) map, got shape {n_views.shape}")
    if not np.issubdtype(n_views.dtype, np.integer):
        raise MetricsError(f"n_views must hold integer view counts, got dtype {n_views.dtype}")
    if tool_weight_u8.shape != n_views.shape:
        raise MetricsError(
            f"tool_weight shape {tool_weight_u8.shape} differs from n_views shape {n_views.shape}"
        )
    if tool_weight_u8.dtype != np.uint8:
        raise MetricsError(
            "tool_weight must be the uint8 B channel (weight = B/255), "
            f"got dtype {tool_weight_u8.dtype}"
        )


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator > 0 else 0.0


def frame_visual(
    n_views: np.ndarray,
    tool_weight_u8: np.ndarray,
    reconstructable_views: int = RECONSTRUCTABLE_VIEWS,
) -> tuple[float, float, float]:
    """M_V, M_R and M_T-R of one frame.

    Args:
        n_views: (H, W) integer map, number of cameras seeing each tissue point.
        tool_weight_u8: (H, W) uint8 B channel of the state (weight = B / 255).
        reconstructable_views: views needed to reconstruct a point (2).

    Returns:
        ``(M_V, M_R, M_TR)``, each in [0, 1].

    Raises:
        MetricsError: on a wrong shape or dtype.
    """
    n_views = np.asarray(n_views)
    tool_weight_u8 = np.asarray(tool_weight_u8)
    _check_frame(n_views, tool_weight_u8)
    reconstructable = n_views >= reconstructable_views
    return _frame_values(n_views, tool_weight_u8, reconstructable)


def _frame_values(
    n_views: np.ndarray, tool_weight_u8: np.ndarray, reconstructable: np.ndarray
) -> tuple[float, float, float]:
    points = n_views.size
    visible_count = int(np.count_nonzero(n_views >= 1))
    reconstructable_count = int(np.count_nonzero(reconstructable))
    weight_total = int(np.sum(tool_weight_u8, dtype=np.int64))
    weight_reconstructable = int(np.sum(tool_weight_u8[reconstructable], dtype=np.int64))
    return (
        visible_count / points,
        reconstructable_count / points,
        _ratio(weight_reconstructable, weight_total),
    )


class VisualTracker:
    """Streams the four visual metrics one frame at a time (M_A-R needs the last frames).

    Args:
        accumulation_frames: the M_A-R window (5 = frames t-4..t).
        reconstructable_views: views needed to reconstruct a point (2).
    """

    def __init__(
        self,
        accumulation_frames: int = ACCUMULATION_FRAMES,
        reconstructable_views: int = RECONSTRUCTABLE_VIEWS,
    ) -> None:
        if accumulation_frames < 1:
            raise MetricsError(f"accumulation_frames must be >= 1, got {accumulation_frames}")
        self.accumulation_frames = int(accumulation_frames)
        self.reconstructable_views = int(reconstructable_views)
        self.reset()

    def reset(self) -> None:
        """Forget every frame seen (start of a new run)."""
        self.frame = 0
        self._last_reconstructable: np.ndarray | None = None

    def update(self, n_views: np.ndarray, tool_weight_u8: np.ndarray) -> dict[str, float]:
        """Add frame ``self.frame`` and return its ``M_V, M_R, M_TR, M_AR``.

        Raises:
            MetricsError: on a wrong shape or dtype, or a grid that changed size.
        """
        n_views = np.asarray(n_views)
        tool_weight_u8 = np.asarray(tool_weight_u8)
        _check_frame(n_views, tool_weight_u8)
        if self._last_reconstructable is None:
            # Frame index at which each point was last reconstructable; -inf-like start.
            self._last_reconstructable = np.full(n_views.shape, np.iinfo(np.int64).min // 2)
        elif self._last_reconstructable.shape != n_views.shape:
            raise MetricsError(
                f"grid changed from {self._last_reconstructable.shape} to {n_views.shape} mid-run"
            )
        reconstructable = n_views >= self.reconstructable_views
        visibility, reconstructability, tool_weighted = _frame_values(
            n_views, tool_weight_u8, reconstructable
        )
        self._last_reconstructable[reconstructable] = self.frame
        oldest = self.frame - self.accumulation_frames + 1
        accumulated = int(np.count_nonzero(self._last_reconstructable >= oldest))
        self.frame += 1
        return {
            "M_V": visibility,
            "M_R": reconstructability,
            "M_TR": tool_weighted,
            "M_AR": _ratio(int(np.count_nonzero(reconstructable)), accumulated),
        }


def visual_series(
    n_views: np.ndarray,
    tool_weight: np.ndarray,
    accumulation_frames: int = ACCUMULATION_FRAMES,
    reconstructable_views: int = RECONSTRUCTABLE_VIEWS,
) -> dict[str, np.ndarray]:
    """The four visual metrics of every frame of a run.

    Args:
        n_views: (T, H, W) integer view counts.
        tool_weight: (T, H, W) uint8 B channel.

    Returns:
        ``{"M_V", "M_R", "M_TR", "M_AR"}`` -> (T,) float64 arrays, bit-equal to feeding
        the frames one by one to a :class:`VisualTracker` (it is the same code).

    Raises:
        MetricsError: on a wrong shape or dtype.
    """
    n_views = np.asarray(n_views)
    tool_weight = np.asarray(tool_weight)
    if n_views.ndim != 3 or tool_weight.shape != n_views.shape:
        raise MetricsError(
            f"n_views and tool_weight must both be (T, H, W); got {n_views.shape} and "
            f"{tool_weight.shape}"
        )
    tracker = VisualTracker(accumulation_frames, reconstructable_views)
    series = {name: np.zeros(n_views.shape[0]) for name in VISUAL_NAMES}
    for index in range(n_views.shape[0]):
        for name, value in tracker.update(n_views[index], tool_weight[index]).items():
            series[name][index] = value
    return series
