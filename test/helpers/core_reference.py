"""Per-frame results of the env on fixed action sequences, and the file that holds them.

test_core_reference.py compares a fresh run of the env against ``data/core_reference.npz``:

- to the last bit on any machine: M_V, M_R and every reward term as float64, and a 64-bit
  digest per frame (``exact``) of everything that is not a float: the integer observation
  parts, the info dict's integers, n_views, the visibility masks and the state image;
- within 1e-9 relative on any machine (``floats``): per frame, the sums of the tissue
  points' x, y, z and of their squares, and the sum of each float observation part;
- to the last bit on a machine of the kind that wrote it (``digest@<kind>``): a digest of
  all of it, floats included. numpy's sin / exp (SIMD code chosen by the CPU) and the
  numba kernels (compiled for the host CPU) round the tissue points differently at the
  last bit on an AVX-512 CPU than on an AVX2-only one; nothing integer changes.

The file was written by the scene core as it was before it was made faster (issue 13;
commit b881065, whose core is a5a3dd1's with kappa_m = 5), with

    .venv/bin/python test/helpers/core_reference.py --write

run in a checkout of b881065 with this file copied in. The ``digest@avx512`` entries are
that core's on the Intel Xeon (AVX-512) VM of 2026-12-16; ``exact``, ``floats`` and
``digest@avx2`` are the same core's on the AMD EPYC (AVX2) VM of 2026-12-18, whose M_V,
M_R and reward terms equalled the Intel run's to the bit. ``--write`` adds or replaces
the entries of the machine it runs on and keeps the other kind's.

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

REFERENCE_PATH = Path(__file__).resolve().parents[1] / "data" / "core_reference.npz"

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


def machine_kind() -> str:
    """``avx512``, ``avx2`` or ``other``: the CPU features that decide the float bits."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # pragma: no cover - another numpy layout
        return "other"
    if features.get("AVX512F"):
        return "avx512"
    return "avx2" if features.get("AVX2") else "other"


# The observation parts the reference was written with: a jerk observation's later
# "position" (the wall coordinates, covered by the frame's state and positions) is not in it.
REFERENCE_PARTS = ("image", "motion")


def _parts(observation) -> list:
    if isinstance(observation, dict):
        return [observation[key] for key in REFERENCE_PARTS]
    return [observation]


def _is_float(array: np.ndarray) -> bool:
    return np.issubdtype(array.dtype, np.floating)


def _exact_digest(observation, info: dict, frame) -> np.uint64:
    """A digest of every part that is not a float (the same bits on any machine)."""
    h = hashlib.blake2b(digest_size=8)
    parts = _parts(observation)
    for part in map(np.asarray, parts):
        if not _is_float(part):
            h.update(np.ascontiguousarray(part).tobytes())
    for key in sorted(info):
        value = np.asarray(info[key])
        if not _is_float(value):
            h.update(key.encode())
            h.update(np.ascontiguousarray(value).tobytes())
    for array in (frame.n_views, frame.visible, frame.state):
        h.update(np.ascontiguousarray(array).tobytes())
    return np.frombuffer(h.digest(), dtype=np.uint64)[0]


FLOAT_SUMMARY = 6  # tissue x, y, z sums, sum of squares, float observation sum, its squares


def _float_summary(observation, frame) -> list[float]:
    """Sums of the float parts: equal within rounding wherever the float bits differ."""
    points = np.asarray(frame.tissue_points_mm, dtype=np.float64).reshape(-1, 3)
    parts = _parts(observation)
    floats = [np.asarray(p, dtype=np.float64).ravel() for p in parts if _is_float(np.asarray(p))]
    joined = np.concatenate(floats) if floats else np.zeros(0)
    return [
        *points.sum(axis=0),
        float(np.square(points).sum()),
        float(joined.sum()),
        float(np.square(joined).sum()),
    ]


def _digest(observation, info: dict, frame) -> np.uint64:
    h = hashlib.blake2b(digest_size=8)
    parts = _parts(observation)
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
    values = {
        "M_V": [],
        "M_R": [],
        "reward": [],
        "terms": [],
        "digest": [],
        "exact": [],
        "floats": [],
    }

    def keep(observation, reward: float, info: dict) -> None:
        values["M_V"].append(info["M_V"])
        values["M_R"].append(info["M_R"])
        values["reward"].append(reward)
        values["terms"].append([info[k] for k in ("coverage", "staleness", "tool", "jerk_penalty")])
        values["digest"].append(_digest(observation, info, env.frame))
        values["exact"].append(_exact_digest(observation, info, env.frame))
        values["floats"].append(_float_summary(observation, env.frame))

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
        "exact": np.array(values["exact"], dtype=np.uint64),
        "floats": np.array(values["floats"], dtype=np.float64),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {REFERENCE_PATH}")
    args = parser.parse_args()
    kind = machine_kind()
    arrays = {}
    if REFERENCE_PATH.exists():  # keep the other kind of machine's full digests
        with np.load(REFERENCE_PATH) as old:
            arrays = {k: old[k] for k in old.files if "/digest@" in k and not k.endswith(kind)}
    for name, algorithm, seed, frames, overrides in CASES:
        for key, value in record(algorithm, seed, frames, overrides).items():
            arrays[f"{name}/{key}@{kind}" if key == "digest" else f"{name}/{key}"] = value
        print(f"{name}: {frames} frames, mean reward {arrays[f'{name}/reward'].mean():.6f}")
    if args.write:
        REFERENCE_PATH.parent.mkdir(exist_ok=True)
        np.savez_compressed(REFERENCE_PATH, **arrays)
        print(f"wrote {REFERENCE_PATH} ({kind} digests)")


if __name__ == "__main__":
    main()
