"""The extrinsic reward over static camera arrangements (an analysis, not a timing).

Holds the three cameras still on a start triangle of radius r (SPEC 1 start: r = 15 mm)
and prints the mean r_e, M_V and M_R over the first frames of a sequence. It shows how
much a policy can gain in r_e by moving to a better arrangement, and what that does to
M_R (docs/training.md, "What the reward asks for").

    .venv/bin/python benchmarks/reward_landscape.py --seed 1000 --frames 300
"""

from __future__ import annotations

import argparse

import numpy as np

from multicam_sim.config import SceneConfig
from multicam_sim.simulation import Simulation


def static_arrangement(radius_mm: float, seed: int, frames: int) -> tuple[float, float, float]:
    """Mean (r_e, M_V, M_R) with static cameras on a triangle of ``radius_mm``."""
    simulation = Simulation(SceneConfig(start_radius_mm=radius_mm), seed)
    frame = simulation.reset()
    reward, visible, reconstructable = [], [], []
    for _ in range(frames - 1):
        frame = simulation.step(np.zeros(6, dtype=int))
        reward.append(frame.reward.total)
        visible.append(np.mean(frame.n_views >= 1))
        reconstructable.append(np.mean(frame.n_views >= 2))
    return float(np.mean(reward)), float(np.mean(visible)), float(np.mean(reconstructable))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--radii", type=float, nargs="+", default=[7, 10, 15, 20, 25, 30, 35])
    args = parser.parse_args()
    print(f"seed {args.seed}, {args.frames} frames, static triangle of radius r")
    print("r_mm    r_e     M_V    M_R")
    for radius in args.radii:
        reward, visible, reconstructable = static_arrangement(radius, args.seed, args.frames)
        print(f"{radius:5.1f}  {reward:.4f}  {visible:.3f}  {reconstructable:.3f}")


if __name__ == "__main__":
    main()
