"""Motion quality: the back-and-forth that M_J and M_S do not see (docs/metrics.md).

A camera that sweeps at constant speed has no jerk between its reversals and a flat speed
profile, so M_J and M_S score it as smooth. Two measures see it, per camera and ``all``,
from the wall-coordinate moves ``m(t) = p(t) - p(t - 1)`` in mm:

``reversals_per_s``
    For each axis, the sequence of its non-zero moves (holds skipped), and the number of
    sign changes between consecutive ones; summed over the two axes and divided by the
    duration, frames x dt. A straight move or a step-and-hold scores 0; a triangle wave
    of period P seconds scores 2 / P on each axis it moves along. ``all`` is the mean
    over the cameras.
``path_efficiency``
    The run is cut into consecutive windows of ``window_frames`` (30 = 1 s) moves from
    frame 0 (window k holds the moves into frames 30k + 1 .. 30k + 30; a last, shorter
    remainder is left out). In each window where the camera travels at least
    ``min_path_mm`` (5 mm), the net displacement over the path. The median of those
    windows: 1 is a straight line, a triangle wave is far below 1. ``None`` when no
    window qualifies (the camera never moved with purpose). ``all`` is the median of the
    qualifying windows of every camera together.

**Sweeping**, for the comfort analysis: a camera sweeps at frame t when the trailing
window (the moves into frames t - 29 .. t) has a path of at least ``min_path_mm`` and a
net displacement under ``sweep_efficiency`` (0.5) of it. A sweeping camera is not a
comfortable view, however low its M_J (:func:`multicam_metrics.comfort.comfort`).

:func:`quality_series` gives the running values frame by frame (what the metrics node
publishes online): at frame t, the reversals so far over (t + 1) x dt, and the median of
the windows completed by frame t (NaN before the first). At the last frame they equal the
summary's :func:`quality_summary`.
"""

from __future__ import annotations

import math

import numpy as np

from multicam_metrics.config import CAMERAS
from multicam_metrics.errors import MetricsError

CAMERA_KEYS = ("camera1", "camera2", "camera3")
QUALITY_NAMES = ("reversals_per_s", "path_efficiency")
WINDOW_FRAMES = 30
"""Moves per path-efficiency window (1 s at 30 fps)."""
MIN_WINDOW_PATH_MM = 5.0
"""A window counts for path efficiency when the camera travels at least this far in it."""
SWEEP_EFFICIENCY = 0.5
"""A trailing window with at least MIN_WINDOW_PATH_MM of path and less than this net
displacement per path is a sweep."""
STILL_MM = 1e-9
"""A move at most this long (mm) is a hold (positions live on a 1 nm grid)."""


def camera_moves_mm(camera_wall_mm: np.ndarray) -> np.ndarray:
    """(T, 3, 2) signed move of each camera into frame t, in mm (0 for frame 0)."""
    wall = np.asarray(camera_wall_mm, dtype=np.float64)
    if wall.ndim != 3 or wall.shape[1:] != (CAMERAS, 2) or wall.shape[0] == 0:
        raise MetricsError(f"camera_wall_mm must be (T, {CAMERAS}, 2), got {wall.shape}")
    moves = np.zeros(wall.shape)
    moves[1:] = np.diff(wall, axis=0)
    return moves


def _check_moves(moves_mm: np.ndarray) -> np.ndarray:
    moves = np.asarray(moves_mm, dtype=np.float64)
    if moves.ndim != 3 or moves.shape[1:] != (CAMERAS, 2) or moves.shape[0] == 0:
        raise MetricsError(f"moves_mm must be (T, {CAMERAS}, 2) with T >= 1, got {moves.shape}")
    if not np.all(np.isfinite(moves)):
        raise MetricsError("moves_mm must be finite")
    return moves


