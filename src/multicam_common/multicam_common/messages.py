"""Reading the graph's messages into numpy: one implementation for rclpy and for rosbags.

A message here is anything with the ROS fields: an rclpy message a node receives or a
rosbags message deserialised from a bag (``uint8[]`` data is an ``array.array``, bytes
or a numpy array; all work). No rclpy import, so offline evaluation reads a bag without
a ROS install. Building messages (which needs rclpy's classes) is
:mod:`multicam_common.ros.convert`. Docs: docs/ros_graph.md.

Units follow REP 103: every message is SI (metres, seconds); the core is in millimetres
and frames. Times are sim time derived from the frame index, ``stamp = frame / fps``, and
:func:`frame_from_stamp` inverts ``convert.stamp_from_frame`` exactly.

============================  ========================================  =====================
message                       numpy side                                readers
============================  ========================================  =====================
std_msgs/Header stamp         frame index                               ``frame_from_stamp``
sensor_msgs/PointCloud2       (H, W) :data:`CLOUD_DTYPE` array          ``cloud_from_message``,
                                                                        ``cloud_channels``
sensor_msgs/Image rgb8        (H, W, 3) uint8                           ``image_from_message``
geometry_msgs/PoseArray       positions (N, 3) m, optical axes (N, 3)   ``poses_from_message``,
                                                                        ``positions_from_poses``
geometry_msgs/PoseStamped     position (3,) m, x axis (3,)              ``pose_from_message``
geometry_msgs/PointStamped    (x, y, z) m                               ``point_from_message``
geometry_msgs/Vector3Stamped  (dx, dy, dz) m                            ``vector_from_message``
sensor_msgs/JointState        dict name -> value (``position``)         ``named_values_*``
============================  ========================================  =====================

Malformed messages raise :class:`ConversionError` naming what is wrong.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from multicam_common import topics
from multicam_common.errors import MulticamError
from multicam_common.units import MM_PER_M, NANOSECONDS_PER_SECOND, quantise_mm

CLOUD_DTYPE = np.dtype([(name, np.float32) for name in topics.TISSUE_FIELDS])
"""The tissue cloud's point layout: six float32 fields, 24 bytes a point."""

POINT_FIELD_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
Z_AXIS = (0.0, 0.0, 1.0)  # a camera's optical axis (REP 105 *_optical frame)
X_AXIS = (1.0, 0.0, 0.0)  # the tool's shaft, pivot to tip


class ConversionError(MulticamError, ValueError):
    """A message does not have the layout the multicam graph expects."""


# --- time -------------------------------------------------------------------------------


