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

from dataclasses import dataclass
from functools import lru_cache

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
def _tool_weight(dx, dy, dz, two_sigma_sq):  # pragma: no cover - compiled
    return np.uint8(np.rint(255.0 * np.exp(-(dx * dx + dy * dy + dz * dz) / two_sigma_sq)))


# B is 0 from x = d^2 / (2 sigma_b^2) = 7 on (255 exp(-7) < 0.24); below, a table of
# _WEIGHT_CELLS cells in x holds B where it is one integer over the whole cell (checked
# with exp itself, with a margin), and -1 where a rounding edge falls in it.
_FAR = 7.0
_WEIGHT_CELLS = 16384


@njit(cache=True)
def _weight_table():  # pragma: no cover - compiled
    table = np.empty(_WEIGHT_CELLS, dtype=np.int16)
    scale = _WEIGHT_CELLS / _FAR
    for i in range(_WEIGHT_CELLS):
        low, high = max((i - 0.01) / scale, 0.0), (i + 1.01) / scale
        # 255 exp(-x) over the cell lies between these (exp is monotonic to within an ulp),
        # and rint is monotonic: one integer at both ends is the integer of the whole cell.
        largest = np.rint(255.0 * np.exp(-low) * (1.0 + 1e-9))
        smallest = np.rint(255.0 * np.exp(-high) * (1.0 - 1e-9))
        table[i] = np.int16(largest) if largest == smallest else -1
    return table


@lru_cache(maxsize=1)
def weight_table() -> np.ndarray:
    """The tool-weight table of _state_kernel (built once per process, ~1 ms)."""
    return _weight_table()


@njit(cache=True)
def _tool_weight_kernel(points, tip, two_sigma_sq):  # pragma: no cover - compiled
    out = np.empty(points.shape[0], dtype=np.uint8)
    for k in range(points.shape[0]):
        dx, dy, dz = points[k, 0] - tip[0], points[k, 1] - tip[1], points[k, 2] - tip[2]
        out[k] = _tool_weight(dx, dy, dz, two_sigma_sq)
    return out


@njit(cache=True)
def _next_age(age, reconstructable):  # pragma: no cover - compiled
    """Frames since last reconstructable, one frame on (never-seen stays never-seen)."""
    if reconstructable:
        return 0
    return age + 1 if age != NEVER_SEEN else age


@njit(cache=True)
def _state_kernel(
    visible,
    points,
    tip,
    two_sigma_sq,
    view_intensity,
    frames_since,
    green_table,
    previous_green,
    weight_table,
):  # pragma: no cover - compiled
    """One pass over the grid: n_views, staleness ages (in place), the R, G, B state and the
    integer sums of the reward (SPEC 3) and of the view counts.

    sums = [F_S(min(R, 2 kr)), F_S(F_T(R, kr)), F_S(alpha), F_S(B alpha), #0, #1, #2, #3 views]
    with alpha = G_{t-1} F_T(R, 2 kr). All are integers, so their order of summation does not
    change them.
    """
    n_cameras, rows, cols = visible.shape
    n_views = np.empty((rows, cols), dtype=np.uint8)
    state = np.empty((rows, cols, 3), dtype=np.uint8)
    counts = np.zeros(4, dtype=np.int64)
    last_age = green_table.shape[0] - 1
    # exp(-x) for x >= 7 gives 255 exp(-x) < 0.24, i.e. B = 0: no need to evaluate it.
    far_sq = _FAR * two_sigma_sq
    # The cell from a product, not exp's division: the two differ by ~1e-11 cells, well
    # inside the 0.01-cell margin each table entry was checked with.
    scale = _WEIGHT_CELLS / _FAR / two_sigma_sq
    coverage = seen = alpha_sum = tool_sum = 0
    for r in range(rows):
        for c in range(cols):
            views = 0
            for k in range(n_cameras):
                views += visible[k, r, c]
            n_views[r, c] = views
            if views < 4:
                counts[views] += 1
            age = _next_age(frames_since[r, c], views >= 2)
            frames_since[r, c] = age
            red = min(255, view_intensity * views)
            dx, dy = points[r, c, 0] - tip[0], points[r, c, 1] - tip[1]
            dz = points[r, c, 2] - tip[2]
            blue = 0
            dist_sq = dx * dx + dy * dy + dz * dz
            if dist_sq < far_sq:
                # exp's argument is -(dist_sq) / two_sigma_sq: its cell in the table
                blue = weight_table[min(int(dist_sq * scale), _WEIGHT_CELLS - 1)]
                if blue < 0:
                    blue = _tool_weight(dx, dy, dz, two_sigma_sq)
            state[r, c, 0] = red
            state[r, c, 1] = green_table[min(age, last_age)]
            state[r, c, 2] = blue
            coverage += min(red, 2 * view_intensity)
            if red >= view_intensity:
                seen += 1
            if red >= 2 * view_intensity:
                alpha = np.int64(previous_green[r, c])
                alpha_sum += alpha
                tool_sum += np.int64(blue) * alpha
    sums = np.empty(8, dtype=np.int64)
    sums[0], sums[1], sums[2], sums[3] = coverage, seen, alpha_sum, tool_sum
    sums[4:] = counts
    return n_views, state, sums


@dataclass(frozen=True)
class FrameState:
    """A frame's n_views (rows, cols) uint8, state (rows, cols, 3) uint8 and its sums."""

    n_views: np.ndarray
    state: np.ndarray
    sums: np.ndarray  # see _state_kernel

    @property
    def view_counts(self) -> np.ndarray:
        """(4,) int64: points seen by 0, 1, 2, 3 cameras."""
        return self.sums[4:8].copy()

    @property
    def reward_sums(self) -> tuple[int, int, int, int]:
        """F_S(min(R, 2 kr)), beta, F_S(alpha), F_S(B alpha) (see reward.reward_from_sums)."""
        return tuple(int(v) for v in self.sums[:4])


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

    def advance(
        self,
        visible: np.ndarray,
        points_mm: np.ndarray,
        tool_tip_mm: np.ndarray,
        previous_green: np.ndarray,
    ) -> FrameState:
        """One frame from the cameras' visibility masks (n_cameras, rows, cols): the ages
        advance as :meth:`update` does, and the frame's n_views, R, G, B state and reward sums
        come out of one pass (equal to red_channel, green, tool_weight_channel, compose_state
        and reward.extrinsic_reward's sums)."""
        config = self.config
        n_views, state, sums = _state_kernel(
            np.ascontiguousarray(visible, dtype=np.bool_),
            np.ascontiguousarray(points_mm, dtype=np.float64),
            np.ascontiguousarray(tool_tip_mm, dtype=np.float64),
            2.0 * config.tool_weight_sigma_mm**2,
            int(config.view_intensity),
            self.frames_since,
            self._green_table,
            previous_green,
            weight_table(),
        )
        return FrameState(n_views, state, sums)

    def green(self) -> np.ndarray:
        ages = np.minimum(self.frames_since, len(self._green_table) - 1)
        return self._green_table[ages]


def compose_state(red: np.ndarray, green: np.ndarray, blue: np.ndarray) -> np.ndarray:
    """Stack R, G, B into the (rows, cols, 3) uint8 state."""
    return np.stack([red, green, blue], axis=-1)
