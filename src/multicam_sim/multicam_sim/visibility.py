"""Which camera sees which tissue point (SPEC 1, "Visibility").

Point p is visible from camera i when all four hold:

1. **cone and depth range**: the angle between the optical axis and (p - camera) is at
   most ``fov_half_angle_deg`` and the depth along the axis is within
   [``depth_min_mm``, ``depth_max_mm``];
2. **front-facing**: the surface normal at p points towards the camera;
3. **not behind the tool**: the segment camera -> p stays farther than
   ``tool_radius_mm`` from the shaft segment pivot -> tip;
4. **not self-occluded**: in a per-camera angular depth buffer (bins of
   ``occlusion_bin_rad`` in the tangent plane) no tissue point lies more than
   ``occlusion_tolerance_mm`` closer along the same line of sight.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from multicam_sim.config import SceneConfig


def _perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane perpendicular to a unit axis."""
    ax, ay, az = float(axis[0]), float(axis[1]), float(axis[2])
    if abs(ax) < 0.9:  # axis x (1, 0, 0)
        first = np.array([0.0, az, -ay])
    else:  # axis x (0, 1, 0)
        first = np.array([-az, 0.0, ax])
    first /= np.sqrt(first @ first)
    second = np.array(
        [
            ay * first[2] - az * first[1],
            az * first[0] - ax * first[2],
            ax * first[1] - ay * first[0],
        ]
    )
    return first, second


@njit(cache=True)
def _segment_distance(p0, p1, q0, q1) -> float:  # pragma: no cover - compiled
    """Shortest distance between segments p0 -> p1 and q0 -> q1 (clamped closest points)."""
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    rx, ry, rz = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    b = d1x * d2x + d1y * d2y + d1z * d2z
    c = d2x * d2x + d2y * d2y + d2z * d2z
    d = d1x * rx + d1y * ry + d1z * rz
    e = d2x * rx + d2y * ry + d2z * rz
    denom = a * c - b * b
    s = 0.0
    if denom > 1e-12:
        s = min(max((b * e - c * d) / denom, 0.0), 1.0)
    t = (b * s + e) / c if c > 0.0 else 0.0
    if t < 0.0:
        t = 0.0
        s = min(max(-d / a, 0.0), 1.0) if a > 0.0 else 0.0
    elif t > 1.0:
        t = 1.0
        s = min(max((b - d) / a, 0.0), 1.0) if a > 0.0 else 0.0
    x = rx + s * d1x - t * d2x
    y = ry + s * d1y - t * d2y
    z = rz + s * d1z - t * d2z
    return np.sqrt(x * x + y * y + z * z)


@njit(cache=True)
def _visibility_kernel(
    points,
    normals,
    camera,
    axis,
    first,
    second,
    cos_half,
    depth_min,
    depth_max,
    bin_rad,
    extent,
    bins,
    tolerance,
    pivot,
    tip,
    tool_radius,
):  # pragma: no cover - compiled
    """Visibility of flat points (N, 3); the two passes of the module docstring."""
    n = points.shape[0]
    distance = np.empty(n)
    key = np.full(n, -1, dtype=np.int64)
    nearest = np.full(bins * bins, np.inf)
    for k in range(n):
        ox = points[k, 0] - camera[0]
        oy = points[k, 1] - camera[1]
        oz = points[k, 2] - camera[2]
        depth = ox * axis[0] + oy * axis[1] + oz * axis[2]
        if depth < depth_min or depth > depth_max:
            continue
        dist_sq = ox * ox + oy * oy + oz * oz
        if depth * depth < cos_half * cos_half * dist_sq:
            continue
        dist = np.sqrt(dist_sq)
        u = (ox * first[0] + oy * first[1] + oz * first[2]) / depth
        w = (ox * second[0] + oy * second[1] + oz * second[2]) / depth
        bu = min(max(int((u + extent) / bin_rad), 0), bins - 1)
        bw = min(max(int((w + extent) / bin_rad), 0), bins - 1)
        key[k] = bu * bins + bw
        distance[k] = dist
        if dist < nearest[key[k]]:
            nearest[key[k]] = dist
    visible = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        if key[k] < 0:
            continue
        facing = (
            normals[k, 0] * (camera[0] - points[k, 0])
            + normals[k, 1] * (camera[1] - points[k, 1])
            + normals[k, 2] * (camera[2] - points[k, 2])
        )
        if facing <= 0.0 or distance[k] > nearest[key[k]] + tolerance:
            continue
        if _segment_distance(camera, points[k], pivot, tip) < tool_radius:
            continue
        visible[k] = True
    return visible