def reversal_flags(moves_mm: np.ndarray) -> np.ndarray:
    """(T, 3) reversals at each frame: per camera, the axes whose move into frame t has
    the opposite sign of that axis's previous non-zero move (0, 1 or 2)."""
    moves = _check_moves(moves_mm)
    signs = np.where(moves > STILL_MM, 1.0, np.where(moves < -STILL_MM, -1.0, 0.0))
    flags = np.zeros(moves.shape[:2])
    for camera in range(CAMERAS):
        for axis in range(2):
            sign = signs[:, camera, axis]
            moving = np.flatnonzero(sign)
            changed = moving[1:][sign[moving[1:]] != sign[moving[:-1]]]
            flags[changed, camera] += 1
    return flags


def window_efficiencies(
    moves_mm: np.ndarray,
    window_frames: int = WINDOW_FRAMES,
    min_path_mm: float = MIN_WINDOW_PATH_MM,
) -> list[list[tuple[int, float]]]:
    """Per camera, ``(completing frame, net / path)`` of each qualifying window."""
    moves = _check_moves(moves_mm)
    windows: list[list[tuple[int, float]]] = [[] for _ in range(CAMERAS)]
    for start in range(1, moves.shape[0] - window_frames + 1, window_frames):
        for camera, value in enumerate(
            block_efficiency(moves[start : start + window_frames], min_path_mm)
        ):
            if value is not None:
                windows[camera].append((start + window_frames - 1, value))
    return windows


def block_efficiency(
    block_mm: np.ndarray, min_path_mm: float = MIN_WINDOW_PATH_MM
) -> list[float | None]:
    """Net displacement over path of each camera in a window of moves (n, 3, 2); None
    where the path is under ``min_path_mm``."""
    path = np.hypot(block_mm[..., 0], block_mm[..., 1]).sum(axis=0)
    net_vector = block_mm.sum(axis=0)
    net = np.hypot(net_vector[:, 0], net_vector[:, 1])
    return [float(net[c] / path[c]) if path[c] >= min_path_mm else None for c in range(CAMERAS)]


def sweeping(
    moves_mm: np.ndarray,
    window_frames: int = WINDOW_FRAMES,
    min_path_mm: float = MIN_WINDOW_PATH_MM,
    efficiency: float = SWEEP_EFFICIENCY,
) -> np.ndarray:
    """(T, 3) bool: the camera sweeps at frame t (see the module docstring)."""
    moves = _check_moves(moves_mm)
    lengths = np.hypot(moves[..., 0], moves[..., 1])
    cumulative_path = np.cumsum(lengths, axis=0)
    cumulative_move = np.cumsum(moves, axis=0)
    earlier = np.arange(moves.shape[0]) - window_frames
    path = cumulative_path - np.where(
        earlier[:, None] >= 0, cumulative_path[np.maximum(earlier, 0)], 0.0
    )
    net_vector = cumulative_move - np.where(
        earlier[:, None, None] >= 0, cumulative_move[np.maximum(earlier, 0)], 0.0
    )
    net = np.hypot(net_vector[..., 0], net_vector[..., 1])
    return (path >= min_path_mm) & (net < efficiency * path)


