"""Building the graph's messages from numpy (rclpy's classes; no sensor_msgs_py on PyPI).

The readers (message -> numpy) are :mod:`multicam_common.messages`, shared with the bag
reader; they are named here too, so that a node has both directions in ``convert``.

============================  ========================================  =====================
message                       numpy side                                builder
============================  ========================================  =====================
std_msgs/Header               frame index, fps, frame_id                ``header``
sensor_msgs/PointCloud2       (H, W) :data:`CLOUD_DTYPE` array          ``cloud_to_message``
sensor_msgs/Image rgb8        (H, W, 3) uint8                           ``image_to_message``
geometry_msgs/PoseArray       positions (N, 3) m, optical axes (N, 3)   ``poses_to_message``
geometry_msgs/PoseStamped     position (3,) m, x axis (3,)              ``pose_to_message``
geometry_msgs/PointStamped    (x, y[, z]) m                             ``point_to_message``
geometry_msgs/Vector3Stamped  (dx, dy[, dz]) m                          ``vector_to_message``
sensor_msgs/JointState        dict name -> value (``position``)         ``named_values_*``
============================  ========================================  =====================

A pose's orientation is the shortest rotation taking the frame's +z axis (cameras: the
optical axis, as in a REP 105 ``*_optical`` frame) or +x axis (the tool: along the shaft,
pivot to tip) onto the given direction.

Malformed input raises :class:`ConversionError` naming what is wrong.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import (
    Point,
    PointStamped,
    Pose,
    PoseArray,
    PoseStamped,
    Quaternion,
    Vector3Stamped,
)
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField
from std_msgs.msg import Header

from multicam_common.messages import (
    CLOUD_DTYPE,
    X_AXIS,
    Z_AXIS,
    ConversionError,
    cloud_channels,
    cloud_from_message,
    frame_from_stamp,
    image_from_message,
    make_cloud,
    named_values_from_message,
    point_from_message,
    pose_from_message,
    poses_from_message,
    positions_from_poses,
    rotate_axis,
    stamp_nanoseconds,
    tissue_cloud,
    vector_from_message,
    wall_mm_from_poses,
)
from multicam_common.units import NANOSECONDS_PER_SECOND

__all__ = [  # the builders, and the readers nodes use (multicam_common.messages)
    "CLOUD_DTYPE",
    "ConversionError",
    "cloud_channels",
    "cloud_from_message",
    "cloud_to_message",
    "frame_from_stamp",
    "header",
    "image_from_message",
    "image_to_message",
    "make_cloud",
    "named_values_from_message",
    "named_values_to_message",
    "point_from_message",
    "point_to_message",
    "pose_from_message",
    "pose_to_message",
    "poses_from_message",
    "poses_to_message",
    "positions_from_poses",
    "quaternion_from_axes",
    "rotate_axis",
    "stamp_from_frame",
    "stamp_nanoseconds",
    "tissue_cloud",
    "vector_from_message",
    "vector_to_message",
    "wall_mm_from_poses",
]


# --- time -------------------------------------------------------------------------------


def stamp_from_frame(frame: int, fps: float) -> Time:
    """Sim time of ``frame``: ``frame / fps`` seconds, rounded to the nanosecond."""
    if frame < 0:
        raise ConversionError(f"frame index must be >= 0, got {frame}")
    total_ns = round(frame * NANOSECONDS_PER_SECOND / fps)
    seconds, nanoseconds = divmod(total_ns, NANOSECONDS_PER_SECOND)
    return Time(sec=int(seconds), nanosec=int(nanoseconds))


def header(frame: int, fps: float, frame_id: str) -> Header:
    """A header stamped with the sim time of ``frame``."""
    return Header(stamp=stamp_from_frame(frame, fps), frame_id=frame_id)


# --- tissue cloud -------------------------------------------------------------------------


def cloud_to_message(cloud: np.ndarray, header_: Header) -> PointCloud2:
    """An organised PointCloud2 (height H, width W) from a :data:`CLOUD_DTYPE` array."""
    if cloud.dtype != CLOUD_DTYPE or cloud.ndim != 2:
        raise ConversionError(
            f"cloud must be a 2-D array of dtype {CLOUD_DTYPE}, got {cloud.ndim}-D {cloud.dtype}"
        )
    height, width = cloud.shape
    fields = [
        PointField(
            name=name, offset=CLOUD_DTYPE.fields[name][1], datatype=PointField.FLOAT32, count=1
        )
        for name in CLOUD_DTYPE.names
    ]
    message = PointCloud2(
        header=header_,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=CLOUD_DTYPE.itemsize,
        row_step=CLOUD_DTYPE.itemsize * width,
        is_dense=True,
    )
    message.data = np.ascontiguousarray(cloud).tobytes()
    return message


# --- state image --------------------------------------------------------------------------


def image_to_message(rgb: np.ndarray, header_: Header) -> Image:
    """An rgb8 Image from an (H, W, 3) uint8 array."""
    rgb = np.asarray(rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ConversionError(f"image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    height, width = rgb.shape[:2]
    message = Image(
        header=header_, height=height, width=width, encoding="rgb8", is_bigendian=0, step=3 * width
    )
    message.data = np.ascontiguousarray(rgb).tobytes()
    return message


# --- poses --------------------------------------------------------------------------------


def quaternion_from_axes(reference: Sequence[float], direction: Sequence[float]) -> Quaternion:
    """The shortest rotation taking unit vector ``reference`` onto ``direction``."""
    a = np.asarray(reference, dtype=np.float64)
    b = np.asarray(direction, dtype=np.float64)
    norm = np.linalg.norm(b)
    if not np.isfinite(norm) or norm == 0:
        raise ConversionError(f"direction must be a finite non-zero vector, got {direction}")
    b = b / norm
    cross = _cross(a, b)
    w = 1.0 + float(np.dot(a, b))
    if w < 1e-12:  # opposite: turn half a revolution about any axis orthogonal to a
        orthogonal = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(orthogonal) < 1e-6:
            orthogonal = np.cross(a, [0.0, 1.0, 0.0])
        cross, w = orthogonal / np.linalg.norm(orthogonal), 0.0
    q = np.array([cross[0], cross[1], cross[2], w])
    q /= np.linalg.norm(q)
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _cross(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """``np.cross`` of two 3-vectors in plain floats: the same products and differences,
    in the same order (so the same bits), without numpy's overhead on three elements."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return (a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0)


