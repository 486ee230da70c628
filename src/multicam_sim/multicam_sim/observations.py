"""What each algorithm observes (SPEC 2 and 4), from plain arrays.

The in-process env and the graph's policy node both build observations here, from the
same numbers (the graph's come out of ROS messages), so the two see identical inputs.

=================  ==============================  ============================================
kind               algorithms                      observation
=================  ==============================  ============================================
``image_r``        c1                              (120, 160, 3) uint8, G = B = 0
``image_rg``       c2                              (120, 160, 3) uint8, B = 0
``image_rgb``      c3, static, random              (120, 160, 3) uint8
``image_motion``   jerk                            dict(image=RGB, motion=(6, 6), position=(3, 2))
``keypoints``      q3d                             (90,) float32, metres
``scene``          planner                         dict of the cloud, tool and cameras, metres
=================  ==============================  ============================================

``motion`` holds the last six applied moves (dx1, dy1, ..., dy3) in mm, newest last: the
jerk penalty at the next frame depends on exactly these (SPEC 4). ``position`` holds the
cameras' wall coordinates (x1, y1; x2, y2; x3, y3) in mm, float32 (a jerk network reads
them when trained with ``position_input``).
``keypoints`` holds, in metres in the abdomen frame: the 3 camera positions, the tool tip,
the tool pivot, then a 5 x 5 sub-grid of tissue points (rows-major).
``scene`` holds what the graph publishes of the scene, as it crosses the wire: ``frame``
(int), ``cameras_m`` (3, 3) float64 camera positions, ``tool_tip_m`` and ``tool_pivot_m``
(3,) float64, ``tissue_m`` (rows, cols, 3) float32 tissue points.
"""

from __future__ import annotations

import numpy as np

MOTION_HISTORY = 6
SUBGRID = 5
KEYPOINT_SIZE = (3 + 2 + SUBGRID * SUBGRID) * 3


def subgrid_index(rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the 5 x 5 tissue sub-grid (evenly spread, edges inset)."""
    r = np.rint(np.linspace(0, rows - 1, SUBGRID + 2)[1:-1]).astype(int)
    c = np.rint(np.linspace(0, cols - 1, SUBGRID + 2)[1:-1]).astype(int)
    return np.meshgrid(r, c, indexing="ij")


def image_observation(state: np.ndarray, kind: str) -> np.ndarray:
    """The state with the channels this kind does not see set to zero."""
    channels = {"image_r": 1, "image_rg": 2}.get(kind, 3)
    if channels == 3:
        return state.copy()
    image = np.zeros_like(state)
    image[..., :channels] = state[..., :channels]
    return image


def motion_observation(wall_history_mm: np.ndarray) -> np.ndarray:
    """(6, 6) float32 last applied moves from the last 7 wall positions (7, 3, 2) in mm."""
    history = np.asarray(wall_history_mm, dtype=np.float64)[-(MOTION_HISTORY + 1) :]
    moves = np.round(np.diff(history, axis=0), 6)  # on the 1 nm grid, exact through ROS
    return moves.reshape(MOTION_HISTORY, 6).astype(np.float32)


def position_observation(wall_history_mm: np.ndarray) -> np.ndarray:
    """(3, 2) float32 wall coordinates (mm) of the newest of the wall positions (7, 3, 2)."""
    return np.asarray(wall_history_mm, dtype=np.float64)[-1].astype(np.float32)


def keypoint_observation(
    cameras_m: np.ndarray, tool_tip_m: np.ndarray, tool_pivot_m: np.ndarray, subgrid_m: np.ndarray
) -> np.ndarray:
    """(90,) float32 from metres: cameras (3, 3), tip (3,), pivot (3,), sub-grid (25, 3)."""
    parts = [
        np.asarray(cameras_m, dtype=np.float64).reshape(-1),
        np.asarray(tool_tip_m, dtype=np.float64).reshape(-1),
        np.asarray(tool_pivot_m, dtype=np.float64).reshape(-1),
        np.asarray(subgrid_m, dtype=np.float32).astype(np.float64).reshape(-1),
    ]
    return np.concatenate(parts).astype(np.float32)


def scene_observation(
    frame: int,
    cameras_m: np.ndarray,
    tool_tip_m: np.ndarray,
    tool_pivot_m: np.ndarray,
    tissue_m: np.ndarray,
) -> dict:
    """The ``scene`` observation from metres: what the graph's topics carry of the scene."""
    return {
        "frame": int(frame),
        "cameras_m": np.asarray(cameras_m, dtype=np.float64).reshape(-1, 3),
        "tool_tip_m": np.asarray(tool_tip_m, dtype=np.float64).reshape(3),
        "tool_pivot_m": np.asarray(tool_pivot_m, dtype=np.float64).reshape(3),
        "tissue_m": np.asarray(tissue_m, dtype=np.float32),
    }
