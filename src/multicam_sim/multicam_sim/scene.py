"""The simulated surgical scene: breathing tissue, heartbeat, a palpating tool (SPEC 1).

A sequence is fully determined by its integer seed: :class:`Scene` draws every random
choice (organ bumps, breathing weight, heartbeat region, tool path and palpation times)
once from ``numpy.random.default_rng(seed)`` and then evaluates frames as pure functions
of the frame index.

World frame ``abdomen``: x right, y forward, z up, origin at the tissue patch centre.
Grid cell (r, c) — row along y, column along x — is tissue point and state pixel (r, c).

The sequence is ``config.frames`` long (the test sequence: 1000 frames, the tool's x trend
spans them), and it goes on past that for any number of frames: breathing, heartbeat, the
tool's wander and hover are functions of time; the x trend runs back and forth (a
triangle wave over the sequence length, so the tool never leaves its travel); further
palpations are drawn, in order, from the same generator. Frames inside the sequence are
exactly what they were before the continuation existed.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from multicam_sim.cameras import wall_height_mm
from multicam_sim.config import SceneConfig


@dataclass(frozen=True)
class TissueFrame:
    """The scene at one frame (mm)."""

    index: int
    time_s: float
    points_mm: np.ndarray  # (rows, cols, 3)
    normals: np.ndarray  # (rows, cols, 3) unit, upward
    tool_tip_mm: np.ndarray  # (3,)
    tool_pivot_mm: np.ndarray  # (3,)
    indentation_mm: float  # tool penetration into the tissue (0 when hovering)


def _gaussian(x: np.ndarray, y: np.ndarray, cx: float, cy: float, sigma: float) -> np.ndarray:
    return np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2.0 * sigma**2))


@njit(cache=True)
def _height(
    organ, breathing_weight, heartbeat_weight, breathing, heartbeat, r, c
):  # pragma: no cover
    """The tissue height without the tool's dimple at grid point (r, c)."""
    return organ[r, c] + breathing * breathing_weight[r, c] + heartbeat * heartbeat_weight[r, c]


@njit(cache=True)
def _height_kernel(
    organ, breathing_weight, heartbeat_weight, breathing, heartbeat
):  # pragma: no cover - compiled
    rows, cols = organ.shape
    out = np.empty((rows, cols))
    for r in range(rows):
        for c in range(cols):
            out[r, c] = _height(
                organ, breathing_weight, heartbeat_weight, breathing, heartbeat, r, c
            )
    return out


@njit(cache=True)
def _normal_into(normals, r, c, grad_x, grad_y):  # pragma: no cover - compiled
    inverse_norm = 1.0 / np.sqrt(grad_x * grad_x + grad_y * grad_y + 1.0)
    normals[r, c, 0] = -grad_x * inverse_norm
    normals[r, c, 1] = -grad_y * inverse_norm
    normals[r, c, 2] = inverse_norm


@njit(cache=True, error_model="numpy")
def _row_normals(height, across, down, gx, gy, nx, ny, nz):  # pragma: no cover - compiled
    """_normal_into for the inner columns of one row from its neighbour rows' heights
    (height[0], height[2]); branch-free so that it vectorises (across, down > 0 here)."""
    for c in range(1, height.shape[1] - 1):
        gx[c] = (height[1, c + 1] - height[1, c - 1]) / across
        gy[c] = (height[2, c] - height[0, c]) / down
    for c in range(1, height.shape[1] - 1):
        inverse_norm = 1.0 / np.sqrt(gx[c] * gx[c] + gy[c] * gy[c] + 1.0)
        nx[c] = -gx[c] * inverse_norm
        ny[c] = -gy[c] * inverse_norm
        nz[c] = inverse_norm