def _pose(
    position_m: Sequence[float], direction: Sequence[float], reference: Sequence[float]
) -> Pose:
    x, y, z = (float(value) for value in position_m)
    return Pose(
        position=Point(x=x, y=y, z=z), orientation=quaternion_from_axes(reference, direction)
    )


def poses_to_message(positions_m: np.ndarray, axes: np.ndarray, header_: Header) -> PoseArray:
    """A PoseArray of cameras: positions (N, 3) in metres, optical axes (N, 3) on +z."""
    positions_m = np.asarray(positions_m, dtype=np.float64)
    axes = np.asarray(axes, dtype=np.float64)
    if positions_m.shape != axes.shape or positions_m.ndim != 2 or positions_m.shape[1] != 3:
        raise ConversionError(f"positions {positions_m.shape} and axes {axes.shape} must be (N, 3)")
    return PoseArray(
        header=header_, poses=[_pose(p, a, Z_AXIS) for p, a in zip(positions_m, axes, strict=True)]
    )


def pose_to_message(
    position_m: Sequence[float], x_axis: Sequence[float], header_: Header
) -> PoseStamped:
    """A PoseStamped at ``position_m`` whose +x axis points along ``x_axis``."""
    return PoseStamped(header=header_, pose=_pose(position_m, x_axis, X_AXIS))


# --- points and vectors -------------------------------------------------------------------


def point_to_message(xyz_m: Sequence[float], header_: Header) -> PointStamped:
    """A PointStamped from (x, y) or (x, y, z) in metres (z defaults to 0)."""
    x, y, z = _three(xyz_m, "point")
    return PointStamped(header=header_, point=Point(x=x, y=y, z=z))


def vector_to_message(xyz_m: Sequence[float], header_: Header) -> Vector3Stamped:
    """A Vector3Stamped from (dx, dy) or (dx, dy, dz) in metres (dz defaults to 0)."""
    message = Vector3Stamped(header=header_)
    message.vector.x, message.vector.y, message.vector.z = _three(xyz_m, "vector")
    return message


def _three(values: Sequence[float], what: str) -> tuple[float, float, float]:
    values = [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]
    if len(values) == 2:
        values.append(0.0)
    if len(values) != 3:
        raise ConversionError(f"a {what} needs 2 or 3 components, got {len(values)}")
    return values[0], values[1], values[2]


# --- named values (metrics, reward) -------------------------------------------------------


def named_values_to_message(values: Mapping[str, float], header_: Header) -> JointState:
    """A JointState carrying ``name[i]`` = ``position[i]``: self-describing and plottable.

    JointState is the one stock message that pairs names with float64 values, so
    ``ros2 topic echo``, PlotJuggler and Foxglove plot each metric by name.
    """
    return JointState(
        header=header_, name=list(values), position=[float(v) for v in values.values()]
    )
