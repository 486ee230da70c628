"""Units and rates shared by the core and the messages (REP 103: messages are SI).

The core works in millimetres and frames, every message in metres and seconds; these are
the only conversion factors, so ``/ MM_PER_M`` reads as "mm to m" wherever it appears.
"""

from __future__ import annotations

import numpy as np

MM_PER_M = 1000.0
"""Millimetres in a metre: ``position_m = position_mm / MM_PER_M``."""

NANOSECONDS_PER_SECOND = 1_000_000_000
"""A ROS stamp is ``sec`` + ``nanosec``; sim time is ``frame / fps`` rounded to the ns."""

DEFAULT_FPS = 30.0
"""The scene's frame rate (SceneConfig.fps) and the rate assumed for a bag that names none."""


def quantise_mm(positions_mm: np.ndarray) -> np.ndarray:
    """Round wall positions to the 1 nm grid, so that mm -> m -> mm through ROS is exact."""
    return np.round(np.asarray(positions_mm, dtype=np.float64), 6) + 0.0
