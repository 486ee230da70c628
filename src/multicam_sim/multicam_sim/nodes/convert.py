"""Message <-> numpy conversions for the multicam graph (no sensor_msgs_py on PyPI).

Units follow REP 103: every message is SI (metres, seconds); the core is in millimetres
and frames. Times are sim time derived from the frame index, ``stamp = frame / fps``, and
:func:`frame_from_stamp` inverts :func:`stamp_from_frame` exactly.

============================  ========================================  =====================
message                       numpy side                                helpers (to / from)
============================  ========================================  =====================
sensor_msgs/PointCloud2       (H, W) :data:`CLOUD_DTYPE` array: x, y,   ``cloud_*``,
                              z (m), n_views, tool_weight, staleness    ``tissue_cloud``,
                              (0..1), all float32                       ``cloud_channels``
sensor_msgs/Image rgb8        (H, W, 3) uint8                           ``image_*``
geometry_msgs/PoseArray       positions (N, 3) m, optical axes (N, 3)   ``poses_*``
geometry_msgs/PoseStamped     position (3,) m, x axis (3,)              ``pose_*``
geometry_msgs/PointStamped    (x, y[, z]) m                             ``point_*``
geometry_msgs/Vector3Stamped  (dx, dy[, dz]) m                          ``vector_*``
sensor_msgs/JointState        dict name -> value (``position``)         ``named_values_*``
============================  ========================================  =====================

A pose's orientation is the shortest rotation taking the frame's +z axis (cameras: the
optical axis, as in a REP 105 ``*_optical`` frame) or +x axis (the tool: along the shaft,
pivot to tip) onto the given direction.

Malformed messages raise :class:`ConversionError` naming what is wrong.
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

from multicam_sim import topics
from multicam_sim.cameras import quantise_mm

NANOSECONDS_PER_SECOND = 1_000_000_000

CLOUD_DTYPE = np.dtype([(name, np.float32) for name in topics.TISSUE_FIELDS])
"""The tissue cloud's point layout: six float32 fields, 24 bytes a point."""


class ConversionError(ValueError):
    """A message does not have the layout the multicam graph expects."""


# --- time -------------------------------------------------------------------------------


def stamp_from_frame(frame: int, fps: float) -> Time:
    """Sim time of ``frame``: ``frame / fps`` seconds, rounded to the nanosecond."""
    if frame < 0:
        raise ConversionError(f"frame index must be >= 0, got {frame}")
    total_ns = round(frame * NANOSECONDS_PER_SECOND / fps)
    seconds, nanoseconds = divmod(total_ns, NANOSECONDS_PER_SECOND)
    return Time(sec=int(seconds), nanosec=int(nanoseconds))


def stamp_nanoseconds(stamp: Time) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * NANOSECONDS_PER_SECOND + int(stamp.nanosec)


def frame_from_stamp(stamp: Time, fps: float) -> int:
    """The frame index whose sim time is ``stamp`` (inverse of :func:`stamp_from_frame`)."""
    return round(stamp_nanoseconds(stamp) * fps / NANOSECONDS_PER_SECOND)


def header(frame: int, fps: float, frame_id: str) -> Header:
    """A header stamped with the sim time of ``frame``."""
    return Header(stamp=stamp_from_frame(frame, fps), frame_id=frame_id)


# --- tissue cloud -------------------------------------------------------------------------


def make_cloud(
    points_m: np.ndarray,
    n_views: np.ndarray,
    tool_weight: np.ndarray,
    staleness: np.ndarray,
) -> np.ndarray:
    """Pack the per-point arrays of a (H, W) grid into a :data:`CLOUD_DTYPE` array.

    Args:
        points_m: (H, W, 3) positions in metres.
        n_views: (H, W) number of cameras seeing each point.
        tool_weight: (H, W) tool weighting in [0, 1] (the B channel / 255).
        staleness: (H, W) staleness in [0, 1] (the G channel / 255).
    """
    points_m = np.asarray(points_m)
    if points_m.ndim != 3 or points_m.shape[2] != 3:
        raise ConversionError(f"points must be (H, W, 3), got {points_m.shape}")
    cloud = np.empty(points_m.shape[:2], dtype=CLOUD_DTYPE)
    cloud["x"] = points_m[..., 0]
    cloud["y"] = points_m[..., 1]
    cloud["z"] = points_m[..., 2]
    cloud["n_views"] = n_views
    cloud["tool_weight"] = tool_weight
    cloud["staleness"] = staleness
    return cloud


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


def cloud_from_message(message: PointCloud2) -> np.ndarray:
    """The (H, W) :data:`CLOUD_DTYPE` array of a tissue PointCloud2.

    Raises:
        ConversionError: the fields, byte order or sizes are not the tissue cloud's.
    """
    names = tuple(field.name for field in message.fields)
    if names != CLOUD_DTYPE.names:
        raise ConversionError(f"cloud fields must be {CLOUD_DTYPE.names}, got {names}")
    for field in message.fields:
        if (
            field.datatype != PointField.FLOAT32
            or field.offset != CLOUD_DTYPE.fields[field.name][1]
        ):
            raise ConversionError(
                f"cloud field {field.name!r} must be float32 at its packed offset"
            )
    if message.is_bigendian or message.point_step != CLOUD_DTYPE.itemsize:
        raise ConversionError("cloud must be little-endian with 24-byte points")
    expected = message.height * message.width * CLOUD_DTYPE.itemsize
    if len(message.data) != expected or message.row_step != message.width * CLOUD_DTYPE.itemsize:
        raise ConversionError(f"cloud data holds {len(message.data)} bytes, expected {expected}")
    return np.frombuffer(_as_bytes(message.data), dtype=CLOUD_DTYPE).reshape(
        message.height, message.width
    )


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


