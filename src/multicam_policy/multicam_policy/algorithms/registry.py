"""``make_policy``: one entry point for all seven algorithms.

Algorithm ids: static, random (no learning), q3d, c1, c2, c3, jerk (A3C + ICM, loaded
from a checkpoint: the shipped one by default) and planner (model-based, multicam_policy.planner;
its settings from ``planner_settings``).
"""

from __future__ import annotations

from multicam_common.names import (
    ALGORITHMS,
    BASELINE_ALGORITHMS,
    LEARNED_ALGORITHMS,
    PLANNER_ALGORITHMS,
)
from multicam_policy.algorithms.baselines import RandomPolicy, StaticPolicy
from multicam_policy.errors import MulticamPolicyError
from multicam_sim.config import SceneConfig

BASELINES = dict(zip(BASELINE_ALGORITHMS, (StaticPolicy, RandomPolicy), strict=True))


class UnknownAlgorithmError(MulticamPolicyError, ValueError):
    """The algorithm id is not one of :data:`ALGORITHMS`."""


def make_policy(
    algorithm: str,
    seed: int,
    checkpoint: str | None = None,
    config: SceneConfig | None = None,
    planner_settings: dict | None = None,
):
    """A policy for ``algorithm``; evaluation sampling is seeded with ``seed``.

    ``planner_settings`` (name -> value, see multicam_policy.planner.PlannerConfig) is for
    the planner only.
    """
    if planner_settings and algorithm not in PLANNER_ALGORITHMS:
        raise ValueError(f"algorithm {algorithm!r} takes no planner settings")
    if algorithm in PLANNER_ALGORITHMS:
        if checkpoint:
            raise ValueError(f"algorithm {algorithm!r} does not take a checkpoint")
        from multicam_policy.planner import load_planner

        return load_planner(seed, config, planner_settings)  # PlannerConfigError: a bad setting
    if algorithm in BASELINES:
        if checkpoint:
            raise ValueError(f"algorithm {algorithm!r} does not take a checkpoint")
        return BASELINES[algorithm](seed)
    if algorithm in LEARNED_ALGORITHMS:
        from multicam_policy.algorithms.learned import load_policy

        return load_policy(algorithm, seed, checkpoint=checkpoint, config=config)
    raise UnknownAlgorithmError(
        f"unknown algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}"
    )
