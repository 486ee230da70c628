"""The policy node's observations, rebuilt from the arrays its messages carry (no rclpy).

The in-process env asks ``Simulation.observation(kind)``; the graph's policy node only
has what crossed the wire, so this class rebuilds the very same observation from it with
the same functions of :mod:`multicam_sim.observations`:

================  ===================================  ==================================
kind              needs (topic)                        exact because
================  ===================================  ==================================
image_*           state (state/image)                  rgb8 carries the uint8 state
image_motion      + wall positions (cameras/poses)     wall positions sit on the 1 nm grid
keypoints         camera positions (cameras/poses),    float64 metres travel unchanged;
                  tool tip (tool/pose), tissue xyz     the cloud holds float32(mm / 1000)
                  (tissue/points)                      as the env does
scene             the same as keypoints                the same
================  ===================================  ==================================

The tool pivot is not on the wire: it is the fixed trocar point riding the breathing
wall, recomputed here with the scene's formula (``cameras.wall_height_mm``).
"""

from __future__ import annotations

import numpy as np

from multicam_common import topics
from multicam_common.errors import ObservationError
from multicam_common.messages import wall_mm_from_poses
from multicam_common.names import OBSERVATION_KINDS
from multicam_common.units import MM_PER_M
from multicam_sim.cameras import wall_height_mm
from multicam_sim.config import SceneConfig
from multicam_sim.observations import (
    image_observation,
    keypoint_observation,
    motion_observation,
    position_observation,
    scene_observation,
    subgrid_index,
)
from multicam_sim.reward import history_length


class ObservationBuilder:
    """Builds the observation of ``kind`` frame by frame.

    Args:
        kind: one of :data:`multicam_common.names.OBSERVATION_KINDS`.
        config: the scene config (grid size, pivot, wall, frame rate).
    """

    def __init__(self, kind: str, config: SceneConfig) -> None:
        if kind not in OBSERVATION_KINDS:
            raise ObservationError(
                f"unknown observation kind {kind!r}; expected one of {OBSERVATION_KINDS}"
            )
        self.kind = kind
        self.config = config
        self.topics = topics.NEEDED_TOPICS[kind]
        self._subgrid = subgrid_index(config.grid_rows, config.grid_cols)
        self._history: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the motion history (a new episode)."""
        self._history = None

    def tool_pivot_m(self, frame: int) -> np.ndarray:
        """The trocar pivot (3,) in metres at ``frame`` (scene: pivot (x, y) on the wall)."""
        px, py = self.config.tool_pivot_mm
        time_s = frame / self.config.fps
        z = float(wall_height_mm(np.array(px), np.array(py), time_s, self.config))
        return np.array([px, py, z]) / MM_PER_M

    def build(
        self,
        frame: int,
        state: np.ndarray | None = None,
        wall_mm: np.ndarray | None = None,
        cameras_m: np.ndarray | None = None,
        tool_tip_m: np.ndarray | None = None,
        tissue_m: np.ndarray | None = None,
    ) -> np.ndarray | dict:
        """The observation of ``frame`` from whichever inputs the kind needs.

        Args:
            frame: frame index (0 starts a new motion history).
            state: (H, W, 3) uint8 state image.
            wall_mm: (3, 2) camera wall coordinates in mm.
            cameras_m: (3, 3) camera positions in metres.
            tool_tip_m: (3,) tool tip in metres.
            tissue_m: (H, W, 3) float32 tissue points in metres.
        """
        if self.kind == "scene":
            _require(cameras_m=cameras_m, tool_tip_m=tool_tip_m, tissue_m=tissue_m)
            return scene_observation(
                frame, cameras_m, tool_tip_m, self.tool_pivot_m(frame), tissue_m
            )
        if self.kind == "keypoints":
            rows, cols = self._subgrid
            _require(cameras_m=cameras_m, tool_tip_m=tool_tip_m, tissue_m=tissue_m)
            return keypoint_observation(
                cameras_m, tool_tip_m, self.tool_pivot_m(frame), tissue_m[rows, cols]
            )
        _require(state=state)
        if self.kind != "image_motion":
            return image_observation(state, self.kind)
        _require(wall_mm=wall_mm)
        if self._history is None or frame == 0:
            self._history = np.repeat(
                np.asarray(wall_mm)[None], history_length(self.config), axis=0
            )
        else:
            self._history = np.concatenate([self._history[1:], np.asarray(wall_mm)[None]], axis=0)
        return {
            "image": image_observation(state, "image_rgb"),
            "motion": motion_observation(self._history),
            "position": position_observation(self._history),
        }

    def build_from_parts(self, frame: int, parts: dict[str, object]) -> np.ndarray | dict:
        """The observation of ``frame`` from its decoded messages, by topic: the state
        image, the camera positions (m), the tool tip (m), the tissue cloud (x, y, z m)."""
        cameras_m = parts.get(topics.CAMERA_POSES)
        cloud = parts.get(topics.TISSUE_POINTS)
        return self.build(
            frame,
            state=parts.get(topics.STATE_IMAGE),
            wall_mm=None if cameras_m is None else wall_mm_from_poses(cameras_m),
            cameras_m=cameras_m,
            tool_tip_m=parts.get(topics.TOOL_POSE),
            tissue_m=None if cloud is None else np.stack([cloud[c] for c in "xyz"], axis=-1),
        )

    def check(self, topic: str, value: np.ndarray) -> None:
        """Raise :class:`ObservationError` unless ``value`` (a decoded ``topic`` message)
        has the shape this scene's observation needs: the (rows, cols, 3) state image,
        three camera positions, a (rows, cols) tissue cloud."""
        grid = (self.config.grid_rows, self.config.grid_cols)
        expected = {
            topics.STATE_IMAGE: (*grid, 3),
            topics.CAMERA_POSES: (3, 3),
            topics.TISSUE_POINTS: grid,
            topics.TOOL_POSE: (3,),
        }.get(topic)
        shape = np.shape(value)
        if expected is not None and shape != expected:
            raise ObservationError(f"{topic}: shape {shape}, expected {expected}")


def _require(**inputs: object) -> None:
    missing = [name for name, value in inputs.items() if value is None]
    if missing:
        raise ObservationError(f"this observation needs {', '.join(missing)}")
