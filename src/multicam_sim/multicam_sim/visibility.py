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
def _segment_distance(d1x, d1y, d1z, rx, ry, rz, d2x, d2y, d2z) -> float:  # pragma: no cover
    """Shortest distance between segments p0 -> p0 + d1 and q0 -> q0 + d2 (clamped closest
    points), given r = p0 - q0."""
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


# The tool test skips the exact segment distance where a lower bound already exceeds the
# radius by this relative and absolute margin (mm), far above any rounding of either.
_CULL_MARGIN = 1e-7
# A depth-buffer bin index from products with reciprocals is off the one from the divisions
# by at most ~1e-15 x bins; within this distance of a bin edge the divisions decide.
_BIN_EDGE = 1e-6


@njit(cache=True)
def _bin(numerator, depth, inverse_depth, extent, bin_rad, inverse_bin, bins):  # pragma: no cover
    """min(max(int((numerator / depth + extent) / bin_rad), 0), bins - 1), with products by
    reciprocals where they give the same integer (away from a bin edge)."""
    q = (numerator * inverse_depth + extent) * inverse_bin
    return _bin_of(q, numerator, depth, extent, bin_rad, bins)


@njit(cache=True)
def _bin_of(q, numerator, depth, extent, bin_rad, bins):  # pragma: no cover - compiled
    """The bin of _bin from its fast quotient q, dividing where q is close to a bin edge."""
    if abs(q - np.rint(q)) < _BIN_EDGE:
        q = (numerator / depth + extent) / bin_rad
    return min(max(int(q), 0), bins - 1)


@njit(cache=True, error_model="numpy")
def _row_geometry(
    ox, oy, oz, n, axis, first, second, extent, inverse_bin, bins, depth, dist_sq, cell, edge
):  # pragma: no cover - compiled
    """Depth, squared distance and the depth-buffer cell from the fast bin quotients (see
    _bin) of n offsets from the camera, and whether a quotient is close to a bin edge (then
    the caller divides); branch-free, so that the compiler vectorises it (a zero depth
    gives inf here, and the caller raises as a division would)."""
    top = bins - 0.5  # clipping q first keeps the int conversion defined; same bins
    for i in range(n):
        d = ox[i] * axis[0] + oy[i] * axis[1] + oz[i] * axis[2]
        depth[i] = d
        dist_sq[i] = ox[i] * ox[i] + oy[i] * oy[i] + oz[i] * oz[i]
        inverse_depth = 1.0 / d
        u = ox[i] * first[0] + oy[i] * first[1] + oz[i] * first[2]
        w = ox[i] * second[0] + oy[i] * second[1] + oz[i] * second[2]
        qu = (u * inverse_depth + extent) * inverse_bin
        qw = (w * inverse_depth + extent) * inverse_bin
        edge[i] = (abs(qu - np.rint(qu)) < _BIN_EDGE) | (abs(qw - np.rint(qw)) < _BIN_EDGE)
        bu = np.int32(min(max(qu, 0.0), top))
        bw = np.int32(min(max(qw, 0.0), top))
        cell[i] = bu * np.int32(bins) + bw