def stamp_nanoseconds(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * NANOSECONDS_PER_SECOND + int(stamp.nanosec)


def frame_from_nanoseconds(stamp_ns: int, fps: float) -> int:
    """The frame whose sim time (ns) is ``stamp_ns``: frame = stamp x fps."""
    return round(stamp_ns * fps / NANOSECONDS_PER_SECOND)


def frame_from_stamp(stamp: Any, fps: float) -> int:
    """The frame index whose sim time is ``stamp`` (inverse of ``convert.stamp_from_frame``)."""
    return frame_from_nanoseconds(stamp_nanoseconds(stamp), fps)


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


def tissue_cloud(points_mm: np.ndarray, n_views: np.ndarray, state: np.ndarray) -> np.ndarray:
    """The tissue cloud of a frame: points in metres, n_views, B / 255 and G / 255.

    :func:`cloud_channels` recovers ``n_views`` and the uint8 B and G channels exactly
    (a float32 holds k / 255 to far better than half a step of 1 / 255).
    """
    state = np.asarray(state)
    return make_cloud(
        (np.asarray(points_mm) / MM_PER_M).astype(np.float32),
        n_views,
        state[..., 2].astype(np.float32) / np.float32(255.0),
        state[..., 1].astype(np.float32) / np.float32(255.0),
    )


def cloud_from_message(message: Any) -> np.ndarray:
    """The (H, W) :data:`CLOUD_DTYPE` array of a tissue PointCloud2.

    Raises:
        ConversionError: the fields, byte order or sizes are not the tissue cloud's.
    """
    names = tuple(field.name for field in message.fields)
    if names != CLOUD_DTYPE.names:
        raise ConversionError(f"cloud fields must be {CLOUD_DTYPE.names}, got {names}")
    for field in message.fields:
        if (
            int(field.datatype) != POINT_FIELD_FLOAT32
            or int(field.offset) != CLOUD_DTYPE.fields[field.name][1]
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
        int(message.height), int(message.width)
    )


def cloud_channels(cloud: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(n_views, tool_weight_u8, staleness_u8)`` uint8 (H, W) arrays of a tissue cloud
    (weights outside [0, 1] are clipped to it)."""
    n_views = np.rint(cloud["n_views"]).astype(np.uint8)
    tool_weight = _unit_to_u8(cloud["tool_weight"])
    staleness = _unit_to_u8(cloud["staleness"])
    return n_views, tool_weight, staleness


def _unit_to_u8(values: np.ndarray) -> np.ndarray:
    return np.rint(np.clip(values, 0.0, 1.0) * np.float32(255.0)).astype(np.uint8)


# --- state image --------------------------------------------------------------------------


def image_from_message(message: Any) -> np.ndarray:
    """The (H, W, 3) uint8 array of an rgb8 Image (a read-only view of its data)."""
    if message.encoding != "rgb8":
        raise ConversionError(f"image encoding must be rgb8, got {message.encoding!r}")
    if message.step != 3 * message.width or len(message.data) != message.step * message.height:
        raise ConversionError(
            f"rgb8 image {message.height}x{message.width} has step {message.step} and "
            f"{len(message.data)} bytes"
        )
    return np.frombuffer(_as_bytes(message.data), dtype=np.uint8).reshape(
        int(message.height), int(message.width), 3
    )


def _as_bytes(data: object) -> bytes | memoryview:
    # rclpy hands uint8[] fields over as array.array('B') or bytes, rosbags as a numpy
    # array; all support the buffer protocol, a list (a message built by hand) does not.
    if isinstance(data, list):
        return bytes(data)
    return memoryview(data)


# --- poses, points and vectors --------------------------------------------------------------


def rotate_axis(quaternion: Any, reference: Sequence[float]) -> np.ndarray:
    """The direction that ``quaternion`` takes unit vector ``reference`` to."""
    u = np.array([quaternion.x, quaternion.y, quaternion.z])
    v = np.asarray(reference, dtype=np.float64)
    w = quaternion.w
    return 2.0 * np.dot(u, v) * u + (w * w - np.dot(u, u)) * v + 2.0 * w * np.cross(u, v)


def positions_from_poses(message: Any) -> np.ndarray:
    """Positions (N, 3) in metres of a camera PoseArray (no axes: what most readers need)."""
    positions = np.array([[p.position.x, p.position.y, p.position.z] for p in message.poses])
    return positions.reshape(-1, 3)


def poses_from_message(message: Any) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) in metres and optical axes (N, 3) of a camera PoseArray."""
    axes = np.array([rotate_axis(p.orientation, Z_AXIS) for p in message.poses])
    return positions_from_poses(message), axes.reshape(-1, 3)


def pose_from_message(message: Any) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) in metres and +x axis direction (3,) of a PoseStamped."""
    p = message.pose.position
    return np.array([p.x, p.y, p.z]), rotate_axis(message.pose.orientation, X_AXIS)


def point_from_message(message: Any) -> np.ndarray:
    """(x, y, z) in metres of a PointStamped."""
    return np.array([message.point.x, message.point.y, message.point.z])


def vector_from_message(message: Any) -> np.ndarray:
    """(dx, dy, dz) in metres of a Vector3Stamped."""
    return np.array([message.vector.x, message.vector.y, message.vector.z])


def wall_mm_from_poses(positions_m: np.ndarray) -> np.ndarray:
    """(N, 2) wall coordinates in mm from camera positions (N, 3) in metres (x, y exact)."""
    return quantise_mm(np.asarray(positions_m, dtype=np.float64)[:, :2] * MM_PER_M)


# --- named values (metrics, reward) -------------------------------------------------------


def named_values_from_message(message: Any) -> dict[str, float]:
    """The dict name -> value of a JointState made by ``convert.named_values_to_message``."""
    if len(message.name) != len(message.position):
        raise ConversionError(
            f"{len(message.name)} names but {len(message.position)} values in named-values message"
        )
    return dict(zip(message.name, (float(v) for v in message.position), strict=True))
