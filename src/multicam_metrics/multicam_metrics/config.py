"""The numbers of the paper's metrics (docs/metrics.md, SPEC section 5), in one place.

==============================  ===================================  ==================
paper / SPEC                    field                                default
==============================  ===================================  ==================
30 fps, dt                      ``fps``                              30
M_A-R "most recent five steps"  ``accumulation_frames``              5
n_views >= 2 (reconstructable)  ``reconstructable_views``            2
M_J window D = 4 dt             ``jerk_window_samples``              4 (fixed)
M_S trailing window             ``sparc_window_s``                   2.0 s
M_S max omega_c (40 pi)         ``sparc_max_cutoff_rad_s``           40 pi rad/s
M_S V-bar (amplitude threshold) ``sparc_amplitude_threshold``        0.05
M_S zero padding                ``sparc_padding_level``              4
==============================  ===================================  ==================
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from multicam_common.units import DEFAULT_FPS
from multicam_metrics.errors import MetricsError

ACCUMULATION_FRAMES = 5
RECONSTRUCTABLE_VIEWS = 2
JERK_WINDOW_SAMPLES = 4
SPARC_WINDOW_S = 2.0
SPARC_MAX_CUTOFF_RAD_S = 40.0 * math.pi
SPARC_AMPLITUDE_THRESHOLD = 0.05
SPARC_PADDING_LEVEL = 4
CAMERAS = 3


@dataclass(frozen=True)
class MetricsConfig:
    """Every tunable number of the metrics; ``MetricsConfig(**overrides)`` validates."""

    fps: float = DEFAULT_FPS
    accumulation_frames: int = ACCUMULATION_FRAMES
    reconstructable_views: int = RECONSTRUCTABLE_VIEWS
    sparc_window_s: float = SPARC_WINDOW_S
    sparc_max_cutoff_rad_s: float = SPARC_MAX_CUTOFF_RAD_S
    sparc_amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD
    sparc_padding_level: int = SPARC_PADDING_LEVEL

    def __post_init__(self) -> None:
        _check_positive("fps", self.fps)
        _check_positive("sparc_window_s", self.sparc_window_s)
        _check_positive("sparc_max_cutoff_rad_s", self.sparc_max_cutoff_rad_s)
        _check_int("accumulation_frames", self.accumulation_frames, minimum=1)
        _check_int("reconstructable_views", self.reconstructable_views, minimum=1)
        _check_int("sparc_padding_level", self.sparc_padding_level, minimum=0)
        threshold = self.sparc_amplitude_threshold
        if not isinstance(threshold, (int, float)) or not 0.0 < threshold < 1.0:
            raise MetricsError(
                f"invalid parameter sparc_amplitude_threshold={threshold!r}: must be in (0, 1)"
            )
        if self.sparc_window_samples < 2:
            raise MetricsError(
                f"invalid parameter sparc_window_s={self.sparc_window_s!r}: "
                f"covers fewer than 2 frames at {self.fps} fps"
            )

    @property
    def dt_s(self) -> float:
        """Frame period in seconds."""
        return 1.0 / self.fps

    @property
    def sparc_window_samples(self) -> int:
        """Speed samples in the trailing M_S window."""
        return round(self.sparc_window_s * self.fps)

    def replace(self, **changes: Any) -> MetricsConfig:
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


def _check_positive(name: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise MetricsError(f"invalid parameter {name}={value!r}: must be a finite number > 0")


def _check_int(name: str, value: Any, minimum: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise MetricsError(f"invalid parameter {name}={value!r}: must be an integer >= {minimum}")
