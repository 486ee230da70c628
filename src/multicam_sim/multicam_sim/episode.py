"""One in-process episode (no ROS): a policy drives the simulation for a sequence.

The lockstep ROS graph produces the same :class:`~multicam_common.record.RunRecord` from
its bag, frame by frame, because both drive :class:`multicam_sim.simulation.Simulation`.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from multicam_common.names import REWARD_TERMS
from multicam_common.record import RunRecord
from multicam_sim.config import SceneConfig
from multicam_sim.simulation import Simulation


class Policy(Protocol):
    """What drives the cameras: one action per frame from that frame's observation."""

    algorithm: str
    observation_kind: str

    def reset(self) -> None:
        """Start of an episode (re-seeds any sampling)."""

    def act(self, observation: Any) -> np.ndarray:
        """(6,) integers in {-1, 0, +1}: mm steps (dx1, dy1, dx2, dy2, dx3, dy3)."""


def run_episode(
    policy: Policy,
    seed: int,
    frames: int | None = None,
    config: SceneConfig | None = None,
    progress: bool = False,
) -> RunRecord:
    """Run ``policy`` on sequence ``seed`` for ``frames`` frames (default: the sequence)."""
    config = config or SceneConfig()
    frames = config.frames if frames is None else int(frames)
    if not 1 <= frames:  # past config.frames the scene goes on (scene.py)
        raise ValueError(f"frames must be >= 1, got {frames}")
    simulation = Simulation(config, seed, motion_penalty=policy.algorithm == "jerk")
    shape = (frames, config.grid_rows, config.grid_cols)
    record = RunRecord(
        algorithm=policy.algorithm,
        seed=int(seed),
        dt_s=config.dt_s,
        frames_requested=frames,
        config=config.to_dict(),
        camera_wall_mm=np.zeros((frames, 3, 2)),
        n_views=np.zeros(shape, dtype=np.uint8),
        tool_weight=np.zeros(shape, dtype=np.uint8),
        actions=np.zeros((frames, 6), dtype=np.int8),
        reward=np.zeros((frames, len(REWARD_TERMS))),
        tool_tip_mm=np.zeros((frames, 3)),
        clamped=np.zeros((frames, 3), dtype=bool),
    )
    policy.reset()
    frame = simulation.reset()
    steps = range(frames)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=f"{policy.algorithm} seed {seed}", unit="frame")
    for t in steps:
        record.camera_wall_mm[t] = frame.camera_wall_mm
        record.n_views[t] = frame.n_views
        record.tool_weight[t] = frame.state[..., 2]
        record.reward[t] = frame.reward.as_array()
        record.tool_tip_mm[t] = frame.tool_tip_mm
        record.clamped[t] = frame.clamped
        if t == frames - 1:
            break
        action = np.asarray(policy.act(simulation.observation(policy.observation_kind, frame)))
        record.actions[t] = action
        frame = simulation.step(action)
    return record
