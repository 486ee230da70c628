"""Synthetic runs for the metrics tests, as the RunRecord an episode or a bag gives."""

from __future__ import annotations

import numpy as np

from multicam_common.record import RunRecord

START_MM = np.array([[0.0, 15.0], [-13.0, -7.5], [13.0, -7.5]])


def make_record(
    algorithm: str,
    seed: int,
    frames: int = 90,
    step_probability: float = 1.0,
    grid: tuple[int, int] = (120, 160),
) -> RunRecord:
    """A run whose cameras take random +-1 mm steps with ``step_probability`` per axis."""
    rng = np.random.default_rng(seed)
    actions = rng.integers(-1, 2, (frames, 6)) * (rng.random((frames, 6)) < step_probability)
    actions[-1] = 0  # the action taken from the last frame is never applied
    steps_mm = np.vstack([np.zeros((1, 6)), actions[:-1]]).reshape(frames, 3, 2)
    reward = rng.random((frames, 5))
    return RunRecord(
        algorithm=algorithm,
        seed=seed,
        n_views=rng.integers(0, 4, (frames, *grid), dtype=np.uint8),
        tool_weight=rng.integers(0, 256, (frames, *grid), dtype=np.uint8),
        camera_wall_mm=START_MM + np.cumsum(steps_mm, axis=0),
        dt_s=1.0 / 30.0,
        actions=actions.astype(np.int8),
        reward=reward,
        tool_tip_mm=np.column_stack(
            [np.linspace(-20, 20, frames), np.zeros(frames), np.full(frames, 5.0)]
        ),
    )


def same_value(first: float, second: float) -> bool:
    """Equal to the last bit, NaN equal to NaN (a running path efficiency before its first
    window is NaN online and offline alike)."""
    return bool(first == second or (np.isnan(first) and np.isnan(second)))
