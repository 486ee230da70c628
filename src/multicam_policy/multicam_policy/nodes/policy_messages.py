"""What the policy node reads and writes: observations decoded and checked, commands built.

An observation message is decoded to the array the
:class:`~multicam_policy.observation_builder.ObservationBuilder` takes, and refused
(:class:`~multicam_common.ros.input_guard.BadInput`, an ``ObservationError``) when it is in
the wrong frame, of the wrong shape or not finite. An action becomes the three
``camera_i/cmd`` messages (dx, dy in metres, stamped with the observed frame's stamp).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Vector3Stamped

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.input_guard import check_finite, check_frame_id
from multicam_common.units import MM_PER_M
from multicam_policy.observation_builder import ObservationBuilder
from multicam_sim.cameras import action_to_delta_mm
from multicam_sim.config import SceneConfig

DECODERS = {
    topics.STATE_IMAGE: convert.image_from_message,
    topics.CAMERA_POSES: convert.positions_from_poses,
    topics.TOOL_POSE: lambda message: convert.pose_from_message(message)[0],
    topics.TISSUE_POINTS: convert.cloud_from_message,
}


def decode_observation(
    topic: str, message: Any, builder: ObservationBuilder, fps: float
) -> tuple[int, Any]:
    """``(frame, value)`` of an observation message of ``topic``.

    Raises:
        BadInput, ObservationError, ConversionError: a message the policy cannot use (a
            foreign image of another size too).
    """
    check_frame_id(message, topics.WORLD_FRAME)
    value = DECODERS[topic](message)
    builder.check(topic, value)
    if topic != topics.STATE_IMAGE:  # (an image is uint8: always finite)
        cloud = topic == topics.TISSUE_POINTS
        check_finite([value[c] for c in "xyz"] if cloud else value, topic)
    return convert.frame_from_stamp(message.header.stamp, fps), value


def command_messages(
    action: np.ndarray, config: SceneConfig, stamp: Any
) -> dict[int, Vector3Stamped]:
    """The ``camera_i/cmd`` message of each camera for ``action`` (6,) in {-1, 0, 1} mm."""
    delta_m = action_to_delta_mm(action, config) / MM_PER_M
    header = convert.Header(stamp=stamp, frame_id=topics.WALL_FRAME)
    return {
        camera_id: convert.vector_to_message(delta_m[index], header)
        for index, camera_id in enumerate(topics.CAMERA_IDS)
    }


def closing_line(act_times_s: list[float], dropped_frames: int) -> str:
    """The policy node's last words: frames acted on, time per act, frames dropped."""
    mean, p50, p99 = 1000.0 * np.mean(act_times_s), *1000.0 * np.percentile(act_times_s, [50, 99])
    return (
        f"policy_node: acted on {len(act_times_s)} frames, {mean:.2f} ms per act "
        f"(p50 {p50:.2f}, p99 {p99:.2f}), {dropped_frames} frames dropped"
    )