@njit(cache=True)
def _window_visibility(
    points, normals, r0, r1, c0, c1, camera, axis, first, second, cone, tool, key, nearest_sq, out
):  # pragma: no cover - compiled
    """Visibility of the grid window [r0, r1) x [c0, c1) of points (rows, cols, 3) from one
    camera into out (rows, cols): the two passes of the module docstring. cone is
    (cos_half, depth_min, depth_max, bin_rad, extent, bins, tolerance), tool (pivot, tip,
    radius); key (>= window size) and nearest_sq (bins * bins) are scratch.

    The depth buffer keeps squared distances (the square root is monotonic, so the nearest
    is the same). The tool test is exact (the segment distance), but it is skipped where the
    distance between the *lines* through the two segments, a lower bound of theirs, already
    clears the radius: |d1 . m| / (|d1| |d2|) with m = (camera - pivot) x (tip - pivot).
    """
    cos_half, depth_min, depth_max, bin_rad, extent, bins, tolerance = cone
    pivot, tip, tool_radius = tool
    width = c1 - c0
    nearest_sq[:] = np.inf
    inverse_bin = 1.0 / bin_rad
    cos_sq = cos_half * cos_half
    cx, cy, cz = camera[0], camera[1], camera[2]
    ox, oy, oz = np.empty(width), np.empty(width), np.empty(width)
    depth, dist_sq = np.empty(width), np.empty(width)
    cells, edge = np.empty(width, dtype=np.int32), np.empty(width, dtype=np.bool_)
    for r in range(r0, r1):
        row = (r - r0) * width
        for i in range(width):
            ox[i] = points[r, c0 + i, 0] - cx
            oy[i] = points[r, c0 + i, 1] - cy
            oz[i] = points[r, c0 + i, 2] - cz
        _row_geometry(
            ox,
            oy,
            oz,
            width,
            axis,
            first,
            second,
            extent,
            inverse_bin,
            bins,
            depth,
            dist_sq,
            cells,
            edge,
        )
        for i in range(width):
            key[row + i] = -1
            d = depth[i]
            if d < depth_min or d > depth_max or d * d < cos_sq * dist_sq[i]:
                continue
            if d == 0.0:
                raise ZeroDivisionError("a tissue point lies at the camera")
            cell = cells[i]
            if edge[i]:
                u = ox[i] * first[0] + oy[i] * first[1] + oz[i] * first[2]
                w = ox[i] * second[0] + oy[i] * second[1] + oz[i] * second[2]
                cell = _bin(u, d, 1.0 / d, extent, bin_rad, inverse_bin, bins) * bins + _bin(
                    w, d, 1.0 / d, extent, bin_rad, inverse_bin, bins
                )
            key[row + i] = cell
            if dist_sq[i] < nearest_sq[cell]:
                nearest_sq[cell] = dist_sq[i]
    nearest = nearest_sq  # from here on the distances themselves (sqrt of the minimum)
    for cell in range(nearest.shape[0]):
        nearest[cell] = np.sqrt(nearest_sq[cell])
    rx, ry, rz = cx - pivot[0], cy - pivot[1], cz - pivot[2]
    d2x, d2y, d2z = tip[0] - pivot[0], tip[1] - pivot[1], tip[2] - pivot[2]
    mx, my, mz = ry * d2z - rz * d2y, rz * d2x - rx * d2z, rx * d2y - ry * d2x
    safe = tool_radius * (1.0 + _CULL_MARGIN) + _CULL_MARGIN
    bound_sq = safe * safe * (d2x * d2x + d2y * d2y + d2z * d2z)
    for r in range(r0, r1):
        row = (r - r0) * width - c0
        for col in range(c0, c1):
            cell = key[row + col]
            if cell < 0:
                continue
            px, py, pz = points[r, col, 0], points[r, col, 1], points[r, col, 2]
            d1x, d1y, d1z = px - cx, py - cy, pz - cz
            dist_sq = d1x * d1x + d1y * d1y + d1z * d1z
            if np.sqrt(dist_sq) > nearest[cell] + tolerance:
                continue
            facing = (
                normals[r, col, 0] * (cx - px)
                + normals[r, col, 1] * (cy - py)
                + normals[r, col, 2] * (cz - pz)
            )
            if facing <= 0.0:
                continue
            lever = d1x * mx + d1y * my + d1z * mz
            if lever * lever <= bound_sq * dist_sq:
                gap = _segment_distance(d1x, d1y, d1z, rx, ry, rz, d2x, d2y, d2z)
                if gap < tool_radius:
                    continue
            out[r, col] = True


@njit(cache=True)
def _footprint_window(
    points, camera, axis, lowest, half_angle_rad, pitch
):  # pragma: no cover - compiled
    """Rows [r0, r1) and columns [c0, c1) of a regular tissue grid the camera's cone can
    reach.

    The cone's lines of sight lean at most (axis tilt + half angle) from the vertical, so
    down to the lowest tissue point they stay within a horizontal radius of the camera.
    """
    rows, cols = points.shape[0], points.shape[1]
    tilt = np.arccos(min(max(-axis[2], -1.0), 1.0))
    lean = tilt + half_angle_rad
    if lean >= np.deg2rad(89.0):
        return 0, rows, 0, cols
    reach = max(camera[2] - lowest, 0.0) * np.tan(lean) + pitch
    x_cols, y_rows = points[0, :, 0], points[:, 0, 1]
    return (
        np.searchsorted(y_rows, camera[1] - reach, side="left"),
        np.searchsorted(y_rows, camera[1] + reach, side="right"),
        np.searchsorted(x_cols, camera[0] - reach, side="left"),
        np.searchsorted(x_cols, camera[0] + reach, side="right"),
    )


