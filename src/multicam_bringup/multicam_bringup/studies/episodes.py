"""Sweep's task: one in-process episode of a trained model on one seed (``multicam sweep``).

The lockstep graph gives the same numbers (docs/ros_graph.md); in-process, an episode is
a fraction of a graph run's time.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from multicam_bringup.runs import episode_summary


@dataclass(frozen=True)
class SweepModel:
    """One checkpoint of the sweep and the kappa_m it stands for (None = c3)."""

    checkpoint: Path
    algorithm: str
    kappa_m: float | None
    sha256: str
    scene: Any  # the checkpoint's SceneConfig: the sweep evaluates each model on it

    @property
    def label(self) -> str:
        """``c3`` or ``kappa<K>`` (a file-name-safe name of the model)."""
        return "c3" if self.kappa_m is None else f"kappa{self.kappa_m:g}"


def run_model(model: SweepModel, seed: int, frames: int) -> dict:
    """One in-process episode of ``model`` on ``seed``: its run summary."""
    from multicam_policy.algorithms import make_policy
    from multicam_sim.episode import run_episode

    policy = make_policy(model.algorithm, seed, checkpoint=str(model.checkpoint))
    record = run_episode(policy, seed, frames, config=model.scene)
    return episode_summary(
        record,
        algorithm=model.algorithm,
        kappa_m=model.kappa_m,
        checkpoint=str(model.checkpoint),
        checkpoint_sha256=model.sha256,
        seed=int(seed),
    )
