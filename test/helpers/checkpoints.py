"""Tiny networks for the tests: configs, untrained checkpoints and toy trainings.

A tiny network (32 hidden units, 8 conv channels) of any learned algorithm is enough to
drive the cameras, fill a checkpoint or train a few hundred frames on the toy task
(:mod:`multicam_policy.toy_env`) in seconds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from multicam_policy.checkpoint import Checkpoint, save_checkpoint
from multicam_policy.config import TrainingConfig, default_config
from multicam_policy.icm import CuriosityAgent
from multicam_policy.models import observation_layout
from multicam_policy.toy_env import make_match_target_env
from multicam_policy.train import TrainResult, train

TINY_NETWORK = {"hidden_units": 32, "icm_feature_units": 32, "conv_channels": 8}
"""The training-config values of a tiny network."""


def tiny_config(algorithm: str, **changes: Any) -> TrainingConfig:
    """``algorithm``'s default training config with a tiny network (and ``changes``)."""
    return default_config(algorithm).replace(**{**TINY_NETWORK, **changes})


def untrained_checkpoint(
    algorithm: str,
    config: TrainingConfig | None = None,
    scene_config: dict[str, Any] | None = None,
    frames: int = 0,
    torch_seed: int | None = None,
) -> Checkpoint:
    """A freshly initialised network of ``algorithm`` (by default a tiny one) as a checkpoint.

    Args:
        algorithm: the learned algorithm.
        config: its training config; :func:`tiny_config` when None.
        scene_config: the scene config the checkpoint records.
        frames: the frames it says it was trained for.
        torch_seed: seeds torch before the weights are drawn (None: torch's state as is).
    """
    config = config or tiny_config(algorithm)
    if torch_seed is not None:
        torch.manual_seed(torch_seed)
    agent = CuriosityAgent(observation_layout(algorithm), config)
    return Checkpoint(algorithm, config, scene_config, frames, agent.state_dict())


def save_untrained_checkpoint(
    path: Path,
    algorithm: str,
    scene_config: dict[str, Any] | None = None,
    torch_seed: int | None = None,
) -> Path:
    """:func:`untrained_checkpoint` of a tiny network, saved at ``path``; returns the path."""
    checkpoint = untrained_checkpoint(algorithm, scene_config=scene_config, torch_seed=torch_seed)
    return save_checkpoint(path, checkpoint)


def toy_train(
    algorithm: str, out_dir: Path, frames: int, workers: int = 1, **options: Any
) -> TrainResult:
    """A real training of ``algorithm`` on the toy task (no progress bar): ``train`` with
    ``options`` (``config``, ``seed``, ``resume``, ``snapshot_every``, ...)."""
    return train(
        algorithm,
        workers=workers,
        frames=frames,
        out_dir=out_dir,
        env_factory=make_match_target_env,
        progress=False,
        **options,
    )
