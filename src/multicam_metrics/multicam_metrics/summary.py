"""A run's per-frame metric series and the summary JSON built from them.

A run is a :class:`multicam_common.record.RunRecord` (from the in-process episode or a
bag); the metrics read these of its arrays:

==================  ===================  ==========================================
attribute           shape / dtype        meaning
==================  ===================  ==========================================
``n_views``         (T, H, W) integer    cameras seeing each tissue point
``tool_weight``     (T, H, W) uint8      the state's B channel (weight = B / 255)
``camera_wall_mm``  (T, 3, 2) float      camera wall coordinates in mm
``dt_s``            float                frame period
==================  ===================  ==========================================
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from multicam_common.record import RunRecord
from multicam_common.units import MM_PER_M
from multicam_metrics.comfort import comfort
from multicam_metrics.config import CAMERAS, JERK_WINDOW_SAMPLES, MetricsConfig
from multicam_metrics.errors import MetricsError
from multicam_metrics.motion import (
    camera_means,
    camera_steps_mm,
    motion_series,
    path_summary,
    sparc_window_samples,
)
from multicam_metrics.motion_quality import (
    camera_moves_mm,
    quality_series,
    quality_summary,
    sweeping,
)
from multicam_metrics.online import METRIC_NAMES
from multicam_metrics.visual import VISUAL_NAMES, visual_series

MOTION_NAMES = ("M_J", "M_S")
ComfortThreshold = float | Mapping[str, float] | None


@dataclass(frozen=True)
class RunSeries:
    """Per-frame metrics of one run.

    Attributes:
        visual: ``M_V, M_R, M_TR, M_AR`` -> (T,) arrays.
        jerk: (T, 3) per-camera M_J.
        arc: (T, 3) per-camera M_S.
        first_full_frame: ``{"M_J": 3, "M_S": 60}``, the first frame with a full window.
        steps_mm: (T, 3) distance each camera moved to reach each frame (mm).
        moves_mm: (T, 3, 2) the signed move of each camera into each frame (mm).
    """

    visual: dict[str, np.ndarray]
    jerk: np.ndarray
    arc: np.ndarray
    first_full_frame: dict[str, int]
    dt_s: float
    steps_mm: np.ndarray
    moves_mm: np.ndarray

    @property
    def frames(self) -> int:
        """Number of frames T."""
        return int(self.jerk.shape[0])

    def motion(self, name: str) -> np.ndarray:
        """(T, 3) scores of motion metric ``"M_J"`` or ``"M_S"``."""
        if name not in MOTION_NAMES:
            raise MetricsError(f"unknown motion metric {name!r}; expected one of {MOTION_NAMES}")
        return self.jerk if name == "M_J" else self.arc

    def per_frame(self) -> dict[str, np.ndarray]:
        """Every metric by its online name (:data:`~multicam_metrics.online.METRIC_NAMES`)."""
        values = {name: self.visual[name] for name in VISUAL_NAMES}
        for prefix in MOTION_NAMES:
            scores = self.motion(prefix)
            for index in range(scores.shape[1]):
                values[f"{prefix}_camera{index + 1}"] = scores[:, index]
            values[f"{prefix}_all"] = scores.mean(axis=1)
        keys = [f"camera{index + 1}" for index in range(CAMERAS)] + ["all"]
        for name, running in quality_series(self.moves_mm, self.dt_s).items():
            for index, key in enumerate(keys):
                values[f"{name}_{key}"] = running[:, index]
        return {name: values[name] for name in METRIC_NAMES}


def run_series(record: RunRecord, config: MetricsConfig | None = None) -> RunSeries:
    """Compute every per-frame metric of a record (see the module docstring).

    Raises:
        MetricsError: on mismatched lengths, a bad shape or dtype.
    """
    config = config or MetricsConfig()
    n_views = np.asarray(record.n_views)
    tool_weight = np.asarray(record.tool_weight)
    camera_wall_mm = np.asarray(record.camera_wall_mm, dtype=np.float64)
    frames = camera_wall_mm.shape[0] if camera_wall_mm.ndim == 3 else -1
    if camera_wall_mm.shape[1:] != (CAMERAS, 2) or frames < 1:
        raise MetricsError(
            f"camera_wall_mm must be (T, {CAMERAS}, 2) with T >= 1, got {camera_wall_mm.shape}"
        )
    if n_views.shape[:1] != (frames,) or tool_weight.shape[:1] != (frames,):
        raise MetricsError(
            f"frame counts differ: n_views {n_views.shape}, tool_weight {tool_weight.shape}, "
            f"camera_wall_mm {camera_wall_mm.shape}"
        )
    dt_s = float(record.dt_s)
    jerk, arc = motion_series(
        camera_wall_mm / MM_PER_M,
        dt_s,
        config.sparc_window_s,
        max_cutoff_rad_s=config.sparc_max_cutoff_rad_s,
        amplitude_threshold=config.sparc_amplitude_threshold,
        padding_level=config.sparc_padding_level,
    )
    return RunSeries(
        visual=visual_series(
            n_views, tool_weight, config.accumulation_frames, config.reconstructable_views
        ),
        jerk=jerk,
        arc=arc,
        first_full_frame=first_full_frames(frames, dt_s, config),
        dt_s=dt_s,
        steps_mm=camera_steps_mm(camera_wall_mm),
        moves_mm=camera_moves_mm(camera_wall_mm),
    )


def first_full_frames(frames: int, dt_s: float, config: MetricsConfig) -> dict[str, int]:
    """``{"M_J": 3, "M_S": 60}``: each motion metric's first frame with a full window."""
    return {
        "M_J": min(JERK_WINDOW_SAMPLES - 1, frames - 1),
        "M_S": min(sparc_window_samples(config.sparc_window_s, dt_s), frames - 1),
    }


