"""The per-frame core: scene + cameras + visibility + state + reward, one frame at a time.

The in-process env, the episode runner and the graph's sim node all drive this class;
that is why a lockstep graph run equals an in-process run to the last digit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multicam_common.units import MM_PER_M
from multicam_sim.cameras import (
    action_to_delta_mm,
    camera_poses,
    clamp_moves,
    quantise_mm,
    start_positions,
)
from multicam_sim.config import SceneConfig
from multicam_sim.observations import (
    image_observation,
    keypoint_observation,
    motion_observation,
    position_observation,
    scene_observation,
    subgrid_index,
)
from multicam_sim.reward import RewardTerms, history_length, jerk_penalty, reward_from_sums
from multicam_sim.scene import Scene, TissueFrame
from multicam_sim.state import StalenessTracker
from multicam_sim.visibility import visibility_masks


@dataclass(frozen=True)
class Frame:
    """Everything known about one frame. Units: mm, seconds."""

    index: int
    time_s: float
    camera_wall_mm: np.ndarray  # (3, 2)
    camera_position_mm: np.ndarray  # (3, 3)
    camera_axis: np.ndarray  # (3, 3)
    tissue_points_mm: np.ndarray  # (rows, cols, 3)
    tissue_normals: np.ndarray  # (rows, cols, 3)
    visible: np.ndarray  # (3, rows, cols) bool
    n_views: np.ndarray  # (rows, cols) uint8
    state: np.ndarray  # (rows, cols, 3) uint8: R, G, B
    tool_tip_mm: np.ndarray  # (3,)
    tool_pivot_mm: np.ndarray  # (3,)
    reward: RewardTerms
    clamped: np.ndarray  # (3,) bool: this frame's move was clamped
    applied_move_mm: np.ndarray  # (3, 2): the move that led to this frame
    wall_history_mm: np.ndarray  # (7, 3, 2): wall positions of frames t-6..t (start-padded)
    view_counts: np.ndarray  # (4,) int64: points seen by 0, 1, 2, 3 cameras


class Simulation:
    """One surgical sequence, stepped frame by frame.

    Args:
        config: scene, state and reward parameters.
        seed: the sequence (seed 1000 is the test sequence).
        motion_penalty: subtract the jerk penalty gamma from the reward (algorithm A_J).
    """

    def __init__(self, config: SceneConfig, seed: int, motion_penalty: bool = False) -> None:
        self.config = config
        self.seed = int(seed)
        self.motion_penalty = bool(motion_penalty)
        self.scene = Scene(config, seed)
        self._subgrid = subgrid_index(config.grid_rows, config.grid_cols)
        self.frame: Frame | None = None
        self._scene_ahead: TissueFrame | None = None

    def reset(self) -> Frame:
        """Frame 0 with the cameras at the start triangle (at rest before it)."""
        shape = (self.config.grid_rows, self.config.grid_cols)
        self._staleness = StalenessTracker(shape, self.config)
        # Before frame 0 every point counts as stale (nothing has been reconstructed yet).
        self._previous_green = np.full(shape, 255, dtype=np.uint8)
        start = start_positions(self.config)
        self._history = np.repeat(start[None], history_length(self.config), axis=0)
        clamped = np.zeros(3, dtype=bool)
        self.frame = self._compute(0, start, clamped)
        return self.frame

    def step(self, action: np.ndarray) -> Frame:
        """Advance one frame with an action in {-1, 0, +1}^6 (mm steps), clamped jointly."""
        current = self._require_frame()
        move = clamp_moves(
            current.camera_wall_mm, action_to_delta_mm(action, self.config), self.config
        )
        return self._advance(move.positions_mm, move.clamped)

    def step_to(self, positions_mm: np.ndarray, clamped: np.ndarray | None = None) -> Frame:
        """Advance one frame to wall positions decided elsewhere (the magnet drivers)."""
        self._require_frame()
        positions = quantise_mm(np.asarray(positions_mm, dtype=np.float64).reshape(3, 2))
        if not np.all(np.isfinite(positions)):
            raise ValueError(f"camera positions must be finite, got {positions.tolist()}")
        flags = np.zeros(3, dtype=bool) if clamped is None else np.asarray(clamped, dtype=bool)
        return self._advance(positions, flags)

    def warm_up(self) -> Frame:
        """Compute frame 0 and one step, then start afresh: the kernels load (numba cache)
        and every first-call cost is paid now (a cold first step took 7 ms, a warm one 1).
        Returns frame 0, as :meth:`reset` does; the results are unchanged."""
        frame = self.reset()
        self.step_to(frame.camera_wall_mm)
        return self.reset()

    def prefetch(self) -> None:
        """Compute the next frame's scene now (it does not depend on the cameras), so that
        :meth:`step_to` has less to do once the drivers answer (the lockstep sim node calls
        this while the policy and the drivers work). Results are unchanged."""
        current = self._require_frame()
        if self._scene_ahead is None or self._scene_ahead.index != current.index + 1:
            self._scene_ahead = self.scene.frame(current.index + 1)

    # ------------------------------------------------------------------------------------
    def observation(self, kind: str, frame: Frame | None = None) -> np.ndarray | dict:
        """The observation of ``kind`` (see multicam_sim.observations) for a frame."""
        frame = frame or self._require_frame()
        if kind == "keypoints":
            rows, cols = self._subgrid
            return keypoint_observation(
                frame.camera_position_mm / MM_PER_M,
                frame.tool_tip_mm / MM_PER_M,
                frame.tool_pivot_mm / MM_PER_M,
                (frame.tissue_points_mm[rows, cols] / MM_PER_M).astype(np.float32),
            )
        if kind == "scene":
            return scene_observation(
                frame.index,
                frame.camera_position_mm / MM_PER_M,
                frame.tool_tip_mm / MM_PER_M,
                frame.tool_pivot_mm / MM_PER_M,
                (frame.tissue_points_mm / MM_PER_M).astype(np.float32),
            )
        if kind == "image_motion":
            return {
                "image": image_observation(frame.state, "image_rgb"),
                "motion": motion_observation(frame.wall_history_mm),
                "position": position_observation(frame.wall_history_mm),
            }
        return image_observation(frame.state, kind)

    def _require_frame(self) -> Frame:
        if self.frame is None:
            raise RuntimeError("call reset() before stepping the simulation")
        return self.frame

    def _advance(self, positions: np.ndarray, clamped: np.ndarray) -> Frame:
        current = self._require_frame()
        self._previous_green = current.state[..., 1]
        self.frame = self._compute(current.index + 1, positions, clamped)
        return self.frame

    def _compute(self, index: int, wall_mm: np.ndarray, clamped: np.ndarray) -> Frame:
        config = self.config
        ahead, self._scene_ahead = self._scene_ahead, None
        tissue = ahead if ahead is not None and ahead.index == index else self.scene.frame(index)
        previous_wall = self._history[-1]
        self._history = np.concatenate([self._history[1:], wall_mm[None]], axis=0)
        positions, axes = camera_poses(wall_mm, tissue.time_s, config)
        visible = visibility_masks(
            tissue.points_mm,
            tissue.normals,
            positions,
            axes,
            tissue.tool_pivot_mm,
            tissue.tool_tip_mm,
            config,
            regular_grid=True,
        )
        image = self._staleness.advance(
            visible, tissue.points_mm, tissue.tool_tip_mm, self._previous_green
        )
        penalty = jerk_penalty(self._history, config)
        reward = reward_from_sums(image.reward_sums, penalty, self.motion_penalty, config)
        return Frame(
            index=index,
            time_s=tissue.time_s,
            camera_wall_mm=wall_mm,
            camera_position_mm=positions,
            camera_axis=axes,
            tissue_points_mm=tissue.points_mm,
            tissue_normals=tissue.normals,
            visible=visible,
            n_views=image.n_views,
            state=image.state,
            tool_tip_mm=tissue.tool_tip_mm,
            tool_pivot_mm=tissue.tool_pivot_mm,
            reward=reward,
            clamped=clamped,
            applied_move_mm=np.round(wall_mm - previous_wall, 6),
            wall_history_mm=self._history.copy(),
            view_counts=image.view_counts,
        )
