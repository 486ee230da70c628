"""The two motion metrics of the paper, per camera and frame (SPEC section 5, docs/metrics.md).

Both take a camera's actuated wall-coordinate trajectory ``p(t) = (x, y)`` in metres.

``M_J`` absolute (dimensionless) jerk, paper equation (2), over the trailing window of
4 samples (``D = 4 dt``)::

    M_J(t) = ||j||^2 dt * D^3 / v_M^2,   j = (third difference of p over t-3..t) / dt^3,
    v_M = max ||p(k) - p(k-1)|| / dt for k in t-2..t;   0 when v_M = 0.

``M_S`` spectral arc length (SPARC, paper equations (3)-(4)) of the speed profile
``v(k) = ||p(k) - p(k-1)|| / dt`` over the trailing 2 s window (see :func:`sparc`),
reported positive (lower is smoother); a still window scores 0.

Frames before a full window (t < 3 for M_J, t < 60 for M_S at 30 fps) score 0.
:class:`MotionTracker` streams the same numbers one frame at a time through the same
window functions, so online and offline values agree to the last bit.
"""

from __future__ import annotations

import math

import numpy as np

from multicam_metrics.config import (
    CAMERAS,
    JERK_WINDOW_SAMPLES,
    SPARC_AMPLITUDE_THRESHOLD,
    SPARC_MAX_CUTOFF_RAD_S,
    SPARC_PADDING_LEVEL,
    SPARC_WINDOW_S,
)
from multicam_metrics.errors import MetricsError

CAMERA_KEYS = ("camera1", "camera2", "camera3")


def _positive(name: str, value: float) -> float:
    if not isinstance(value, (int, float, np.number)) or not math.isfinite(value) or value <= 0:
        raise MetricsError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_trajectory(positions_m: np.ndarray) -> np.ndarray:
    positions_m = np.asarray(positions_m, dtype=np.float64)
    if positions_m.ndim != 2 or positions_m.shape[1] != 2:
        raise MetricsError(
            f"positions_m must be a (T, 2) trajectory, got shape {positions_m.shape}"
        )
    if not np.all(np.isfinite(positions_m)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(positions_m), axis=1))[0])
        raise MetricsError(f"positions_m has a non-finite value at frame {bad}")
    return positions_m


def window_speeds(positions_m: np.ndarray, dt_s: float) -> np.ndarray:
    """Speeds ``||p(k) - p(k-1)|| / dt`` along the second-last axis of ``(..., K, 2)``."""
    step = np.diff(positions_m, axis=-2)
    return np.hypot(step[..., 0], step[..., 1]) / dt_s


def window_jerk(windows_m: np.ndarray) -> np.ndarray:
    """M_J of 4-sample windows ``(..., 4, 2)``; one score per window.

    With ``j = d3 / dt^3`` (``d3`` the third difference), ``v_M = max ||d1|| / dt`` and
    ``D = 4 dt``, equation (2) is ``||d3||^2 / dt^6 * dt * 64 dt^3 * dt^2 / max ||d1||^2
    = 64 (||d3|| / max ||d1||)^2``: dt cancels and the score is scale-free, in [0, 1024]
    (``||d3|| <= 4 max ||d1||``). The ratio form has no dt^-6 to overflow or underflow.
    The shared kernel of :func:`jerk_series` and :class:`MotionTracker`.
    """
    third = np.diff(windows_m, n=3, axis=-2)[..., 0, :]
    step = np.diff(windows_m, axis=-2)
    peak_step = np.max(np.hypot(step[..., 0], step[..., 1]), axis=-1)
    moving = peak_step > 0.0
    ratio = np.zeros(peak_step.shape)
    ratio[moving] = np.hypot(third[moving, 0], third[moving, 1]) / peak_step[moving]
    return float(JERK_WINDOW_SAMPLES**3) * ratio * ratio