class SeriesRecorder:
    """Keeps a run's per-frame metric *values* (as :class:`~multicam_metrics.online.OnlineMetrics`
    streams them) and wall positions, and builds the same :class:`RunSeries` and summary as
    :func:`run_series` on the whole record, without the record's images.

    That is 112 bytes a frame instead of the ~38 kB of a frame's n_views and tool weight, so
    a metrics node's memory stays flat over a long run (18 000 frames: 2 MB instead of 690 MB).
    """

    _COLUMNS = len(METRIC_NAMES) + 2 * CAMERAS  # the values, then the wall x, y of each camera

    def __init__(self, config: MetricsConfig | None = None, capacity: int = 1024) -> None:
        self.config = config or MetricsConfig()
        self._rows = np.empty((capacity, self._COLUMNS), dtype=np.float64)
        self.frames = 0

    def add(self, values: Mapping[str, float], camera_wall_mm: np.ndarray) -> None:
        """Store one frame: its metric values by name and its (3, 2) wall positions (mm)."""
        if self.frames == self._rows.shape[0]:
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
        row = self._rows[self.frames]
        row[: len(METRIC_NAMES)] = [values[name] for name in METRIC_NAMES]
        row[len(METRIC_NAMES) :] = np.asarray(camera_wall_mm, dtype=np.float64).reshape(-1)
        self.frames += 1

    def series(self) -> RunSeries:
        """The stored frames as a :class:`RunSeries` (equal to :func:`run_series`'s)."""
        if self.frames == 0:
            raise MetricsError("no frame was added")
        rows = self._rows[: self.frames]
        wall = rows[:, len(METRIC_NAMES) :].reshape(-1, CAMERAS, 2)
        column = {name: rows[:, index] for index, name in enumerate(METRIC_NAMES)}
        per_camera = [f"camera{index + 1}" for index in range(CAMERAS)]
        return RunSeries(
            visual={name: column[name].copy() for name in VISUAL_NAMES},
            jerk=np.stack([column[f"M_J_{key}"] for key in per_camera], axis=1),
            arc=np.stack([column[f"M_S_{key}"] for key in per_camera], axis=1),
            first_full_frame=first_full_frames(self.frames, self.config.dt_s, self.config),
            dt_s=self.config.dt_s,
            steps_mm=camera_steps_mm(wall),
            moves_mm=camera_moves_mm(wall),
        )

    def summarise(self, comfort_threshold: ComfortThreshold = None) -> dict:
        """The run's summary (:func:`summarise`'s schema and values)."""
        return summarise_series(self.series(), comfort_threshold)


def motion_means(series: RunSeries) -> dict[str, dict[str, float]]:
    """``{"M_J": {"camera1", "camera2", "camera3", "all"}, "M_S": {...}}`` over all frames."""
    return {name: camera_means(series.motion(name)) for name in MOTION_NAMES}


def motion_summary(series: RunSeries) -> dict[str, dict[str, float]]:
    """The motion means plus ``path_mm``, ``path_mm_after_frame_200``, ``moving_fraction``,
    ``reversals_per_s`` and ``path_efficiency`` (:mod:`multicam_metrics.motion_quality`)."""
    return {
        **motion_means(series),
        **path_summary(series.steps_mm),
        **quality_summary(series.moves_mm, series.dt_s),
    }


def resolve_thresholds(
    threshold: ComfortThreshold, series: RunSeries
) -> dict[str, tuple[float, str]]:
    """The comfort threshold of each motion metric and where it came from.

    Args:
        threshold: ``None`` (use this run's own all-camera mean), one number for both
            metrics, or a mapping with ``"M_J"`` and/or ``"M_S"`` (the others: own mean).

    Returns:
        ``{"M_J": (value, source), "M_S": (value, source)}``.
    """
    own = motion_means(series)
    resolved = {}
    for name in MOTION_NAMES:
        if isinstance(threshold, Mapping):
            value = threshold.get(name)
        else:
            value = threshold
        if value is None:
            resolved[name] = (own[name]["all"], "run mean")
        else:
            resolved[name] = (float(value), "given")
    return resolved


def summarise_series(series: RunSeries, comfort_threshold: ComfortThreshold = None) -> dict:
    """The ``visual`` / ``motion`` / ``comfort`` summary of precomputed series."""
    comfort_part = {}
    sweeps = sweeping(series.moves_mm)
    for name, (value, source) in resolve_thresholds(comfort_threshold, series).items():
        first = series.first_full_frame[name]
        comfort_part[name] = comfort(series.motion(name), value, first, sweeping=sweeps)
        comfort_part[name]["threshold_source"] = source
    return {
        "frames": series.frames,
        "visual": {name: float(np.mean(series.visual[name])) for name in VISUAL_NAMES},
        "motion": motion_summary(series),
        "comfort": comfort_part,
    }


def summarise(
    record: RunRecord,
    comfort_threshold: ComfortThreshold = None,
    config: MetricsConfig | None = None,
) -> dict:
    """Mean metrics and comfort of a run, as written into the run's summary JSON.

    Returns:
        ``{"frames", "visual": {"M_V", "M_R", "M_TR", "M_AR"},
        "motion": {"M_J": {"camera1", "camera2", "camera3", "all"}, "M_S": {...},
        "path_mm": {...}, "path_mm_after_frame_200": {...}, "moving_fraction": {...},
        "reversals_per_s": {...}, "path_efficiency": {...}},
        "comfort": {"M_J": {...}, "M_S": {...}}}`` (see :func:`comfort.comfort`).

    Raises:
        MetricsError: on a malformed record or threshold.
    """
    return summarise_series(run_series(record, config), comfort_threshold)