def image_from_message(message: Image) -> np.ndarray:
    """The (H, W, 3) uint8 array of an rgb8 Image (a read-only view of its data)."""
    if message.encoding != "rgb8":
        raise ConversionError(f"image encoding must be rgb8, got {message.encoding!r}")
    if message.step != 3 * message.width or len(message.data) != message.step * message.height:
        raise ConversionError(
            f"rgb8 image {message.height}x{message.width} has step {message.step} and "
            f"{len(message.data)} bytes"
        )
    return np.frombuffer(_as_bytes(message.data), dtype=np.uint8).reshape(
        message.height, message.width, 3
    )


def _as_bytes(data: object) -> bytes | memoryview:
    # rclpy hands uint8[] fields over as array.array('B') or bytes; both support the
    # buffer protocol, a list (a message built by hand) does not.
    if isinstance(data, list):
        return bytes(data)
    return memoryview(data)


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


def rotate_axis(quaternion: Quaternion, reference: Sequence[float]) -> np.ndarray:
    """The direction that ``quaternion`` takes unit vector ``reference`` to."""
    u = np.array([quaternion.x, quaternion.y, quaternion.z])
    v = np.asarray(reference, dtype=np.float64)
    w = quaternion.w
    return 2.0 * np.dot(u, v) * u + (w * w - np.dot(u, u)) * v + 2.0 * w * np.cross(u, v)


Z_AXIS = (0.0, 0.0, 1.0)
X_AXIS = (1.0, 0.0, 0.0)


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


def poses_from_message(message: PoseArray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) in metres and optical axes (N, 3) of a camera PoseArray."""
    axes = np.array([rotate_axis(p.orientation, Z_AXIS) for p in message.poses])
    return positions_from_poses(message), axes.reshape(-1, 3)


def positions_from_poses(message: PoseArray) -> np.ndarray:
    """Positions (N, 3) in metres of a camera PoseArray (no axes: what most readers need)."""
    positions = np.array([[p.position.x, p.position.y, p.position.z] for p in message.poses])
    return positions.reshape(-1, 3)


def pose_to_message(
    position_m: Sequence[float], x_axis: Sequence[float], header_: Header
) -> PoseStamped:
    """A PoseStamped at ``position_m`` whose +x axis points along ``x_axis``."""
    return PoseStamped(header=header_, pose=_pose(position_m, x_axis, X_AXIS))


def pose_from_message(message: PoseStamped) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) in metres and +x axis direction (3,) of a PoseStamped."""
    p = message.pose.position
    return np.array([p.x, p.y, p.z]), rotate_axis(message.pose.orientation, X_AXIS)


# --- points and vectors -------------------------------------------------------------------


def point_to_message(xyz_m: Sequence[float], header_: Header) -> PointStamped:
    """A PointStamped from (x, y) or (x, y, z) in metres (z defaults to 0)."""
    x, y, z = _three(xyz_m, "point")
    return PointStamped(header=header_, point=Point(x=x, y=y, z=z))


def point_from_message(message: PointStamped) -> np.ndarray:
    """(x, y, z) in metres of a PointStamped."""
    return np.array([message.point.x, message.point.y, message.point.z])


def vector_to_message(xyz_m: Sequence[float], header_: Header) -> Vector3Stamped:
    """A Vector3Stamped from (dx, dy) or (dx, dy, dz) in metres (dz defaults to 0)."""
    message = Vector3Stamped(header=header_)
    message.vector.x, message.vector.y, message.vector.z = _three(xyz_m, "vector")
    return message


def vector_from_message(message: Vector3Stamped) -> np.ndarray:
    """(dx, dy, dz) in metres of a Vector3Stamped."""
    return np.array([message.vector.x, message.vector.y, message.vector.z])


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


def named_values_from_message(message: JointState) -> dict[str, float]:
    """The dict name -> value of a JointState made by :func:`named_values_to_message`."""
    if len(message.name) != len(message.position):
        raise ConversionError(
            f"{len(message.name)} names but {len(message.position)} values in named-values message"
        )
    return dict(zip(message.name, (float(v) for v in message.position), strict=True))


# --- the tissue cloud of a simulated frame ------------------------------------------------


def tissue_cloud(points_mm: np.ndarray, n_views: np.ndarray, state: np.ndarray) -> np.ndarray:
    """The tissue cloud of a frame: points in metres, n_views, B / 255 and G / 255.

    :func:`cloud_channels` recovers ``n_views`` and the uint8 B and G channels exactly
    (a float32 holds k / 255 to far better than half a step of 1 / 255).
    """
    state = np.asarray(state)
    return make_cloud(
        (np.asarray(points_mm) / 1000.0).astype(np.float32),
        n_views,
        state[..., 2].astype(np.float32) / np.float32(255.0),
        state[..., 1].astype(np.float32) / np.float32(255.0),
    )


def cloud_channels(cloud: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(n_views, tool_weight_u8, staleness_u8)`` uint8 (H, W) arrays of a tissue cloud."""
    n_views = np.rint(cloud["n_views"]).astype(np.uint8)
    tool_weight = np.rint(cloud["tool_weight"] * np.float32(255.0)).astype(np.uint8)
    staleness = np.rint(cloud["staleness"] * np.float32(255.0)).astype(np.uint8)
    return n_views, tool_weight, staleness


def wall_mm_from_poses(positions_m: np.ndarray) -> np.ndarray:
    """(N, 2) wall coordinates in mm from camera positions (N, 3) in metres (x, y exact)."""
    return quantise_mm(np.asarray(positions_m, dtype=np.float64)[:, :2] * 1000.0)