@njit(cache=True)
def _surface_kernel(
    organ,
    breathing_weight,
    heartbeat_weight,
    breathing,
    heartbeat,
    indentation,
    dimple_x,
    dimple_y,
    pitch,
    x_cols,
    y_rows,
):  # pragma: no cover - compiled
    """Tissue points (x, y, height minus the tool's Gaussian dimple) and unit upward normals
    from central differences (one-sided at the edges, as numpy.gradient)."""
    rows, cols = organ.shape
    # One block for both: freeing 2 x 460 kB at once made glibc return it to the OS (and
    # page-fault it in again) every frame; one 920 kB block raises its trim threshold.
    block = np.empty((2, rows, cols, 3))
    points, normals = block[0], block[1]
    for r in range(rows):
        for c in range(cols):
            surface = _height(organ, breathing_weight, heartbeat_weight, breathing, heartbeat, r, c)
            points[r, c, 0] = x_cols[c]
            points[r, c, 1] = y_rows[r]
            points[r, c, 2] = surface - indentation * dimple_y[r] * dimple_x[c]
    across = 2 * pitch  # (c1 - c0) * pitch inside the grid
    height = np.empty((3, cols))  # rows r - 1, r, r + 1 (one-sided at the edges)
    gx, gy = np.empty(cols), np.empty(cols)
    nx, ny, nz = np.empty(cols), np.empty(cols), np.empty(cols)
    for r in range(rows):
        r0, r1 = max(r - 1, 0), min(r + 1, rows - 1)
        down = (r1 - r0) * pitch
        for c in (0, cols - 1):  # the edge columns, one-sided
            c0, c1 = max(c - 1, 0), min(c + 1, cols - 1)
            grad_x = (points[r, c1, 2] - points[r, c0, 2]) / ((c1 - c0) * pitch)
            grad_y = (points[r1, c, 2] - points[r0, c, 2]) / down
            _normal_into(normals, r, c, grad_x, grad_y)
        if cols < 3:
            continue
        for c in range(cols):
            height[0, c], height[1, c] = points[r0, c, 2], points[r, c, 2]
            height[2, c] = points[r1, c, 2]
        _row_normals(height, across, down, gx, gy, nx, ny, nz)
        for c in range(1, cols - 1):
            normals[r, c, 0], normals[r, c, 1], normals[r, c, 2] = nx[c], ny[c], nz[c]
    return points, normals


def _gaussian_1d(values: np.ndarray, centre: float, sigma: float) -> np.ndarray:
    return np.exp(-((values - centre) ** 2) / (2.0 * sigma**2))


def _smooth_pulse(phase: np.ndarray) -> np.ndarray:
    """Raised cosine on phase in [-1, 1] (0 outside): a palpation press profile."""
    inside = np.abs(phase) < 1.0
    return np.where(inside, 0.5 * (1.0 + np.cos(np.pi * np.clip(phase, -1.0, 1.0))), 0.0)


