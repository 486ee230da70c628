"""``planner``: a model-based camera planner, the yardstick for the learned algorithms.

It plans only from what the graph publishes (docs/spec.md section 4): the tissue cloud
(``tissue/points``: x, y, z), the tool pose (``tool/pose``) and the camera poses
(``cameras/poses``). It never reads the scene generator. From the cloud it rebuilds the
surface normals (central differences, as the scene does) and asks the scene's own
visibility model (:func:`multicam_sim.visibility.visibility_masks`) what a camera would
see from a candidate wall position.

**Plan.** On every decision frame (every ``decision_interval`` frames) the planner scores
target arrangements within ``reach_mm`` of the present one (offsets on a lattice of
``offset_step_mm``, per camera) by coordinate ascent over the cameras. The score of an
arrangement is the predicted

    fraction of points seen by >= 1 camera + reconstruct_weight x fraction seen by >= 2

on a thinned grid (every ``grid_stride``-th point), averaged over the present cloud and
``memory - 1`` remembered ones taken ``memory_every_frames`` apart (so that a target is
good over the breathing cycle, not only at one phase of it). The best target is taken
only if its score beats holding by ``min_gain``; otherwise the cameras hold. This
hysteresis is what makes the cameras settle: once no move within reach is worth
``min_gain``, they stay. By default the plan is made afresh on every decision frame
(``replan_while_moving``), so it is a function of the present state alone; with
``replan_while_moving=0`` the cameras first walk to their target and hold for
``dwell_frames`` before the next plan.

**Move.** Each camera walks to its target with the discrete steps every algorithm has
(+-1 ``max_step_mm`` per axis and frame): both axes at once, then the longer one alone.
With offsets on a multiple of ``decision_interval`` mm, every leg lasts a whole number of
decision intervals, so the same motion is open to a learner that acts every
``decision_interval`` frames. The joint clamp of the scene and the drivers applies as to
every algorithm; a camera that makes no progress for ``stuck_frames`` gives up its
target.

**Settings** :class:`PlannerConfig`; ``reconstruct_weight`` trades visibility for
reconstructability (docs/results.md shows the trade-off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from multicam_common.units import MM_PER_M, quantise_mm
from multicam_policy.planner_config import PlannerConfig, PlannerConfigError, parse_settings
from multicam_sim.cameras import N_CAMERAS, camera_poses, wall_breathing_mm
from multicam_sim.config import SceneConfig
from multicam_sim.visibility import camera_bases, visibility_masks


def normals_from_grid(points_mm: np.ndarray, stride: int = 1) -> np.ndarray:
    """Unit upward normals of a regular height grid from central differences (one-sided
    at the edges), as the scene computes them, at every ``stride``-th point along each
    axis: (ceil(rows / stride), ceil(cols / stride), 3)."""
    z = points_mm[..., 2]
    rows, cols = z.shape
    r = np.arange(0, rows, stride)
    c = np.arange(0, cols, stride)
    r0, r1 = np.maximum(r - 1, 0), np.minimum(r + 1, rows - 1)
    c0, c1 = np.maximum(c - 1, 0), np.minimum(c + 1, cols - 1)
    pitch_x = float(points_mm[0, 1, 0] - points_mm[0, 0, 0])
    pitch_y = float(points_mm[1, 0, 1] - points_mm[0, 0, 1])
    gradient_x = (z[np.ix_(r, c1)] - z[np.ix_(r, c0)]) / ((c1 - c0) * pitch_x)[None, :]
    gradient_y = (z[np.ix_(r1, c)] - z[np.ix_(r0, c)]) / ((r1 - r0) * pitch_y)[:, None]
    normals = np.stack([-gradient_x, -gradient_y, np.ones_like(gradient_x)], axis=-1)
    return normals / np.linalg.norm(normals, axis=-1, keepdims=True)


@dataclass
class _Snapshot:
    """One thinned cloud the planner scores against, with the tool and time it came with."""

    frame: int
    time_s: float
    points_mm: np.ndarray
    normals: np.ndarray
    tool_pivot_mm: np.ndarray
    tool_tip_mm: np.ndarray
    masks: dict[tuple[float, float], np.ndarray] = field(default_factory=dict)


class ScenePlanner:
    """The model-based planner as a policy: ``reset()``, then ``act(observation)`` per frame.

    Args:
        seed: unused (the planner is deterministic); kept for the policy interface.
        config: the scene config (wall, workspace, separation, visibility model).
        settings: :class:`PlannerConfig` (default settings if None).
    """

    algorithm = "planner"
    observation_kind = "scene"

    def __init__(
        self,
        seed: int = 0,
        config: SceneConfig | None = None,
        settings: PlannerConfig | None = None,
    ) -> None:
        self.seed = int(seed)
        self.config = config or SceneConfig()
        self.settings = settings or PlannerConfig()
        step = self.settings.offset_step_mm
        count = int(math.floor(self.settings.reach_mm / step + 1e-9))
        lattice = np.arange(-count, count + 1) * step
        grid_x, grid_y = np.meshgrid(lattice, lattice, indexing="ij")
        self._offsets = np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)
        self._hold = int(np.flatnonzero((self._offsets == 0).all(axis=1))[0])
        # Shorter offsets win ties: the planner moves no further than it must.
        self._tie_break = 1e-9 * np.linalg.norm(self._offsets, axis=1)
        self.reset()

    def reset(self) -> None:
        """Start an episode: no target, no memory."""
        self._target: np.ndarray | None = None
        self._memory: list[_Snapshot] = []
        self._frames_at_rest = 0
        self._frames_without_progress = 0
        self._action = np.zeros((N_CAMERAS, 2))
        self._last_wall: np.ndarray | None = None
        self._axes: dict[tuple[float, float], tuple[np.ndarray, ...]] = {}
        self.plans = 0
        self.moves = 0

    # ------------------------------------------------------------------------------------
    def act(self, observation: dict[str, Any]) -> np.ndarray:
        """The move for this frame: (6,) int8 in {-1, 0, 1} (dx_1, dy_1, ..., dy_3)."""
        frame = int(observation["frame"])
        wall_mm = quantise_mm(
            np.asarray(observation["cameras_m"], dtype=np.float64)[:, :2] * MM_PER_M
        )
        self._track_progress(wall_mm)
        decision = frame % self.settings.decision_interval == 0
        if decision and self.settings.replan_while_moving:
            plan = True
        else:
            plan = decision and self._target is None
            plan = plan and self._frames_at_rest >= self.settings.dwell_frames
        if plan or (decision and self._due_for_memory(frame)):
            snapshot = self._snapshot(frame, observation)
            if plan:
                self._plan(wall_mm, snapshot)
            if self._due_for_memory(frame):
                self._memory = (self._memory + [snapshot])[-(self.settings.memory - 1) :]
        if self._target is None:
            self._action = np.zeros((N_CAMERAS, 2))
        else:
            remaining = self._target - wall_mm
            steps = np.where(
                np.abs(remaining) >= 0.5 * self.config.max_step_mm, np.sign(remaining), 0.0
            )
            # A new step is chosen on a decision frame; in between an axis only stops.
            self._action = steps if decision else np.where(steps == self._action, steps, 0.0)
        self._last_wall = wall_mm
        return self._action.reshape(-1).astype(np.int8)

    @property
    def target_mm(self) -> np.ndarray | None:
        """(3, 2) the wall positions the cameras are walking to, or None when at rest."""
        return None if self._target is None else self._target.copy()

    # ------------------------------------------------------------------------------------
    def _track_progress(self, wall_mm: np.ndarray) -> None:
        if self._target is None:
            self._frames_at_rest += 1
            return
        if np.all(np.abs(self._target - wall_mm) < 0.5 * self.config.max_step_mm):
            self._target = None
            self._frames_at_rest = 1
            return
        moved = self._last_wall is not None and not np.array_equal(wall_mm, self._last_wall)
        self._frames_without_progress = 0 if moved else self._frames_without_progress + 1
        if self._frames_without_progress >= self.settings.stuck_frames:
            self._target = None  # the clamp keeps refusing: hold where we are
            self._frames_at_rest = 1

    def _snapshot(self, frame: int, observation: dict[str, Any]) -> _Snapshot:
        stride = self.settings.grid_stride
        tissue_mm = np.asarray(observation["tissue_m"], dtype=np.float64) * MM_PER_M
        return _Snapshot(
            frame=frame,
            time_s=frame / self.config.fps,
            points_mm=np.ascontiguousarray(tissue_mm[::stride, ::stride]),
            normals=normals_from_grid(tissue_mm, stride),
            tool_pivot_mm=np.asarray(observation["tool_pivot_m"], dtype=np.float64) * MM_PER_M,
            tool_tip_mm=np.asarray(observation["tool_tip_m"], dtype=np.float64) * MM_PER_M,
        )

    def _due_for_memory(self, frame: int) -> bool:
        """Whether this frame's cloud is to be remembered (one each memory_every_frames)."""
        if self.settings.memory == 1:
            return False
        newest = self._memory[-1].frame if self._memory else None
        return newest is None or frame - newest >= self.settings.memory_every_frames

    def _masks(self, snapshot: _Snapshot, positions_mm: np.ndarray) -> np.ndarray:
        """(n, bytes) visibility bits (:func:`numpy.packbits` of the points) from wall
        positions (n, 2), cached per snapshot."""
        keys = list(map(tuple, positions_mm.tolist()))
        missing = [i for i, key in enumerate(keys) if key not in snapshot.masks]
        if missing:
            walls = positions_mm[missing]
            axes, firsts, seconds = self._geometry([keys[i] for i in missing])
            config = self.config
            lift = float(wall_breathing_mm(snapshot.time_s, config))
            heights = config.wall_height_mm - (walls**2).sum(axis=1) / (2.0 * config.wall_radius_mm)
            cameras = np.column_stack([walls, heights + lift])
            masks = visibility_masks(
                snapshot.points_mm,
                snapshot.normals,
                cameras,
                axes,
                snapshot.tool_pivot_mm,
                snapshot.tool_tip_mm,
                config,
                regular_grid=True,
                bases=(firsts, seconds),
            ).reshape(len(missing), -1)
            for i, mask in zip(missing, np.packbits(masks, axis=1), strict=True):
                snapshot.masks[keys[i]] = mask
        return np.stack([snapshot.masks[key] for key in keys])

    def _geometry(self, keys: list[tuple[float, float]]) -> tuple[np.ndarray, ...]:
        """Optical axes and depth-buffer bases of wall positions, which do not change with
        time (only the wall's height breathes): computed once per position."""
        new = [key for key in keys if key not in self._axes]
        if new:
            _, axes = camera_poses(np.array(new), 0.0, self.config)
            firsts, seconds = camera_bases(axes)
            for key, axis, first, second in zip(new, axes, firsts, seconds, strict=True):
                self._axes[key] = (axis, first, second)
        parts = [self._axes[key] for key in keys]
        return tuple(np.array([part[index] for part in parts]) for index in range(3))

    def _plan(self, wall_mm: np.ndarray, present: _Snapshot) -> None:
        self.plans += 1
        config = self.config
        candidates = quantise_mm(wall_mm[:, None, :] + self._offsets[None])  # (3, K, 2)
        limit = np.array([config.workspace_x_mm, config.workspace_y_mm])
        inside = np.all(np.abs(candidates) <= limit + 1e-9, axis=-1)
        snapshots = self._memory + [present]
        flat = candidates.reshape(-1, 2)
        # Visibility bits, 8 points a byte: the arrangement scores are counts of set bits.
        masks = np.concatenate([self._masks(s, flat) for s in snapshots], axis=1)
        masks = masks.reshape(N_CAMERAS, len(self._offsets), -1)
        weight = self.settings.reconstruct_weight
        points = sum(s.points_mm.shape[0] * s.points_mm.shape[1] for s in snapshots)

        def score(first: np.ndarray, second: np.ndarray, third: np.ndarray) -> np.ndarray:
            seen = np.bitwise_count(first | second | third).sum(axis=-1, dtype=np.int64)
            twice = (first & second) | (third & (first | second))
            return (seen + weight * np.bitwise_count(twice).sum(axis=-1, dtype=np.int64)) / points

        choice = [self._hold] * N_CAMERAS
        separation_sq = (config.min_separation_mm + self.settings.separation_margin_mm) ** 2
        for _ in range(self.settings.rounds):
            for i in range(N_CAMERAS):
                others = [j for j in range(N_CAMERAS) if j != i]
                values = (
                    score(
                        masks[i],
                        masks[others[0], choice[others[0]]],
                        masks[others[1], choice[others[1]]],
                    )
                    - self._tie_break
                )
                allowed = inside[i].copy()
                for j in others:
                    for fixed in (candidates[j, choice[j]], wall_mm[j]):
                        allowed &= ((candidates[i] - fixed) ** 2).sum(axis=-1) >= separation_sq
                allowed[self._hold] = True
                values[~allowed] = -np.inf
                choice[i] = int(np.argmax(values))
        holding = float(score(masks[0, self._hold], masks[1, self._hold], masks[2, self._hold]))
        planned = float(score(masks[0, choice[0]], masks[1, choice[1]], masks[2, choice[2]]))
        if planned - holding > self.settings.min_gain and choice != [self._hold] * N_CAMERAS:
            self._target = np.stack([candidates[i, choice[i]] for i in range(N_CAMERAS)])
            self._frames_without_progress = 0
            self.moves += 1
        elif self.settings.replan_while_moving:
            self._target = None  # nothing is worth a move from here: hold


def load_planner(
    seed: int, config: SceneConfig | None = None, settings: dict[str, Any] | None = None
) -> ScenePlanner:
    """Factory for the registry: the planner with ``settings`` over the defaults."""
    return ScenePlanner(seed, config, PlannerConfig().with_overrides(settings or {}))


__all__ = [
    "parse_settings",
    "PlannerConfig",
    "PlannerConfigError",
    "ScenePlanner",
    "load_planner",
    "normals_from_grid",
]
