"""When a lockstep recording is complete (no rclpy): which per-frame topics still hold
fewer messages than the episode sends, and when the recorder stops waiting for them; and
the QoS a bag stores for a topic (:func:`bag_qos`).

Used by :mod:`multicam_metrics.nodes.recorder` (docs/recording.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from multicam_common import topics
from multicam_common.messages import frame_from_nanoseconds
from multicam_metrics.bags import make_qos

# The sim publishes each of these once a frame: in lockstep the bag is complete only when
# it holds `frames` of each (reliable samples can arrive well after episode/done).
SIM_FRAME_TOPICS = (
    topics.TISSUE_POINTS,
    topics.STATE_IMAGE,
    topics.CAMERA_POSES,
    topics.TOOL_POSE,
    topics.REWARD,
    topics.CLOCK,
    topics.HEALTH,
)

# Lockstep control traffic, as (topic, how many fewer than `frames` it holds at least): the
# policy commands every frame but the last, and each driver reports a position for every
# frame (the sim cannot advance without them). A sample lost on the way to the recorder
# alone is repaired only at the writer's next heartbeat, seconds later on a loaded machine,
# so these are waited for as well (CI once lost 8 frames of commands closing early).
CONTROL_FRAME_TOPICS = tuple(
    (topic, offset)
    for camera_id in topics.CAMERA_IDS
    for topic, offset in ((topics.camera_cmd(camera_id), 1), (topics.magnet_position(camera_id), 0))
)
# With record_bridge: a setpoint for each frame after the first (frame t's command moves the
# magnet to frame t+1's position) and at least one feedback message for each.
BRIDGE_FRAME_TOPICS = tuple(
    (topic, 1)
    for camera_id in topics.CAMERA_IDS
    for topic in (topics.magnet_setpoint(camera_id), topics.magnet_feedback(camera_id))
)


def short_topics(
    counts: Mapping[str, int],
    frames: int | None,
    also: tuple[str, ...] = (),
    bridge: bool = False,
) -> list[str]:
    """The per-frame topics of a lockstep run (the sim's, ``also``, the commands and
    positions of :data:`CONTROL_FRAME_TOPICS` and, with ``bridge``, the setpoints and
    feedback of :data:`BRIDGE_FRAME_TOPICS`) holding fewer messages than the episode of
    ``frames`` sends ([] if frames is unknown)."""
    if frames is None:
        return []
    due = [(topic, frames) for topic in SIM_FRAME_TOPICS + also]
    control = CONTROL_FRAME_TOPICS + (BRIDGE_FRAME_TOPICS if bridge else ())
    due += [(topic, frames - offset) for topic, offset in control]
    return [topic for topic, count in due if counts.get(topic, 0) < count]


def recording_finished(
    done: bool, idle_s: float, linger_s: float, drain_timeout_s: float, short: list[str]
) -> bool:
    """After episode/done: stop once quiet for ``linger_s`` with nothing missing, or for
    ``drain_timeout_s`` if something still is (it is then lost; the reader will say so)."""
    if not done or linger_s <= 0:
        return False
    return idle_s >= (drain_timeout_s if short else linger_s)


def episode_answered(
    counts: Mapping[str, int], frames: int | None, fps: float | None, newest_ns: Mapping[str, int]
) -> bool:
    """A lockstep episode of ``frames`` frames holds every command (the policy answers
    the last frame too: ``frames`` per camera) and each driver's answer to the last one
    (``newest_ns``: the newest position stamp per camera, ns; ``frames``). With every
    per-frame topic complete, when a run's or a study episode's recorder closes its bag."""
    if frames is None or fps is None:
        return False
    cameras = topics.CAMERA_IDS
    commands = all(counts.get(topics.camera_cmd(i), 0) >= frames for i in cameras)
    newest = [newest_ns.get(topics.magnet_position(i)) for i in cameras]
    return commands and all(
        n is not None and frame_from_nanoseconds(n, fps) >= frames for n in newest
    )


def bag_qos(profile: Any) -> Any:
    """The rosbags description (:func:`~multicam_metrics.bags.make_qos`) of an rclpy QoS
    profile: what the bag's metadata stores as the topic's offered QoS."""
    return make_qos(
        reliability=profile.reliability.name,
        durability=profile.durability.name,
        history=profile.history.name,
        depth=profile.depth,
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=profile.liveliness.name,
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
    )
