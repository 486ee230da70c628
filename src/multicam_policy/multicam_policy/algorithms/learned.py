"""The learned algorithms q3d, c1, c2, c3 and jerk as evaluation policies.

A :class:`LearnedPolicy` loads a checkpoint (by default the shipped one,
``multicam_policy/checkpoints/<algorithm>.pt``), checks it against the algorithm and the
scene config, and samples its factorised 6 x 3 action distribution with a
``torch.Generator`` seeded at :meth:`LearnedPolicy.reset`, so a run reproduces exactly.
Like in training, each chosen action is held for the checkpoint's ``action_repeat`` frames.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import torch

from multicam_policy.checkpoint import (
    CheckpointError,
    agent_from_checkpoint,
    load_checkpoint,
    shipped_checkpoint_path,
)
from multicam_policy.config import check_algorithm
from multicam_policy.models import (
    actions_to_moves,
    observation_layout,
    observation_to_tensors,
    sample_actions,
)


class LearnedPolicy:
    """A trained A3C + ICM actor-critic that acts on one observation per frame."""

    def __init__(
        self,
        algorithm: str,
        seed: int,
        checkpoint: str | os.PathLike | None = None,
        config: Any = None,
    ) -> None:
        """Load the policy.

        Args:
            algorithm: q3d, c1, c2, c3 or jerk.
            seed: seeds the action sampling (reset at every :meth:`reset`).
            checkpoint: a ``.pt`` file; default the shipped checkpoint of ``algorithm``.
            config: the scene config the policy will run on (``SceneConfig`` or dict); if
                given it must match the checkpoint's.

        Raises:
            CheckpointError: no such checkpoint, or it is of another algorithm, layout or
                scene config.
        """
        self.algorithm = check_algorithm(algorithm)
        path = shipped_checkpoint_path(algorithm) if checkpoint is None else checkpoint
        if checkpoint is None and not os.path.exists(path):
            raise CheckpointError(
                f"no shipped checkpoint for {algorithm} at {path}; "
                f"train one with `multicam train {algorithm}` and pass --checkpoint"
            )
        self.checkpoint = load_checkpoint(path, algorithm=algorithm, scene_config=config)
        self.checkpoint_path = str(path)
        self.layout = observation_layout(algorithm)
        self.observation_kind = self.layout.kind
        # One decision is a small forward pass: on one thread it takes ~1 ms, while torch's
        # default thread pool spins against other busy processes (an episode ran 6x slower
        # beside a training run). Training workers use one thread too.
        torch.set_num_threads(1)
        self.model = agent_from_checkpoint(self.checkpoint).policy.eval()
        self.action_repeat = self.checkpoint.training_config.action_repeat
        self.seed = int(seed)
        self._generator = torch.Generator()
        self.reset()

    def reset(self) -> None:
        """Start an episode: re-seed the sampler and clear the recurrent state."""
        self._generator.manual_seed(self.seed)
        self._state = self.model.initial_state()
        self._held = np.zeros(6, dtype=np.int8)
        self._frames_held = 0

    def act(self, observation: Any) -> np.ndarray:
        """The move for this frame: (6,) int8 in {-1, 0, 1} mm (dx_1, dy_1, ..., dy_3).

        As in training, a new action is chosen every ``action_repeat`` frames and held
        in between (the observations in between are not looked at).
        """
        if self._frames_held % self.action_repeat == 0:
            main, motion = observation_to_tensors(observation, self.layout)
            with torch.no_grad():
                logits, _, self._state = self.model(main, motion, self._state)
            self._held = actions_to_moves(sample_actions(logits, self._generator)[0].numpy())
        self._frames_held += 1
        return self._held.copy()


def load_policy(
    algorithm: str, seed: int, checkpoint: str | os.PathLike | None = None, config: Any = None
) -> LearnedPolicy:
    """Factory for the registry: the learned policy of ``algorithm``."""
    return LearnedPolicy(algorithm, seed, checkpoint=checkpoint, config=config)


__all__ = ["LearnedPolicy", "load_policy"]
