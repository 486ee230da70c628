"""The extrinsic reward r_e (SPEC 3, paper equation (1)).

With F_S the grand sum and F_T(X, k) = [X >= k]:

    alpha = G_{t-1} * F_T(R, 2 kappa_r)       stale points that are now reconstructable
    beta  = F_S(F_T(R, kappa_r))               visible points (terms 2, 3 are 0 if beta = 0)
    r_e   = k1 F_S(min(R, 2 kappa_r)) / (2 kappa_p kappa_r)
          + k2 F_S(alpha) / (255 beta)
          + k3 F_S(B * alpha) / (255^2 beta)
          - gamma
    gamma = (1 / (3 kappa_m)) sum_i || jbar_i(t) ||     (A_J only)

jbar_i(t) is camera i's jerk — the third backward difference of its wall coordinate in
mm/frame^3 — averaged over the last ``jerk_smoothing_frames`` frames. The paper prints
gamma as sqrt(x''' + y''') added with a plus sign; we read it as the norm of the jerk
vector, subtracted as a penalty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from multicam_common.names import REWARD_TERMS
from multicam_sim.config import SceneConfig


@dataclass(frozen=True)
class RewardTerms:
    """The terms of r_e; ``total`` subtracts jerk_penalty only when it is applied."""

    coverage: float
    staleness: float
    tool: float
    jerk_penalty: float
    total: float

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in REWARD_TERMS])


def history_length(config: SceneConfig) -> int:
    """Wall positions gamma needs: smoothing window + 3 for the third difference."""
    return config.jerk_smoothing_frames + 3


def jerk_penalty(wall_history_mm: np.ndarray, config: SceneConfig) -> float:
    """gamma from the last ``history_length`` wall positions, shape (L, n_cameras, 2)."""
    history = np.asarray(wall_history_mm, dtype=np.float64)
    needed = history_length(config)
    if history.shape[0] < needed:
        raise ValueError(f"jerk penalty needs {needed} positions, got {history.shape[0]}")
    recent = history[-needed:].tolist()
    # Plain floats in numpy's order of operations (the mean along the window adds one
    # frame after the other, the norm and the sum go in order): cheaper than numpy's calls.
    window, total = needed - 3, 0.0
    for i in range(history.shape[1]):
        squares = 0.0
        for axis in range(2):
            smoothed = 0.0
            for k in range(window):
                jerk = (
                    recent[k + 3][i][axis]
                    - 3 * recent[k + 2][i][axis]
                    + 3 * recent[k + 1][i][axis]
                    - recent[k][i][axis]
                )
                smoothed = jerk if k == 0 else smoothed + jerk
            smoothed = smoothed / window
            squares = smoothed * smoothed if axis == 0 else squares + smoothed * smoothed
        total += math.sqrt(squares)
    return float(total / (3.0 * config.motion_penalty_scale))


def extrinsic_reward(
    state: np.ndarray,
    previous_green: np.ndarray,
    penalty: float,
    apply_penalty: bool,
    config: SceneConfig,
) -> RewardTerms:
    """r_e of a frame from its state, the previous frame's G channel and gamma."""
    red = state[..., 0].astype(np.int64)
    blue = state[..., 2].astype(np.int64)
    kappa_r = config.view_intensity
    alpha = previous_green.astype(np.int64) * (red >= 2 * kappa_r)
    sums = (
        int(np.minimum(red, 2 * kappa_r).sum()),
        int(np.count_nonzero(red >= kappa_r)),
        int(alpha.sum()),
        int((blue * alpha).sum()),
    )
    return reward_from_sums(sums, penalty, apply_penalty, config)


def reward_from_sums(
    sums: tuple[int, int, int, int], penalty: float, apply_penalty: bool, config: SceneConfig
) -> RewardTerms:
    """r_e from the integer grand sums (F_S(min(R, 2 kr)), beta, F_S(alpha), F_S(B alpha)).

    The sums are exact integers, so r_e does not depend on how (or in which order) they
    were summed: state.StalenessTracker.advance sums them in its one pass over the grid.
    """
    coverage_sum, beta, alpha_sum, tool_sum = (float(v) for v in sums)
    kappa_r = config.view_intensity
    k1, k2, k3 = config.reward_weights
    coverage = k1 * coverage_sum / (2.0 * config.n_points * kappa_r)
    if beta > 0:
        staleness = k2 * alpha_sum / (255.0 * beta)
        tool = k3 * tool_sum / (255.0**2 * beta)
    else:
        staleness = tool = 0.0
    total = coverage + staleness + tool - (penalty if apply_penalty else 0.0)
    return RewardTerms(float(coverage), float(staleness), float(tool), float(penalty), float(total))
