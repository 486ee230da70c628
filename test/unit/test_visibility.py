"""Visibility on constructed geometry: each of the four conditions can hide a point."""

from __future__ import annotations

import numpy as np
import pytest

from multicam_sim.config import SceneConfig
from multicam_sim.visibility import camera_visibility, visibility_masks

CONFIG = SceneConfig()
CAMERA = np.array([0.0, 0.0, 100.0])
DOWN = np.array([0.0, 0.0, -1.0])
UP = np.array([0.0, 0.0, 1.0])
FAR_TOOL = (np.array([500.0, 500.0, 90.0]), np.array([501.0, 501.0, 90.0]))


def see(points, normals=None, tool=FAR_TOOL, camera=CAMERA, axis=DOWN):
    points = np.atleast_2d(np.asarray(points, dtype=float))
    normals = np.tile(UP, (len(points), 1)) if normals is None else np.atleast_2d(normals)
    return camera_visibility(points, normals, camera, axis, tool[0], tool[1], CONFIG)


def test_point_on_the_axis_is_visible():
    assert see([[0.0, 0.0, 0.0]]).tolist() == [True]


def test_cone_edge_separates_inside_from_outside():
    depth = 100.0
    edge = depth * np.tan(np.deg2rad(CONFIG.fov_half_angle_deg))
    assert see([[edge - 0.5, 0.0, 0.0], [edge + 0.5, 0.0, 0.0]]).tolist() == [True, False]


def test_depth_range_excludes_too_near_and_too_far_points():
    near, far = see([[0.0, 0.0, 95.0]]), see([[0.0, 0.0, -200.0]])
    inside = see([[0.0, 0.0, -140.0]])
    assert (near.tolist(), far.tolist(), inside.tolist()) == ([False], [False], [True])


def test_back_facing_point_is_not_visible():
    assert see([[0.0, 0.0, 0.0]], normals=[[0.0, 0.0, -1.0]]).tolist() == [False]
    tilted_away = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    normals = np.array([[1.0, 0.0, -0.1], [-1.0, 0.0, 0.1]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    assert see(tilted_away, normals).tolist() == [False, True]


def test_point_behind_the_tool_shaft_is_hidden():
    shaft = (np.array([-20.0, 0.0, 50.0]), np.array([20.0, 0.0, 50.0]))
    hidden, beside = see([[0.0, 0.0, 0.0], [0.0, 12.0, 0.0]], tool=shaft).tolist()
    assert hidden is False and beside is True


def test_point_in_front_of_the_tool_is_not_hidden():
    shaft = (np.array([-20.0, 0.0, -50.0]), np.array([20.0, 0.0, -50.0]))  # below the tissue
    assert see([[0.0, 0.0, 0.0]], tool=shaft).tolist() == [True]


def test_point_behind_a_tissue_ridge_is_hidden():
    """Flat tissue with a 30 mm ridge at x in [4, 7]: (9, 0, 0) is in its shadow."""
    x = np.arange(-20.0, 20.01, 0.5)
    y = np.arange(-10.0, 10.01, 0.5)
    gx, gy = np.meshgrid(x, y)
    gz = np.where((gx >= 4.0) & (gx <= 7.0), 30.0, 0.0)
    grid = np.stack([gx, gy, gz], axis=-1)
    normals = np.broadcast_to(UP, grid.shape).copy()
    masks = visibility_masks(grid, normals, CAMERA[None], DOWN[None], *FAR_TOOL, CONFIG)
    row = np.argmin(np.abs(y))

    def visible_at(x_mm: float) -> bool:
        return bool(masks[0, row, np.argmin(np.abs(x - x_mm))])

    assert visible_at(9.0) is False  # the ray to it passes x = 6.3 at z = 30
    assert visible_at(-9.0) is True  # mirror point, no ridge on that side
    assert visible_at(5.5) is True  # the ridge top itself


@pytest.mark.parametrize("seed", [3, 1000])
def test_grid_window_equals_examining_every_point(seed):
    from multicam_sim.cameras import camera_poses
    from multicam_sim.scene import Scene

    scene = Scene(CONFIG, seed)
    frame = scene.frame(200)
    wall = np.array([[40.0, 30.0], [-10.0, 0.0], [55.0, -45.0]])
    cameras, axes = camera_poses(wall, frame.time_s, CONFIG)
    args = (
        frame.points_mm,
        frame.normals,
        cameras,
        axes,
        frame.tool_pivot_mm,
        frame.tool_tip_mm,
        CONFIG,
    )
    windowed = visibility_masks(*args, regular_grid=True)
    everything = visibility_masks(*args, regular_grid=False)
    assert windowed.any()
    np.testing.assert_array_equal(windowed, everything)
