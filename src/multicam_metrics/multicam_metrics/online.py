"""Every per-frame metric of a run, one frame at a time (the metrics node's core).

:class:`OnlineMetrics` composes :class:`~multicam_metrics.visual.VisualTracker` and
:class:`~multicam_metrics.motion.MotionTracker`, the same kernels the offline series
use, so its values equal :func:`multicam_metrics.summary.run_series` frame for frame.
"""

from __future__ import annotations

import numpy as np

from multicam_common.units import MM_PER_M, quantise_mm
from multicam_metrics.config import CAMERAS, MetricsConfig
from multicam_metrics.motion import MotionTracker
from multicam_metrics.motion_quality import QUALITY_NAMES, QualityTracker
from multicam_metrics.visual import VISUAL_NAMES, VisualTracker


def metric_names(cameras: int = CAMERAS) -> tuple[str, ...]:
    """The stable names of the per-frame metrics, in publishing order."""
    per_camera = [f"camera{i + 1}" for i in range(cameras)] + ["all"]
    return (
        *VISUAL_NAMES,
        *(f"M_J_{key}" for key in per_camera),
        *(f"M_S_{key}" for key in per_camera),
        *(f"{name}_{key}" for name in QUALITY_NAMES for key in per_camera),
    )


METRIC_NAMES = metric_names()


def motion_values(jerk: np.ndarray, arc: np.ndarray) -> dict[str, float]:
    """Name the per-camera M_J / M_S of one frame and add their camera means (``_all``)."""
    values: dict[str, float] = {}
    for prefix, scores in (("M_J", jerk), ("M_S", arc)):
        for index, score in enumerate(scores):
            values[f"{prefix}_camera{index + 1}"] = float(score)
        values[f"{prefix}_all"] = float(np.mean(scores))
    return values


def quality_values(reversals: np.ndarray, efficiency: np.ndarray) -> dict[str, float]:
    """Name one frame's running motion quality, (4,) each: cameras 1-3 and ``all``."""
    keys = [f"camera{i + 1}" for i in range(CAMERAS)] + ["all"]
    values = {}
    for name, running in (("reversals_per_s", reversals), ("path_efficiency", efficiency)):
        values.update({f"{name}_{key}": float(v) for key, v in zip(keys, running, strict=True)})
    return values


class OnlineMetrics:
    """Streams ``M_V, M_R, M_TR, M_AR, M_J_camera1..3, M_J_all, M_S_camera1..3, M_S_all``
    and the running motion quality (``reversals_per_s_*``, ``path_efficiency_*``, NaN
    before a window qualifies; :mod:`multicam_metrics.motion_quality`).

    Args:
        config: metric parameters (defaults: SPEC section 5).
    """

    def __init__(self, config: MetricsConfig | None = None) -> None:
        self.config = config or MetricsConfig()
        self.visual = VisualTracker(
            self.config.accumulation_frames, self.config.reconstructable_views
        )
        self.motion = MotionTracker(
            self.config.dt_s,
            self.config.sparc_window_s,
            CAMERAS,
            max_cutoff_rad_s=self.config.sparc_max_cutoff_rad_s,
            amplitude_threshold=self.config.sparc_amplitude_threshold,
            padding_level=self.config.sparc_padding_level,
        )
        self.quality = QualityTracker(self.config.dt_s)

    @property
    def frame(self) -> int:
        """Index of the next frame to be added."""
        return self.visual.frame

    def reset(self) -> None:
        """Start a new run."""
        self.visual.reset()
        self.motion.reset()
        self.quality.reset()

    def update(
        self, n_views: np.ndarray, tool_weight_u8: np.ndarray, camera_wall_m: np.ndarray
    ) -> dict[str, float]:
        """Add one frame and return its metrics by name (see :data:`METRIC_NAMES`).

        Args:
            n_views: (120, 160) integer view counts.
            tool_weight_u8: (120, 160) uint8 B channel.
            camera_wall_m: (3, 2) camera wall coordinates in metres.

        Raises:
            MetricsError: on a wrong shape, dtype or non-finite position (the frame is
                then not added).
        """
        positions_m = self.motion.check(camera_wall_m)  # before the visual tracker moves on
        values = self.visual.update(n_views, tool_weight_u8)
        values.update(motion_values(*self.motion.update(positions_m)))
        values.update(quality_values(*self.quality.update(quantise_mm(positions_m * MM_PER_M))))
        return values
