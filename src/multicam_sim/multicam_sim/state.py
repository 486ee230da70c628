"""The 2D state s_t in uint8^(120 x 160 x 3) (SPEC 2, paper Fig. 3).

Per tissue point, after the frame's visibility:

- **R** = min(255, view_intensity * n_views): 0, 50, 100, 150.
- **G** (curiosity area) = staleness = 255 (1 - exp(-k / staleness_tau_frames)), k the
  frames since the point was last reconstructable (n_views >= 2); never seen = 255.
- **B** (tool weighting) = 255 exp(-d^2 / (2 tool_weight_sigma_mm^2)), d the 3D distance
  from the point to the tool tip. (The paper's Fig. 3 calls B "camera orientation"; its
  tool-weighted metric uses B as the weight, and so do we.)

Channel values are rounded to the nearest integer.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from multicam_sim.config import SceneConfig

NEVER_SEEN = np.iinfo(np.int32).max


def red_channel(n_views: np.ndarray, config: SceneConfig) -> np.ndarray:
    """R = min(255, kappa_r * n_views) as uint8."""
    return np.minimum(255, config.view_intensity * n_views.astype(np.int32)).astype(np.uint8)


def tool_weight_channel(
    points_mm: np.ndarray, tool_tip_mm: np.ndarray, config: SceneConfig
) -> np.ndarray:
    """B = round(255 exp(-d^2 / (2 sigma_b^2))) as uint8."""
    flat = np.ascontiguousarray(points_mm, dtype=np.float64).reshape(-1, 3)
    tip = np.asarray(tool_tip_mm, dtype=np.float64)
    blue = _tool_weight_kernel(flat, tip, 2.0 * config.tool_weight_sigma_mm**2)
    return blue.reshape(points_mm.shape[:-1])


@njit(cache=True)
def _tool_weight_kernel(points, tip, two_sigma_sq):  # pragma: no cover - compiled
    out = np.empty(points.shape[0], dtype=np.uint8)
    for k in range(points.shape[0]):
        dx, dy, dz = points[k, 0] - tip[0], points[k, 1] - tip[1], points[k, 2] - tip[2]
        out[k] = np.uint8(np.rint(255.0 * np.exp(-(dx * dx + dy * dy + dz * dz) / two_sigma_sq)))
    return out


class StalenessTracker:
    """Frames since each point was last reconstructable, and the G channel from it."""

    def __init__(self, shape: tuple[int, int], config: SceneConfig) -> None:
        self.config = config
        self.frames_since = np.full(shape, NEVER_SEEN, dtype=np.int32)
        # G saturates at 255 long before the table ends; index = min(k, len - 1).
        ages = np.arange(int(40 * config.staleness_tau_frames) + 2)
        table = np.rint(255.0 * (1.0 - np.exp(-ages / config.staleness_tau_frames)))
        table[-1] = 255.0
        self._green_table = table.astype(np.uint8)

    def update(self, reconstructable: np.ndarray) -> np.ndarray:
        """Advance one frame and return the G channel (uint8) of this frame."""
        seen = self.frames_since != NEVER_SEEN
        self.frames_since[seen] += 1
        self.frames_since[reconstructable] = 0
        return self.green()

    def green(self) -> np.ndarray:
        ages = np.minimum(self.frames_since, len(self._green_table) - 1)
        return self._green_table[ages]


def compose_state(red: np.ndarray, green: np.ndarray, blue: np.ndarray) -> np.ndarray:
    """Stack R, G, B into the (rows, cols, 3) uint8 state."""
    return np.stack([red, green, blue], axis=-1)