@njit(cache=True)
def _masks_kernel(
    points, normals, cameras, axes, firsts, seconds, windowed, half_angle_rad, pitch, cone, tool
):  # pragma: no cover - compiled
    """(n_cameras, rows, cols) visibility of a grid of points, camera after camera."""
    rows, cols = points.shape[0], points.shape[1]
    masks = np.zeros((cameras.shape[0], rows, cols), dtype=np.bool_)
    key = np.empty(rows * cols, dtype=np.int32)
    bins = cone[5]
    nearest_sq = np.empty(bins * bins)
    lowest = np.inf
    if windowed:
        for r in range(rows):
            for c in range(cols):
                lowest = min(lowest, points[r, c, 2])
    for k in range(cameras.shape[0]):
        r0, r1, c0, c1 = 0, rows, 0, cols
        if windowed:
            r0, r1, c0, c1 = _footprint_window(
                points, cameras[k], axes[k], lowest, half_angle_rad, pitch
            )
        if r1 <= r0 or c1 <= c0:
            continue
        _window_visibility(
            points,
            normals,
            r0,
            r1,
            c0,
            c1,
            cameras[k],
            axes[k],
            firsts[k],
            seconds[k],
            cone,
            tool,
            key,
            nearest_sq,
            masks[k],
        )
    return masks


def _cone_constants(config: SceneConfig) -> tuple[float, float, float, int]:
    """Half angle (rad), its cosine, the depth buffer's half extent and bins per axis."""
    # Looked up by identity: hashing the whole (frozen) config every frame costs more.
    known = _CONE_CONSTANTS.get(id(config))
    if known is not None and known[0] is config:
        return known[1]
    extent = np.tan(np.deg2rad(config.fov_half_angle_deg)) * 1.001
    bins = int(np.ceil(2 * extent / config.occlusion_bin_rad)) + 1
    cos_half = float(np.cos(np.deg2rad(config.fov_half_angle_deg)))
    constants = float(np.deg2rad(config.fov_half_angle_deg)), cos_half, float(extent), bins
    if len(_CONE_CONSTANTS) >= 16:
        _CONE_CONSTANTS.clear()
    _CONE_CONSTANTS[id(config)] = (config, constants)
    return constants


_CONE_CONSTANTS: dict[int, tuple[SceneConfig, tuple[float, float, float, int]]] = {}


def camera_bases(axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(firsts, seconds), each (n, 3): two unit vectors spanning the plane perpendicular to
    each of n unit optical axes (the depth buffer's tangent plane), as the masks use them.
    A caller that asks for the masks of the same axes many times can compute them once."""
    bases = [_perpendicular_basis(axis) for axis in np.asarray(axes, dtype=np.float64)]
    firsts = np.array([first for first, _ in bases]).reshape(-1, 3)
    seconds = np.array([second for _, second in bases]).reshape(-1, 3)
    return firsts, seconds


def _grid_masks(
    points: np.ndarray,
    normals: np.ndarray,
    cameras: np.ndarray,
    axes: np.ndarray,
    tool_pivot: np.ndarray,
    tool_tip: np.ndarray,
    config: SceneConfig,
    windowed: bool,
    bases: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    as_float = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
    cameras, axes = as_float(cameras).reshape(-1, 3), as_float(axes).reshape(-1, 3)
    firsts, seconds = camera_bases(axes) if bases is None else bases
    firsts, seconds = as_float(firsts).reshape(-1, 3), as_float(seconds).reshape(-1, 3)
    half_angle, cos_half, extent, bins = _cone_constants(config)
    cone = (
        cos_half,
        float(config.depth_min_mm),
        float(config.depth_max_mm),
        float(config.occlusion_bin_rad),
        extent,
        bins,
        float(config.occlusion_tolerance_mm),
    )
    tool = (as_float(tool_pivot), as_float(tool_tip), float(config.tool_radius_mm))
    return _masks_kernel(
        as_float(points),
        as_float(normals),
        cameras,
        axes,
        firsts,
        seconds,
        windowed,
        half_angle,
        float(config.pitch_mm),
        cone,
        tool,
    )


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
    n = len(points)
    masks = _grid_masks(
        np.reshape(points, (1, n, 3)),
        np.reshape(normals, (1, n, 3)),
        camera,
        axis,
        tool_pivot,
        tool_tip,
        config,
        windowed=False,
    )
    return masks[0, 0]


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
    bases: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """(n_cameras, rows, cols) visibility of the tissue grid from every camera.

    On a regular grid (the scene's tissue: x along columns, y along rows, as checked
    unless ``regular_grid`` says so) each camera only examines the window of the grid
    its cone can reach; the result is the same as examining every point. ``bases`` are
    the axes' :func:`camera_bases`, computed here when not given.
    """
    if regular_grid is None:
        regular_grid = _is_regular_grid(points_mm)
    return _grid_masks(
        points_mm,
        normals,
        camera_positions_mm,
        camera_axes,
        tool_pivot_mm,
        tool_tip_mm,
        config,
        windowed=bool(regular_grid),
        bases=bases,
    )