def _median_or_none(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def quality_summary(moves_mm: np.ndarray, dt_s: float) -> dict[str, dict[str, float | None]]:
    """``{"reversals_per_s": {camera1..3, all}, "path_efficiency": {camera1..3, all}}``."""
    moves = _check_moves(moves_mm)
    if not math.isfinite(dt_s) or dt_s <= 0:
        raise MetricsError(f"dt_s must be a finite number > 0, got {dt_s!r}")
    rates = reversal_flags(moves).sum(axis=0) / (moves.shape[0] * dt_s)
    reversals = {key: float(rates[index]) for index, key in enumerate(CAMERA_KEYS)}
    reversals["all"] = float(np.mean(rates))
    windows = window_efficiencies(moves)
    efficiency = {
        key: _median_or_none([value for _, value in windows[index]])
        for index, key in enumerate(CAMERA_KEYS)
    }
    efficiency["all"] = _median_or_none([value for camera in windows for _, value in camera])
    return {"reversals_per_s": reversals, "path_efficiency": efficiency}


def quality_series(moves_mm: np.ndarray, dt_s: float) -> dict[str, np.ndarray]:
    """The running values frame by frame: ``reversals_per_s`` and ``path_efficiency``,
    each (T, 4): cameras 1-3 and ``all`` (NaN efficiency before a window qualifies)."""
    moves = _check_moves(moves_mm)
    frames = moves.shape[0]
    elapsed = (np.arange(frames) + 1.0) * dt_s
    rates = np.cumsum(reversal_flags(moves), axis=0) / elapsed[:, None]
    reversals = np.concatenate([rates, rates.mean(axis=1, keepdims=True)], axis=1)
    efficiency = np.full((frames, CAMERAS + 1), np.nan)
    windows = window_efficiencies(moves)
    completions = sorted({frame for camera in windows for frame, _ in camera})
    for position, frame in enumerate(completions):
        until = completions[position + 1] if position + 1 < len(completions) else frames
        done = [
            [value for end, value in windows[camera] if end <= frame] for camera in range(CAMERAS)
        ]
        efficiency[frame:until] = _running_efficiency(done)
    return {"reversals_per_s": reversals, "path_efficiency": efficiency}


def _running_efficiency(done: list[list[float]]) -> np.ndarray:
    """(4,) medians of each camera's windows so far and of all of them (NaN: none yet)."""
    values = [float(np.median(camera)) if camera else math.nan for camera in done]
    pooled = [value for camera in done for value in camera]
    return np.array([*values, float(np.median(pooled)) if pooled else math.nan])


class QualityTracker:
    """Streams :func:`quality_series` one frame of wall positions at a time, with the same
    arithmetic, so online and offline values are equal to the last bit."""

    def __init__(self, dt_s: float) -> None:
        if not math.isfinite(dt_s) or dt_s <= 0:
            raise MetricsError(f"dt_s must be a finite number > 0, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.reset()

    def reset(self) -> None:
        """Forget every frame seen (start of a new run)."""
        self.frame = 0
        self._previous: np.ndarray | None = None
        self._last_sign = np.zeros((CAMERAS, 2))
        self._reversals = np.zeros((1, CAMERAS))
        self._block = np.zeros((WINDOW_FRAMES, CAMERAS, 2))
        self._done: list[list[float]] = [[] for _ in range(CAMERAS)]
        self._efficiency = np.full(CAMERAS + 1, np.nan)

    def update(self, camera_wall_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add one frame's (3, 2) wall positions in mm; returns its ``(reversals_per_s,
        path_efficiency)``, (4,) each: cameras 1-3 and ``all``."""
        wall = np.asarray(camera_wall_mm, dtype=np.float64).reshape(CAMERAS, 2)
        move = np.zeros((CAMERAS, 2)) if self._previous is None else wall - self._previous
        self._previous = wall
        sign = np.where(move > STILL_MM, 1.0, np.where(move < -STILL_MM, -1.0, 0.0))
        changed = (sign != 0) & (self._last_sign != 0) & (sign != self._last_sign)
        self._reversals = self._reversals + changed.sum(axis=1)[None]
        self._last_sign = np.where(sign != 0, sign, self._last_sign)
        if self.frame >= 1:
            self._block[(self.frame - 1) % WINDOW_FRAMES] = move
            if self.frame % WINDOW_FRAMES == 0:
                for camera, value in enumerate(block_efficiency(self._block)):
                    if value is not None:
                        self._done[camera].append(value)
                if any(self._done):
                    self._efficiency = _running_efficiency(self._done)
        rates = self._reversals / ((self.frame + 1.0) * self.dt_s)
        self.frame += 1
        return np.concatenate([rates, rates.mean(axis=1, keepdims=True)], axis=1)[
            0
        ], self._efficiency.copy()