def camera_visibility(
    points: np.ndarray,
    normals: np.ndarray,
    camera: np.ndarray,
    axis: np.ndarray,
    tool_pivot: np.ndarray,
    tool_tip: np.ndarray,
    config: SceneConfig,
) -> np.ndarray:
    """Boolean (N,) visibility of flat points (N, 3) with normals (N, 3) from one camera."""
    first, second = _perpendicular_basis(np.asarray(axis, dtype=np.float64))
    extent = np.tan(np.deg2rad(config.fov_half_angle_deg)) * 1.001
    bins = int(np.ceil(2 * extent / config.occlusion_bin_rad)) + 1
    as_float = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    return _visibility_kernel(
        as_float(points),
        as_float(normals),
        as_float(camera),
        as_float(axis),
        first,
        second,
        float(np.cos(np.deg2rad(config.fov_half_angle_deg))),
        config.depth_min_mm,
        config.depth_max_mm,
        config.occlusion_bin_rad,
        float(extent),
        bins,
        config.occlusion_tolerance_mm,
        as_float(tool_pivot),
        as_float(tool_tip),
        config.tool_radius_mm,
    )


def _footprint_window(
    points_mm: np.ndarray, camera: np.ndarray, axis: np.ndarray, config: SceneConfig
) -> tuple[slice, slice]:
    """Rows and columns of a regular tissue grid that the camera's cone can reach.

    The cone's lines of sight lean at most (axis tilt + half angle) from the vertical, so
    down to the lowest tissue point they stay within a horizontal radius of the camera.
    """
    x_cols, y_rows = points_mm[0, :, 0], points_mm[:, 0, 1]
    tilt = np.arccos(np.clip(-axis[2], -1.0, 1.0))
    lean = tilt + np.deg2rad(config.fov_half_angle_deg)
    if lean >= np.deg2rad(89.0):
        return slice(None), slice(None)
    drop = camera[2] - float(points_mm[..., 2].min())
    reach = max(drop, 0.0) * np.tan(lean) + config.pitch_mm
    cols = slice(
        int(np.searchsorted(x_cols, camera[0] - reach, side="left")),
        int(np.searchsorted(x_cols, camera[0] + reach, side="right")),
    )
    rows = slice(
        int(np.searchsorted(y_rows, camera[1] - reach, side="left")),
        int(np.searchsorted(y_rows, camera[1] + reach, side="right")),
    )
    return rows, cols


def _is_regular_grid(points_mm: np.ndarray) -> bool:
    """x constant down columns and increasing along them; y likewise along rows."""
    x, y = points_mm[..., 0], points_mm[..., 1]
    return (
        points_mm.ndim == 3
        and bool(np.all(x == x[0]))
        and bool(np.all(y == y[:, :1]))
        and bool(np.all(np.diff(x[0]) > 0))
        and bool(np.all(np.diff(y[:, 0]) > 0))
    )


def visibility_masks(
    points_mm: np.ndarray,
    normals: np.ndarray,
    camera_positions_mm: np.ndarray,
    camera_axes: np.ndarray,
    tool_pivot_mm: np.ndarray,
    tool_tip_mm: np.ndarray,
    config: SceneConfig,
    regular_grid: bool | None = None,
) -> np.ndarray:
    """(n_cameras, rows, cols) visibility of the tissue grid from every camera.

    On a regular grid (the scene's tissue: x along columns, y along rows, as checked
    unless ``regular_grid`` says so) each camera only examines the window of the grid
    its cone can reach; the result is the same as examining every point.
    """
    shape = points_mm.shape[:2]
    if regular_grid is None:
        regular_grid = _is_regular_grid(points_mm)
    points_mm = np.ascontiguousarray(points_mm, dtype=np.float64)
    normals = np.ascontiguousarray(normals, dtype=np.float64)
    masks = np.zeros((len(camera_positions_mm), *shape), dtype=bool)
    for k, (camera, axis) in enumerate(zip(camera_positions_mm, camera_axes, strict=True)):
        if regular_grid:
            rows, cols = _footprint_window(points_mm, camera, axis, config)
        else:
            rows, cols = slice(None), slice(None)
        window_points = points_mm[rows, cols]
        if window_points.size == 0:
            continue
        window_shape = window_points.shape[:2]
        seen = camera_visibility(
            window_points.reshape(-1, 3),
            normals[rows, cols].reshape(-1, 3),
            camera,
            axis,
            tool_pivot_mm,
            tool_tip_mm,
            config,
        )
        masks[k, rows, cols] = seen.reshape(window_shape)
    return masks
