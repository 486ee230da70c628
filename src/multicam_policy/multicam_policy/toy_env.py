"""A tiny environment with the observation layouts of the real one, for testing the learner.

:class:`MatchTargetEnv` shows a target move per axis in its observation; the reward is the
fraction of the 6 axes whose chosen move equals the target (a random policy earns 1/3, the
trivial "copy the target" policy earns 1). The observation also shows the previous action,
so the ICM's inverse model can learn to recover actions from transitions.

=============  ==================================================================
layout         where the target t and previous action p appear
=============  ==================================================================
keypoints      (90,): [0.05 t, 0.05 p, 0, ...] (metres, like the real keypoints)
images         R channel: 6 bands of 20 rows; left half 100 (t + 1), right half 100 (p + 1)
image_motion   as images, plus motion (6, 6) = the last six moves, newest last, and
               position (3, 2) = the sum of the moves so far (mm)
=============  ==================================================================
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from multicam_policy.models import (
    AXES,
    IMAGE_SHAPE,
    KEYPOINTS,
    MOTION_SHAPE,
    observation_layout,
)


class MatchTargetEnv(gym.Env):
    """Copy the displayed target move on each of 6 axes; reward = fraction matched."""

    def __init__(
        self, algorithm: str, seed: int, config: Any = None, frames: int | None = None
    ) -> None:
        self.layout = observation_layout(algorithm)
        self.frames = frames or 100
        self.seed_value = seed
        self.action_space = spaces.MultiDiscrete([3] * AXES)
        image = spaces.Box(0, 255, IMAGE_SHAPE, np.uint8)
        if self.layout.kind == "keypoints":
            self.observation_space = spaces.Box(-1.0, 1.0, (KEYPOINTS,), np.float32)
        elif self.layout.motion_shape is not None:
            motion = spaces.Box(-1.0, 1.0, MOTION_SHAPE, np.float32)
            position = spaces.Box(-1e3, 1e3, (3, 2), np.float32)
            self.observation_space = spaces.Dict(
                {"image": image, "motion": motion, "position": position}
            )
        else:
            self.observation_space = image
        self._rng = np.random.default_rng(seed)
        self._reset_state()

    def _reset_state(self) -> None:
        self._frame = 0
        self._target = self._rng.integers(-1, 2, AXES)
        self._moves = np.zeros(MOTION_SHAPE, np.float32)

    def _observation(self) -> Any:
        previous = self._moves[-1]
        if self.layout.kind == "keypoints":
            vector = np.zeros(KEYPOINTS, np.float32)
            vector[:AXES] = 0.05 * self._target
            vector[AXES : 2 * AXES] = 0.05 * previous
            return vector
        image = np.zeros(IMAGE_SHAPE, np.uint8)
        for axis in range(AXES):
            rows = slice(20 * axis, 20 * axis + 20)
            image[rows, :80, 0] = 100 * (self._target[axis] + 1)
            image[rows, 80:, 0] = 100 * (int(previous[axis]) + 1)
        if self.layout.motion_shape is not None:
            position = self._moves.sum(axis=0).reshape(3, 2).astype(np.float32)
            return {"image": image, "motion": self._moves.copy(), "position": position}
        return image

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        """Start an episode (``seed`` re-seeds the target sequence)."""
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._reset_state()
        return self._observation(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        """Apply a MultiDiscrete action (index - 1 = move)."""
        moves = np.asarray(action, dtype=np.int64) - 1
        reward = float(np.mean(moves == self._target))
        self._moves = np.concatenate([self._moves[1:], moves[None].astype(np.float32)])
        self._target = self._rng.integers(-1, 2, AXES)
        self._frame += 1
        return self._observation(), reward, False, self._frame >= self.frames, {}


def make_match_target_env(
    algorithm: str, seed: int, scene_config: Any, frames: int
) -> MatchTargetEnv:
    """Env factory for the trainer (module level, so spawned workers can unpickle it)."""
    return MatchTargetEnv(algorithm, seed, frames=frames)