def jerk_series(positions_m: np.ndarray, dt_s: float) -> np.ndarray:
    """M_J of every frame of one camera's trajectory.

    Args:
        positions_m: (T, 2) wall coordinates in metres.
        dt_s: sample period in seconds (it cancels out of equation (2), see
            :func:`window_jerk`, but a bad period is still refused).

    Returns:
        (T,) float64 in [0, 1024]; frames 0..2 (no full window) score 0.

    Raises:
        MetricsError: on a wrong shape, a non-finite position or a bad ``dt_s``.
    """
    positions_m = _check_trajectory(positions_m)
    dt_s = _positive("dt_s", dt_s)
    frames = positions_m.shape[0]
    scores = np.zeros(frames)
    if frames >= JERK_WINDOW_SAMPLES:
        windows = np.stack(
            [
                positions_m[k : frames - JERK_WINDOW_SAMPLES + 1 + k]
                for k in range(JERK_WINDOW_SAMPLES)
            ],
            axis=-2,
        )
        scores[JERK_WINDOW_SAMPLES - 1 :] = window_jerk(windows)
    return scores


def sparc(
    speed: np.ndarray,
    fs: float,
    max_cutoff_rad_s: float = SPARC_MAX_CUTOFF_RAD_S,
    amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD,
    padding_level: int = SPARC_PADDING_LEVEL,
) -> float:
    """Spectral arc length of a speed profile, reported positive (lower is smoother).

    Zero-pads to ``2^(ceil(log2 N) + padding_level)`` samples, takes the one-sided
    magnitude spectrum (0 to Nyquist, never the mirrored half) normalised by its DC value,
    cuts it at ``omega_c = min(omega_c_max, last frequency with magnitude >= threshold)``
    with ``omega_c_max = min(max_cutoff_rad_s, Nyquist)``, and returns the arc length of
    that curve with frequency normalised by ``omega_c``.

    Args:
        speed: (N,) non-negative speed samples.
        fs: sample rate in Hz.
        max_cutoff_rad_s: the paper's 40 pi rad/s; clipped to Nyquist (pi fs).
        amplitude_threshold: V-bar of equation (4), 0.05.
        padding_level: extra powers of two of zero padding, 4.

    Returns:
        The arc length (>= 1 for any moving profile); 0.0 for a still profile.

    Raises:
        MetricsError: on an empty, non-1-D, non-finite or negative profile or a bad ``fs``.
    """
    speed = np.asarray(speed, dtype=np.float64)
    if speed.ndim != 1 or speed.size == 0:
        raise MetricsError(f"speed must be a non-empty 1-D profile, got shape {speed.shape}")
    if not np.all(np.isfinite(speed)) or np.any(speed < 0):
        raise MetricsError("speed must hold finite values >= 0")
    fs = _positive("fs", fs)
    options = (max_cutoff_rad_s, amplitude_threshold, padding_level)
    return float(sparc_rows(speed[np.newaxis], fs, *options)[0])


def sparc_rows(
    speeds: np.ndarray,
    fs: float,
    max_cutoff_rad_s: float = SPARC_MAX_CUTOFF_RAD_S,
    amplitude_threshold: float = SPARC_AMPLITUDE_THRESHOLD,
    padding_level: int = SPARC_PADDING_LEVEL,
) -> np.ndarray:
    """:func:`sparc` of each row of ``(R, N)`` checked speed profiles, one FFT for all.

    Each row's value is the one :func:`sparc` gives it alone, to the bit: the spectra,
    their normalisation and the arc's terms are element by element, and each row's terms
    are summed by ``np.sum`` over that row's own contiguous slice.
    """
    samples = 2 ** (math.ceil(math.log2(speeds.shape[-1])) + padding_level)
    magnitude = np.abs(np.fft.rfft(speeds, samples, axis=-1))
    dc = magnitude[:, :1]
    moving = dc[:, 0] > 0.0
    magnitude = np.divide(magnitude, dc, out=np.zeros_like(magnitude), where=dc > 0.0)
    frequency_rad_s = 2.0 * math.pi * np.fft.rfftfreq(samples, 1.0 / fs)
    cutoff_max = min(max_cutoff_rad_s, math.pi * fs)
    above = magnitude >= amplitude_threshold
    last_above = samples // 2 - np.argmax(above[:, ::-1], axis=-1)
    cutoff = np.minimum(cutoff_max, frequency_rad_s[last_above])
    kept = np.searchsorted(frequency_rad_s, cutoff, side="right")  # a prefix of the bins
    frequency_step = np.diff(frequency_rad_s)[np.newaxis] / frequency_rad_s[kept - 1, np.newaxis]
    magnitude_step = np.diff(magnitude, axis=-1)
    terms = np.sqrt(frequency_step * frequency_step + magnitude_step * magnitude_step)
    scores = np.zeros(speeds.shape[0])
    for row in np.flatnonzero(moving & (kept >= 2)):
        scores[row] = np.sum(terms[row, : kept[row] - 1])
    return scores


