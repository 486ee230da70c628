"""The best held camera arrangements of a sequence: how much M_V and M_R together allow.

An analysis of the scene, not a tuning run (nothing here feeds an algorithm): for each
weight w it searches the wall positions (a 3-mm lattice over the workspace, the 12-mm
separation kept) of three cameras held still for the whole sequence that maximise
M_V + w M_R, scored with the scene's visibility model on every 3rd tissue point along each
axis of every 50th frame. Coordinate ascent (each camera in turn, 6 rounds) from 12 random
starts; the best found is printed with its M_V, M_R and M_V + M_R. A moving policy can do
somewhat better than a held arrangement (it follows the tool and the breathing), but not
by much: this shows where the frontier between M_V and M_R lies.

Run with ``.venv/bin/python benchmarks/arrangement_frontier.py --seeds 1000 1005``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

STRIDE = 3
FRAME_STEP = 50
LATTICE_MM = 3.0


def masks_of(seed: int, walls: np.ndarray) -> np.ndarray:
    """(positions, frames x points) visibility of every wall position on the sampled frames."""
    from multicam_sim.cameras import camera_poses
    from multicam_sim.config import SceneConfig
    from multicam_sim.scene import Scene
    from multicam_sim.visibility import visibility_masks

    config = SceneConfig()
    scene = Scene(config, seed)
    parts = []
    for index in range(0, config.frames, FRAME_STEP):
        frame = scene.frame(index)
        points = np.ascontiguousarray(frame.points_mm[::STRIDE, ::STRIDE])
        normals = np.ascontiguousarray(frame.normals[::STRIDE, ::STRIDE])
        positions, axes = camera_poses(walls, frame.time_s, config)
        tool = frame.tool_pivot_mm, frame.tool_tip_mm
        visible = visibility_masks(points, normals, positions, axes, *tool, config, True)
        parts.append(visible.reshape(len(walls), -1))
    return np.concatenate(parts, axis=1)


def best_arrangement(masks: np.ndarray, walls: np.ndarray, weight: float, starts: int = 12):
    """The (M_V, M_R, positions) of the best arrangement found for M_V + weight M_R."""
    rng = np.random.default_rng(0)
    best = None
    for _ in range(starts):
        choice = list(rng.integers(0, len(walls), 3))
        for _ in range(6):
            for i in range(3):
                first, second = (masks[choice[j]] for j in range(3) if j != i)
                seen = (masks | first | second).mean(axis=1)
                twice = ((masks & first) | (masks & second) | (first & second)).mean(axis=1)
                score = seen + weight * twice
                for j in range(3):
                    if j != i:
                        score[np.linalg.norm(walls - walls[choice[j]], axis=1) < 12.0] = -1.0
                choice[i] = int(np.argmax(score))
        a, b, c = (masks[k] for k in choice)
        values = float((a | b | c).mean()), float(((a & b) | (a & c) | (b & c)).mean())
        if best is None or values[0] + weight * values[1] > best[0] + weight * best[1]:
            best = (*values, walls[choice])
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1000])
    parser.add_argument("--weights", nargs="+", type=float, default=[1.0, 1.5, 2.0, 3.0, 5.0])
    args = parser.parse_args()
    xs, ys = np.arange(-60, 61, LATTICE_MM), np.arange(-50, 51, LATTICE_MM)
    grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
    walls = np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)
    for seed in args.seeds:
        started = time.perf_counter()
        masks = masks_of(seed, walls)
        for weight in args.weights:
            m_v, m_r, at = best_arrangement(masks, walls, weight)
            line = f"seed {seed} w {weight:g}: M_V {m_v:.3f} M_R {m_r:.3f} "
            print(line + f"M_V + M_R {m_v + m_r:.3f} at {at.tolist()}", flush=True)
        print(f"seed {seed}: {time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
