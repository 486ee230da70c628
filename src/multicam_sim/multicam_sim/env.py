"""Gymnasium environment over :class:`multicam_sim.simulation.Simulation`."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from multicam_common.names import ALGORITHMS, OBSERVATION_KIND
from multicam_common.units import DEFAULT_FPS
from multicam_sim.config import SceneConfig
from multicam_sim.observations import KEYPOINT_SIZE, MOTION_HISTORY
from multicam_sim.simulation import Frame, Simulation


def observation_space(kind: str, config: SceneConfig) -> spaces.Space:
    """The Gymnasium space of an observation kind (see multicam_sim.observations)."""
    image = spaces.Box(0, 255, (config.grid_rows, config.grid_cols, 3), dtype=np.uint8)
    if kind == "keypoints":
        return spaces.Box(-1.0, 1.0, (KEYPOINT_SIZE,), dtype=np.float32)
    if kind == "scene":
        metres = lambda shape, dtype=np.float64: spaces.Box(-1.0, 1.0, shape, dtype=dtype)  # noqa: E731
        return spaces.Dict(
            {
                "frame": spaces.Box(0, np.iinfo(np.int64).max, (), dtype=np.int64),
                "cameras_m": metres((3, 3)),
                "tool_tip_m": metres((3,)),
                "tool_pivot_m": metres((3,)),
                "tissue_m": metres((config.grid_rows, config.grid_cols, 3), np.float32),
            }
        )
    if kind == "image_motion":
        limit = 3.0 * config.max_step_mm
        motion = spaces.Box(-limit, limit, (MOTION_HISTORY, 6), dtype=np.float32)
        limits = np.array([config.workspace_x_mm, config.workspace_y_mm], dtype=np.float32)
        position = spaces.Box(-np.tile(limits, (3, 1)), np.tile(limits, (3, 1)), dtype=np.float32)
        return spaces.Dict({"image": image, "motion": motion, "position": position})
    return image


class MulticamEnv(gym.Env):
    """Three magnetically anchored cameras over a breathing, palpated tissue patch.

    **Action space** ``MultiDiscrete([3] * 6)``: per camera and axis (dx1, dy1, dx2, dy2,
    dx3, dy3) an index 0, 1, 2 meaning a step of -1, 0, +1 ``max_step_mm`` (1 mm) along the
    abdominal wall. A step that would leave the workspace (|x| <= 60, |y| <= 50 mm) is
    clipped; one that would bring two cameras closer than 12 mm is dropped
    (``info["clamped"]`` counts them).

    **Observation** depends on ``algorithm``:

    - ``c1``: the 120 x 160 x 3 uint8 state with only R (views x 50) — G and B are zero;
    - ``c2``: R and G (staleness);
    - ``c3``, ``static``, ``random``: R, G and B (tool weight);
    - ``jerk``: ``{"image": RGB state, "motion": (6, 6) float32, "position": (3, 2)
      float32}``, the last six applied moves in mm, newest last (the jerk penalty depends
      on them), and the cameras' wall coordinates in mm;
    - ``q3d``: (90,) float32 in metres: the 3 camera positions, tool tip, tool pivot and a
      5 x 5 sub-grid of tissue points.
    - ``planner``: the ``scene`` dict of multicam_sim.observations (frame, camera positions,
      tool tip and pivot, the tissue cloud), what the graph publishes of the scene.

    **Reward** the extrinsic reward r_e of docs/spec.md section 3 on the frame reached:
    coverage + staleness + tool terms, minus the jerk penalty gamma for ``jerk`` only.
    (The intrinsic curiosity reward r_i is added by the learner, not the environment.)

    **Start** frame 0 of the sequence ``seed``: cameras on an equilateral triangle of
    radius 15 mm around the patch centre, at rest.

    **Episode end** never ``terminated``; ``truncated`` once the last frame of the
    sequence (``frames``, default 1000) is reached.

    **Arguments** ``algorithm`` (one of static, random, q3d, c1, c2, c3, jerk, planner), ``seed``
    (the sequence; ``reset(seed=s)`` switches to sequence s), ``config``
    (:class:`SceneConfig`), ``frames`` (episode length; default ``config.frames``; a longer
    episode continues the scene).

    **Info** ``frame``, ``M_V``, ``M_R`` (fractions of points seen by >= 1 / >= 2
    cameras), ``n_views_counts`` (points seen by 0, 1, 2, 3 cameras), ``clamped``, and the
    reward terms ``coverage``, ``staleness``, ``tool``, ``jerk_penalty``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_FPS}

    def __init__(
        self,
        algorithm: str = "c3",
        seed: int = 0,
        config: SceneConfig | None = None,
        frames: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        if algorithm not in ALGORITHMS:
            raise ValueError(
                f"unknown algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}"
            )
        self.algorithm = algorithm
        self.config = config or SceneConfig()
        self.frames = self.config.frames if frames is None else int(frames)
        if not 2 <= self.frames:  # past config.frames the scene goes on (scene.py)
            raise ValueError(f"frames must be >= 2, got {frames!r}")
        self.render_mode = render_mode
        self.kind = OBSERVATION_KIND[algorithm]
        self.sequence_seed = int(seed)
        self.action_space = spaces.MultiDiscrete([3] * 6)
        self.observation_space = observation_space(self.kind, self.config)
        self.simulation: Simulation | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.sequence_seed = int(seed)
        self.simulation = Simulation(
            self.config, self.sequence_seed, motion_penalty=self.algorithm == "jerk"
        )
        frame = self.simulation.reset()
        return self.simulation.observation(self.kind, frame), self._info(frame)

    def step(self, action):
        if self.simulation is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action)
        index = action.astype(np.int64)
        # What action_space.contains checks, without its per-call overhead.
        if action.shape != (6,) or not ((index >= 0) & (index <= 2)).all():
            raise ValueError(f"action must be 6 integers in {{0, 1, 2}}, got {action.tolist()}")
        frame = self.simulation.step(index - 1)
        truncated = frame.index >= self.frames - 1
        observation = self.simulation.observation(self.kind, frame)
        return observation, frame.reward.total, False, truncated, self._info(frame)

    def render(self):
        if self.simulation is None or self.simulation.frame is None:
            return None
        return self.simulation.frame.state.copy()

    @property
    def frame(self) -> Frame | None:
        """The current frame of the simulation (None before reset)."""
        return None if self.simulation is None else self.simulation.frame

    @staticmethod
    def _info(frame: Frame) -> dict[str, Any]:
        counts = frame.view_counts
        total = frame.n_views.size
        return {
            "frame": frame.index,
            "M_V": float(counts[1:].sum() / total),
            "M_R": float(counts[2:].sum() / total),
            "n_views_counts": counts.astype(np.int64),
            "clamped": int(frame.clamped.sum()),
            "coverage": frame.reward.coverage,
            "staleness": frame.reward.staleness,
            "tool": frame.reward.tool,
            "jerk_penalty": frame.reward.jerk_penalty,
        }
