"""Per-frame results of the env on fixed action sequences, and the file that holds them.

test_core_reference.py compares a fresh run of the env against ``data/core_reference.npz``
to the last bit: M_V, M_R and every reward term as float64, plus a 64-bit digest per frame
of the observation, the info dict, n_views, the visibility masks and the state image.

The file was written by the scene core as it was before it was made faster (issue 13;
commit b881065, whose core is a5a3dd1's with kappa_m = 5), with

    .venv/bin/python test/core_reference.py --write

Re-writing it from a later commit only makes sense when a change of results is intended
(it invalidates the shipped checkpoints and Table I).
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import numpy as np

from multicam_sim.config import SceneConfig
from multicam_sim.env import MulticamEnv

REFERENCE_PATH = Path(__file__).parent / "data" / "core_reference.npz"

# A config unlike the default one: other grid, cone, bins, tool and depth buffer.
ODD_CONFIG = dict(
    grid_rows=70,
    grid_cols=90,
    pitch_mm=0.6,
    fov_half_angle_deg=20.0,
    occlusion_bin_rad=0.011,
    occlusion_tolerance_mm=1.0,
    tool_radius_mm=3.5,
    depth_min_mm=60.0,
)

# (name, algorithm, sequence seed, frames, config overrides)
CASES = (
    ("c3_1000", "c3", 1000, 1000, {}),
    ("jerk_3", "jerk", 3, 400, {}),
    ("q3d_7", "q3d", 7, 300, {}),
    ("c1_11", "c1", 11, 250, {}),
    ("c2_1001", "c2", 1001, 250, {}),
    ("odd_c3_5", "c3", 5, 250, ODD_CONFIG),
)


def actions(seed: int, frames: int) -> np.ndarray:
    """(frames - 1, 6) actions in {0, 1, 2}: random, each kept for 1-20 frames, so that
    cameras travel to the workspace edges and close to each other."""
    rng = np.random.default_rng(10_000 + seed)
    out = np.empty((frames - 1, 6), dtype=np.int64)
    current = rng.integers(0, 3, 6)
    for t in range(frames - 1):
        change = rng.random(6) < 0.1
        current = np.where(change, rng.integers(0, 3, 6), current)
        out[t] = current
    return out


def _digest(observation, info: dict, frame) -> np.uint64:
    h = hashlib.blake2b(digest_size=8)
    parts = observation.values() if isinstance(observation, dict) else [observation]
    for part in parts:
        h.update(np.ascontiguousarray(part).tobytes())
    for key in sorted(info):
        h.update(key.encode())
        h.update(np.ascontiguousarray(np.asarray(info[key])).tobytes())
    for array in (frame.n_views, frame.visible, frame.state, frame.tissue_points_mm):
        h.update(np.ascontiguousarray(array).tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint64)[0]


def record(algorithm: str, seed: int, frames: int, overrides: dict) -> dict[str, np.ndarray]:
    """Run one episode of the env and return its per-frame values (reset frame first)."""
    env = MulticamEnv(algorithm, seed=seed, frames=frames, config=SceneConfig(**overrides))
    values = {"M_V": [], "M_R": [], "reward": [], "terms": [], "digest": []}

    def keep(observation, reward: float, info: dict) -> None:
        values["M_V"].append(info["M_V"])
        values["M_R"].append(info["M_R"])
        values["reward"].append(reward)
        values["terms"].append([info[k] for k in ("coverage", "staleness", "tool", "jerk_penalty")])
        values["digest"].append(_digest(observation, info, env.frame))

    observation, info = env.reset()
    keep(observation, 0.0, info)
    for action in actions(seed, frames):
        observation, reward, _, _, info = env.step(action)
        keep(observation, reward, info)
    return {
        "M_V": np.array(values["M_V"], dtype=np.float64),
        "M_R": np.array(values["M_R"], dtype=np.float64),
        "reward": np.array(values["reward"], dtype=np.float64),
        "terms": np.array(values["terms"], dtype=np.float64),
        "digest": np.array(values["digest"], dtype=np.uint64),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {REFERENCE_PATH}")
    args = parser.parse_args()
    arrays = {}
    for name, algorithm, seed, frames, overrides in CASES:
        for key, value in record(algorithm, seed, frames, overrides).items():
            arrays[f"{name}/{key}"] = value
        print(f"{name}: {frames} frames, mean reward {arrays[f'{name}/reward'].mean():.6f}")
    if args.write:
        REFERENCE_PATH.parent.mkdir(exist_ok=True)
        np.savez_compressed(REFERENCE_PATH, **arrays)
        print(f"wrote {REFERENCE_PATH}")


if __name__ == "__main__":
    main()
