"""What the sim node publishes for a frame, and reads of a driver (no node code).

The mapping from a core :class:`~multicam_sim.simulation.Frame` (mm) to the messages of
docs/ros_graph.md (SI units, REP 103, stamped with the frame's sim time).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from geometry_msgs.msg import PointStamped
from rosgraph_msgs.msg import Clock

from multicam_common import topics
from multicam_common.names import REWARD_TERMS
from multicam_common.ros import convert
from multicam_common.ros.input_guard import check_finite, check_frame_id
from multicam_common.units import MM_PER_M
from multicam_sim.simulation import Frame


def position_from_message(
    message: PointStamped, fps: float, limit_m: float
) -> tuple[int, np.ndarray]:
    """A driver's position: ``(frame, (x, y) m)``.

    Raises:
        BadInput: wrong frame_id, non-finite or beyond ``limit_m``.
    """
    check_frame_id(message, topics.WALL_FRAME)
    position_m = check_finite(convert.point_from_message(message)[:2], "position", limit_m)
    return convert.frame_from_stamp(message.header.stamp, fps), position_m


def frame_messages(
    frame: Frame, fps: float, held: Mapping[str, float] | None = None
) -> dict[str, object]:
    """The observation messages of one frame, by topic (SI units, REP 103); ``held`` is
    the frame's health (:meth:`multicam_sim.health.FrameHealth.frame`, {}: none held)."""
    world = convert.header(frame.index, fps, topics.WORLD_FRAME)
    shaft = frame.tool_tip_mm - frame.tool_pivot_mm
    reward = dict(zip(REWARD_TERMS, frame.reward.as_array(), strict=True))
    cloud = convert.tissue_cloud(frame.tissue_points_mm, frame.n_views, frame.state)
    # In publishing order: the small messages the policy waits for first, the 460 kB cloud last.
    return {
        topics.STATE_IMAGE: convert.image_to_message(frame.state, world),
        topics.CAMERA_POSES: convert.poses_to_message(
            frame.camera_position_mm / MM_PER_M, frame.camera_axis, world
        ),
        topics.TOOL_POSE: convert.pose_to_message(frame.tool_tip_mm / MM_PER_M, shaft, world),
        topics.REWARD: convert.named_values_to_message(reward, world),
        topics.CLOCK: Clock(clock=world.stamp),
        topics.HEALTH: convert.named_values_to_message(dict(held or {}), world),
        topics.TISSUE_POINTS: convert.cloud_to_message(cloud, world),
    }