def sparc_series(
    positions_m: np.ndarray,
    dt_s: float,
    window_s: float = SPARC_WINDOW_S,
    **sparc_options: float,
) -> np.ndarray:
    """M_S of every frame of one camera's trajectory over a trailing window.

    The window at frame t holds the ``N = round(window_s / dt_s)`` speeds ending at t
    (so it spans positions t-N..t).

    Args:
        positions_m: (T, 2) wall coordinates in metres.
        dt_s: sample period in seconds.
        window_s: window length in seconds (2.0).
        **sparc_options: passed to :func:`sparc`.

    Returns:
        (T,) float64; frames t < N score 0.

    Raises:
        MetricsError: on a wrong shape, a non-finite position or bad ``dt_s`` / ``window_s``.
    """
    positions_m = _check_trajectory(positions_m)
    dt_s = _positive("dt_s", dt_s)
    window = sparc_window_samples(window_s, dt_s)
    speeds = window_speeds(positions_m, dt_s)  # speeds[k - 1] ends at frame k
    scores = np.zeros(positions_m.shape[0])
    if positions_m.shape[0] > window:  # the window ending at frame t: speeds[t - N : t]
        windows = np.lib.stride_tricks.sliding_window_view(speeds, window)
        scores[window:] = sparc_rows(windows, 1.0 / dt_s, **sparc_options)
    return scores


def sparc_window_samples(window_s: float, dt_s: float) -> int:
    """Speed samples in an M_S window of ``window_s`` seconds (at least 2)."""
    samples = round(_positive("window_s", window_s) / dt_s)
    if samples < 2:
        raise MetricsError(f"window_s={window_s} holds fewer than 2 samples at dt_s={dt_s}")
    return samples


