"""The two baselines that need no learning: A_S (static) and A_R (random)."""

from __future__ import annotations

from typing import Any

import numpy as np


class StaticPolicy:
    """A_S: the cameras never move (they still ride the breathing wall)."""

    algorithm = "static"
    observation_kind = "image_rgb"

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)

    def reset(self) -> None:
        pass

    def act(self, observation: Any) -> np.ndarray:
        return np.zeros(6, dtype=np.int8)


class RandomPolicy:
    """A_R: each of the 6 axes uniformly in {-1, 0, +1} every frame, from a seeded stream."""

    algorithm = "random"
    observation_kind = "image_rgb"

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def act(self, observation: Any) -> np.ndarray:
        return self._rng.integers(-1, 2, size=6).astype(np.int8)