class Scene:
    """Seeded scene generator; ``frame(t)`` gives tissue, normals and tool at frame t."""

    def __init__(self, config: SceneConfig, seed: int) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.config = config
        self.seed = int(seed)
        rng = np.random.default_rng(self.seed)
        c = config
        cols = (np.arange(c.grid_cols) - (c.grid_cols - 1) / 2.0) * c.pitch_mm
        rows = (np.arange(c.grid_rows) - (c.grid_rows - 1) / 2.0) * c.pitch_mm
        self.x_mm, self.y_mm = np.meshgrid(cols, rows)  # (rows, cols)
        self._x_cols, self._y_rows = self.x_mm[0].copy(), self.y_mm[:, 0].copy()
        half_x, half_y = cols[-1], rows[-1]

        # Organ shape: 2-3 smooth bumps.
        n_bumps = int(rng.integers(c.organ_bumps[0], c.organ_bumps[1] + 1))
        organ = np.zeros_like(self.x_mm)
        for _ in range(n_bumps):
            cx = rng.uniform(-0.7 * half_x, 0.7 * half_x)
            cy = rng.uniform(-0.7 * half_y, 0.7 * half_y)
            sigma = rng.uniform(*c.organ_bump_sigma_mm)
            height = rng.uniform(*c.organ_bump_height_mm)
            organ += height * _gaussian(self.x_mm, self.y_mm, cx, cy, sigma)
        self.organ_mm = organ
        # Breathing weight: a smooth field in [0.5, 1] peaking somewhere on the patch.
        bx, by = rng.uniform(-half_x, half_x), rng.uniform(-half_y, half_y)
        self.breathing_weight = 0.5 + 0.5 * _gaussian(self.x_mm, self.y_mm, bx, by, 40.0)
        # Heartbeat region.
        hx, hy = rng.uniform(-0.6 * half_x, 0.6 * half_x), rng.uniform(-0.6 * half_y, 0.6 * half_y)
        self.heartbeat_weight = _gaussian(self.x_mm, self.y_mm, hx, hy, c.heartbeat_sigma_mm)
        self.heartbeat_phase = rng.uniform(0.0, 2.0 * np.pi)

        # Tool tip path: ascending trend along x, smooth wander in y, hover and palpation.
        frames = c.frames
        t = np.arange(frames) / c.fps
        progress = np.arange(frames) / max(frames - 1, 1)
        x0, x1 = c.tool_x_travel_mm
        wander = rng.uniform(0.05, 0.12, size=2), rng.uniform(0, 2 * np.pi, size=2)
        y_freqs, y_phases = rng.uniform(0.03, 0.09, size=2), rng.uniform(0, 2 * np.pi, size=2)
        self.tip_x_mm = (
            x0 + (x1 - x0) * progress + 4.0 * np.sin(2 * np.pi * wander[0][0] * t + wander[1][0])
        )
        self.tip_y_mm = c.tool_y_wander_mm * (
            0.6 * np.sin(2 * np.pi * y_freqs[0] * t + y_phases[0])
            + 0.4 * np.sin(2 * np.pi * y_freqs[1] * t + y_phases[1])
        )
        hover_low, hover_high = c.tool_hover_mm
        hover_mid, hover_amp = (hover_low + hover_high) / 2, (hover_high - hover_low) / 2
        self.hover_mm = hover_mid + hover_amp * np.sin(2 * np.pi * wander[0][1] * t + wander[1][1])
        # Palpations: every few seconds, a smooth press that goes past the surface.
        press = np.zeros(frames)
        start = rng.uniform(0.5, c.tool_palpation_period_s[1])
        centre = start
        half_width = c.tool_palpation_duration_s / 2
        self._palpations: list[tuple[float, float]] = []  # (centre s, press amplitude mm)
        while centre < t[-1] + half_width:
            depth = rng.uniform(*c.tool_indent_depth_mm)
            centre_frame = min(int(round(centre * c.fps)), frames - 1)
            amplitude = self.hover_mm[centre_frame] + depth
            press += amplitude * _smooth_pulse((t - centre) / half_width)
            self._palpations.append((centre, amplitude))
            centre += rng.uniform(*c.tool_palpation_period_s)
        self.press_mm = press
        self.tip_x_mm = np.clip(self.tip_x_mm, -half_x, half_x)
        self.tip_y_mm = np.clip(self.tip_y_mm, -half_y, half_y)
        px, py = c.tool_pivot_mm
        self._pivot_xy = (px, py)
        # What the continuation past the sequence needs (``_tool_after_sequence``).
        self._rng, self._next_palpation_s = rng, centre
        self._half_extent = (half_x, half_y)
        self._x_wander = (wander[0][0], wander[1][0])
        self._hover_wave = (hover_mid, hover_amp, wander[0][1], wander[1][1])
        self._y_waves = (y_freqs, y_phases)

    # ------------------------------------------------------------------------------------
    def _surface_terms(self, time_s: float) -> tuple[float, float]:
        """The breathing and heartbeat amplitudes (mm) at time_s."""
        c = self.config
        breathing = c.breathing_amplitude_mm * np.sin(2 * np.pi * c.breathing_hz * time_s)
        heartbeat = c.heartbeat_amplitude_mm * np.sin(
            2 * np.pi * c.heartbeat_hz * time_s + self.heartbeat_phase
        )
        return breathing, heartbeat

    def _surface_mm(self, time_s: float) -> np.ndarray:
        """Tissue height without the tool's dimple."""
        return _height_kernel(
            self.organ_mm,
            self.breathing_weight,
            self.heartbeat_weight,
            *self._surface_terms(time_s),
        )

    def _tool_path(self, index: int) -> tuple[float, float, float, float]:
        """Tool tip x, y, hover height and palpation press (mm) at frame ``index``."""
        if index < self.config.frames:
            return (
                self.tip_x_mm[index],
                self.tip_y_mm[index],
                self.hover_mm[index],
                self.press_mm[index],
            )
        return self._tool_after_sequence(index)

    def _tool_after_sequence(self, index: int) -> tuple[float, float, float, float]:
        """The tool path past the sequence: the same formulas as a function of time, the x
        trend mirrored every ``frames - 1`` frames, palpations drawn on as time reaches them."""
        c = self.config
        time_s = index / c.fps
        span = max(c.frames - 1, 1)
        phase = index % (2 * span)
        progress = (phase if phase <= span else 2 * span - phase) / span
        x0, x1 = c.tool_x_travel_mm
        frequency, offset = self._x_wander
        tip_x = x0 + (x1 - x0) * progress + 4.0 * np.sin(2 * np.pi * frequency * time_s + offset)
        (f0, f1), (p0, p1) = self._y_waves
        tip_y = c.tool_y_wander_mm * (
            0.6 * np.sin(2 * np.pi * f0 * time_s + p0) + 0.4 * np.sin(2 * np.pi * f1 * time_s + p1)
        )
        half_x, half_y = self._half_extent
        half_width = c.tool_palpation_duration_s / 2
        while self._next_palpation_s < time_s + half_width:
            centre = self._next_palpation_s
            depth = self._rng.uniform(*c.tool_indent_depth_mm)
            self._palpations.append((centre, self._hover_at(round(centre * c.fps)) + depth))
            self._next_palpation_s = centre + self._rng.uniform(*c.tool_palpation_period_s)
        # The presses under way at time_s (centres are increasing; ~60 bytes a palpation).
        first = bisect.bisect_right(self._palpations, (time_s - half_width, np.inf))
        press = sum(
            amplitude * float(_smooth_pulse(np.array((time_s - centre) / half_width)))
            for centre, amplitude in self._palpations[first:]
            if abs(time_s - centre) < half_width
        )
        return (
            float(np.clip(tip_x, -half_x, half_x)),
            float(np.clip(tip_y, -half_y, half_y)),
            self._hover_at(index),
            float(press),
        )

    def _hover_at(self, index: int) -> float:
        middle, amplitude, frequency, offset = self._hover_wave
        time_s = index / self.config.fps
        return float(middle + amplitude * np.sin(2 * np.pi * frequency * time_s + offset))

    def frame(self, index: int) -> TissueFrame:
        """The tissue surface, its normals and the tool at frame ``index`` (any index >= 0;
        past ``config.frames`` the scene goes on, see the module docstring)."""
        c = self.config
        if index < 0:
            raise IndexError(f"frame {index} is before the sequence's start")
        time_s = index / c.fps
        terms = self._surface_terms(time_s)
        tip_x, tip_y, hover, press = self._tool_path(index)
        # Surface height under the tip (bilinear in the grid cell around it).
        r0, c0, fr, fc = self._cell(tip_x, tip_y)
        cell = (slice(r0, r0 + 2), slice(c0, c0 + 2))
        corners = _height_kernel(
            self.organ_mm[cell], self.breathing_weight[cell], self.heartbeat_weight[cell], *terms
        )
        top = corners[0, 0] * (1 - fc) + corners[0, 1] * fc
        bottom = corners[1, 0] * (1 - fc) + corners[1, 1] * fc
        under_tip = float(top * (1 - fr) + bottom * fr)
        clearance = hover - press
        indentation = max(0.0, -clearance)
        dimple_x = _gaussian_1d(self._x_cols, tip_x, c.tool_indent_sigma_mm)
        dimple_y = _gaussian_1d(self._y_rows, tip_y, c.tool_indent_sigma_mm)
        tip = np.array([tip_x, tip_y, under_tip + clearance])
        points, normals = _surface_kernel(
            self.organ_mm,
            self.breathing_weight,
            self.heartbeat_weight,
            *terms,
            indentation,
            dimple_x,
            dimple_y,
            c.pitch_mm,
            self._x_cols,
            self._y_rows,
        )
        px, py = self._pivot_xy
        pivot = np.array([px, py, float(wall_height_mm(np.array(px), np.array(py), time_s, c))])
        return TissueFrame(index, time_s, points, normals, tip, pivot, indentation)

    def _cell(self, x_mm: float, y_mm: float) -> tuple[int, int, float, float]:
        """Grid cell (r0, c0) whose corners enclose (x, y), and the fractions into it."""
        c = self.config
        col = (x_mm - self.x_mm[0, 0]) / c.pitch_mm
        row = (y_mm - self.y_mm[0, 0]) / c.pitch_mm
        c0 = min(max(math.floor(col), 0), c.grid_cols - 2)  # as int(np.clip(np.floor(col), ...))
        r0 = min(max(math.floor(row), 0), c.grid_rows - 2)
        return r0, c0, row - r0, col - c0