def camera_means(scores: np.ndarray) -> dict[str, float]:
    """Per-camera means of (T, 3) scores and their mean over cameras (``"all"``)."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 2 or scores.shape[1] != CAMERAS or scores.shape[0] == 0:
        raise MetricsError(f"scores must be (T, {CAMERAS}) with T >= 1, got {scores.shape}")
    means = {key: float(np.mean(scores[:, index])) for index, key in enumerate(CAMERA_KEYS)}
    means["all"] = float(np.mean(scores.mean(axis=1)))
    return means


PATH_AFTER_FRAME = 200
"""``path_mm_after_frame_200`` counts the moves that reach frames after this one."""
MOVING_TOLERANCE_MM = 1e-6
"""A camera moved on a frame when its wall coordinate changed by more than this (mm)."""
PATH_NAMES = ("path_mm", f"path_mm_after_frame_{PATH_AFTER_FRAME}", "moving_fraction")


def camera_steps_mm(camera_wall_mm: np.ndarray) -> np.ndarray:
    """(T, 3) distance each camera moved to reach frame t, in mm (0 for frame 0)."""
    wall = np.asarray(camera_wall_mm, dtype=np.float64)
    if wall.ndim != 3 or wall.shape[1:] != (CAMERAS, 2) or wall.shape[0] == 0:
        raise MetricsError(f"camera_wall_mm must be (T, {CAMERAS}, 2), got {wall.shape}")
    steps = np.zeros(wall.shape[:2])
    steps[1:] = np.linalg.norm(np.diff(wall, axis=0), axis=2)
    return steps


def path_summary(steps_mm: np.ndarray) -> dict[str, dict[str, float]]:
    """Path length, path after frame 200 and the moving fraction, per camera and ``all``.

    ``path_mm`` sums each camera's frame-to-frame distance over the episode;
    ``path_mm_after_frame_200`` only the moves into frames 201 and later (a policy that
    makes a few early moves and then holds shows 0 there); ``moving_fraction`` is the
    fraction of the T - 1 frame-to-frame steps on which the camera moved. ``all`` is the
    mean over the three cameras.
    """
    steps = np.asarray(steps_mm, dtype=np.float64)
    if steps.ndim != 2 or steps.shape[1] != CAMERAS or steps.shape[0] == 0:
        raise MetricsError(f"steps must be (T, {CAMERAS}) with T >= 1, got {steps.shape}")
    moved = steps[1:] > MOVING_TOLERANCE_MM
    per_camera = {
        "path_mm": steps.sum(axis=0),
        PATH_NAMES[1]: steps[PATH_AFTER_FRAME + 1 :].sum(axis=0),
        "moving_fraction": moved.mean(axis=0) if len(moved) else np.zeros(CAMERAS),
    }
    summary = {}
    for name, values in per_camera.items():
        entry = {key: float(values[index]) for index, key in enumerate(CAMERA_KEYS)}
        entry["all"] = float(np.mean(values))
        summary[name] = entry
    return summary


def motion_series(
    camera_wall_m: np.ndarray,
    dt_s: float,
    window_s: float = SPARC_WINDOW_S,
    **sparc_options: float,
) -> tuple[np.ndarray, np.ndarray]:
    """M_J and M_S of all cameras: (T, 3) each, for a (T, 3, 2) trajectory in metres."""
    camera_wall_m = np.asarray(camera_wall_m, dtype=np.float64)
    if camera_wall_m.ndim != 3 or camera_wall_m.shape[1:] != (CAMERAS, 2):
        raise MetricsError(
            f"camera_wall_m must be (T, {CAMERAS}, 2), got shape {camera_wall_m.shape}"
        )
    jerk = np.stack([jerk_series(camera_wall_m[:, i], dt_s) for i in range(CAMERAS)], axis=1)
    arc = np.stack(
        [
            sparc_series(camera_wall_m[:, i], dt_s, window_s, **sparc_options)
            for i in range(CAMERAS)
        ],
        axis=1,
    )
    return jerk, arc


class MotionTracker:
    """Streams M_J and M_S of every camera, one frame of wall positions at a time.

    Args:
        dt_s: frame period in seconds.
        window_s: the M_S window in seconds.
        cameras: number of cameras (3).
        **sparc_options: passed to :func:`sparc`.
    """

    def __init__(
        self,
        dt_s: float,
        window_s: float = SPARC_WINDOW_S,
        cameras: int = CAMERAS,
        **sparc_options: float,
    ) -> None:
        self.dt_s = _positive("dt_s", dt_s)
        self.sparc_options = sparc_options
        self.window = sparc_window_samples(window_s, self.dt_s)
        self.cameras = int(cameras)
        self.reset()

    def reset(self) -> None:
        """Forget every frame seen (start of a new run)."""
        self.frame = 0
        self._positions = np.zeros((self.cameras, JERK_WINDOW_SAMPLES, 2))
        self._speeds = np.zeros((self.cameras, self.window))

    def check(self, camera_wall_m: np.ndarray) -> np.ndarray:
        """``camera_wall_m`` as float64 (cameras, 2), or :class:`MetricsError` if it is not."""
        camera_wall_m = np.asarray(camera_wall_m, dtype=np.float64)
        if camera_wall_m.shape != (self.cameras, 2) or not np.all(np.isfinite(camera_wall_m)):
            raise MetricsError(
                f"camera_wall_m must be finite with shape ({self.cameras}, 2), got "
                f"{camera_wall_m.shape} {camera_wall_m.tolist()}"
            )
        return camera_wall_m

    def update(self, camera_wall_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Add one frame of (cameras, 2) wall positions in metres.

        Returns:
            ``(jerk, arc)``: (cameras,) M_J and M_S of this frame.

        Raises:
            MetricsError: on a wrong shape or a non-finite position.
        """
        camera_wall_m = self.check(camera_wall_m)
        self._positions = np.roll(self._positions, -1, axis=1)
        self._positions[:, -1] = camera_wall_m
        if self.frame >= 1:
            self._speeds = np.roll(self._speeds, -1, axis=1)
            self._speeds[:, -1] = window_speeds(self._positions[:, -2:], self.dt_s)[:, 0]
        jerk = np.zeros(self.cameras)
        arc = np.zeros(self.cameras)
        if self.frame >= JERK_WINDOW_SAMPLES - 1:
            jerk = window_jerk(self._positions)
        if self.frame >= self.window:
            arc = np.array(
                [
                    sparc(self._speeds[i], 1.0 / self.dt_s, **self.sparc_options)
                    for i in range(self.cameras)
                ]
            )
        self.frame += 1
        return jerk, arc
