"""Quality of service of every graph topic, in one place (docs/ros_graph.md).

Every node (sim, magnet drivers, policy, metrics, recorder) takes its profiles from
:func:`topic_qos`, so publishers and subscribers always match and the recorder can store
the offered profile of each topic in the bag's metadata. A reader that only wants the
newest frame (the policy in realtime) asks for ``newest_only=True`` and gets sensor data
QoS, which matches the reliable publisher.

========================  ===========  ============================  =====================
topic (under /multicam)   class        lockstep                      realtime
========================  ===========  ============================  =====================
tissue/points             observation  reliable, keep-all             reliable, keep-last 30 (*)
state/image               observation  reliable, keep-all             reliable, keep-last 30 (*)
cameras/poses             observation  reliable, keep-all             reliable, keep-last 30 (*)
tool/pose                 observation  reliable, keep-all             reliable, keep-last 30 (*)
reward                    observation  reliable, keep-all             reliable, keep-last 30 (*)
/clock                    observation  reliable, keep-all             reliable, keep-last 30 (*)
health                    observation  reliable, keep-all             reliable, keep-last 30 (*)
camera_i/cmd              control      reliable, keep-all             reliable, keep-last 1
camera_i/magnet/position  control      reliable, keep-all             reliable, keep-last 1
camera_i/magnet/setpoint  control      reliable, keep-all             reliable, keep-last 1
camera_i/magnet/feedback  control      reliable, keep-all             reliable, keep-last 1
metrics                   status       reliable, keep-all             reliable, keep-last 10
/diagnostics              status       reliable, keep-last 10         (same)
estop                     latched      reliable, keep-last 1, TL      (same)
camera_i/magnet/status    latched      reliable, keep-last 1, TL      (same)
episode/done              latched      reliable, keep-last 1, TL      (same)
episode/info              latched      reliable, keep-last 1, TL      (same)
========================  ===========  ============================  =====================

Durability is volatile except TL = transient-local. Control topics are volatile so that
a default-QoS publisher (reliable, volatile, keep-last: ``ros2 topic pub``, most user
code) matches them, and a driver restarted into a live graph is never handed the command
history. Late joiners are handled by a start handshake instead: the policy subscribes to
its observations only once every ``camera_i/cmd`` writer has matched all its readers
(its ``wait_for_subscribers``), each driver announces ``ready`` on ``camera_i/magnet/status``
only once its position writer has matched all its readers (its ``wait_for_subscribers``),
and the sim publishes frame 0 only once every driver is ready. (Before the handshake a
driver that matched the policy's writer a moment after frame 0's command was sent never
got it: seen once in 77 graph runs.)
(*) a ``newest_only`` reader: sensor data = best effort, keep-last 5
(``qos_profile_sensor_data``).

Why:

- **Lockstep never drops a message.** The sim advances only when every driver has
  answered, the policy must see every frame, and the metrics node and recorder must see
  every frame for the run to equal the in-process episode. So every per-frame topic is
  reliable with keep-all history: a slow reader (the recorder) applies back-pressure
  instead of losing samples.
- **Realtime never blocks.** A keep-last writer overwrites its oldest sample instead of
  waiting for a slow reader, so the sim's 30 Hz never waits on anyone. Observations are
  published reliable with keep-last 30: the recorder and the metrics node get every frame
  unless they fall a second (30 frames) behind (a 460 kB cloud travels in 8 fragments, and a
  best-effort reader loses the whole cloud with one fragment). The policy reads them as
  sensor data (best effort): a late frame is worth nothing once the next exists, and a
  reliable reader would hold newer frames back until a lost one is repaired. Commands
  and positions are reliable, keep only the newest sample; the sim counts what is late.
- **Latched topics** (e-stop, episode/done) are transient-local with depth 1, so a node
  that starts or restarts after the event still receives it at once.
- A best-effort subscriber matches a reliable publisher, never the reverse; giving
  publisher and subscriber the same profile from here keeps every pair compatible.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from multicam_common import topics
from multicam_common.errors import MulticamError
from multicam_common.names import MODES

OBSERVATION = "observation"
CONTROL = "control"
STATUS = "status"
LATCHED = "latched"


class QosError(MulticamError, ValueError):
    """An unknown topic or mode was asked for."""


@dataclass(frozen=True)
class TopicSpec:
    """One graph topic: its name, its ROS message type and its QoS class."""

    name: str
    type_name: str  # e.g. "sensor_msgs/msg/PointCloud2"
    qos_class: str


def _graph_topics() -> tuple[TopicSpec, ...]:
    specs = [
        TopicSpec(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", OBSERVATION),
        TopicSpec(topics.STATE_IMAGE, "sensor_msgs/msg/Image", OBSERVATION),
        TopicSpec(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", OBSERVATION),
        TopicSpec(topics.TOOL_POSE, "geometry_msgs/msg/PoseStamped", OBSERVATION),
        TopicSpec(topics.REWARD, "sensor_msgs/msg/JointState", OBSERVATION),
        TopicSpec(topics.CLOCK, "rosgraph_msgs/msg/Clock", OBSERVATION),
        TopicSpec(topics.HEALTH, "sensor_msgs/msg/JointState", OBSERVATION),
        TopicSpec(topics.METRICS, "sensor_msgs/msg/JointState", STATUS),
        TopicSpec(topics.DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", STATUS),
        TopicSpec(topics.ESTOP, "std_msgs/msg/Bool", LATCHED),
        TopicSpec(topics.EPISODE_DONE, "std_msgs/msg/Bool", LATCHED),
        TopicSpec(topics.EPISODE_INFO, "std_msgs/msg/String", LATCHED),
    ]
    for camera_id in topics.CAMERA_IDS:
        specs += [
            TopicSpec(topics.camera_cmd(camera_id), "geometry_msgs/msg/Vector3Stamped", CONTROL),
            TopicSpec(topics.magnet_position(camera_id), "geometry_msgs/msg/PointStamped", CONTROL),
        ]
    return tuple(specs)


GRAPH_TOPICS: tuple[TopicSpec, ...] = _graph_topics()
"""Every topic of the graph that the recorder records (bridge topics excluded)."""

BRIDGE_TOPICS: tuple[TopicSpec, ...] = tuple(
    TopicSpec(name(camera_id), "geometry_msgs/msg/PointStamped", CONTROL)
    for camera_id in topics.CAMERA_IDS
    for name in (topics.magnet_setpoint, topics.magnet_feedback)
)
"""The bridge backend's setpoint / feedback topics (only present with --driver-backend bridge)."""

DRIVER_STATUS_TOPICS: tuple[TopicSpec, ...] = tuple(
    TopicSpec(topics.magnet_status(camera_id), "diagnostic_msgs/msg/DiagnosticStatus", LATCHED)
    for camera_id in topics.CAMERA_IDS
)
"""Each driver's latched state (the start handshake and faults); /diagnostics has the same."""

_BY_NAME = {spec.name: spec for spec in GRAPH_TOPICS + BRIDGE_TOPICS + DRIVER_STATUS_TOPICS}


def _profile(history: HistoryPolicy, depth: int, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(
        history=history, depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=durability
    )


_RELIABLE_ALL = _profile(HistoryPolicy.KEEP_ALL, 1, DurabilityPolicy.VOLATILE)  # depth unused
_RELIABLE_NEWEST = _profile(HistoryPolicy.KEEP_LAST, 1, DurabilityPolicy.VOLATILE)
_RELIABLE_RECENT = _profile(HistoryPolicy.KEEP_LAST, 30, DurabilityPolicy.VOLATILE)  # 1 s
_STATUS = _profile(HistoryPolicy.KEEP_LAST, 10, DurabilityPolicy.VOLATILE)
_LATCHED = _profile(HistoryPolicy.KEEP_LAST, 1, DurabilityPolicy.TRANSIENT_LOCAL)

_PROFILES: dict[tuple[str, str], QoSProfile] = {
    (OBSERVATION, "lockstep"): _RELIABLE_ALL,
    (OBSERVATION, "realtime"): _RELIABLE_RECENT,
    (CONTROL, "lockstep"): _RELIABLE_ALL,
    (CONTROL, "realtime"): _RELIABLE_NEWEST,
    (STATUS, "lockstep"): _RELIABLE_ALL,
    (STATUS, "realtime"): _STATUS,
    (LATCHED, "lockstep"): _LATCHED,
    (LATCHED, "realtime"): _LATCHED,
}


# A ros2_control stack's own topics (not the graph's): its controllers subscribe with
# rclcpp's SystemDefaultsQoS (reliable, volatile, keep-last 10), so the commands match
# that; the joint states are read best effort, which matches a reliable or best-effort
# joint_state_broadcaster alike (the next state follows within one update period).
STACK_COMMAND_QOS = _profile(HistoryPolicy.KEEP_LAST, 10, DurabilityPolicy.VOLATILE)
STACK_STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)


def check_mode(mode: str) -> str:
    """Return ``mode`` if it is ``lockstep`` or ``realtime``, else raise :class:`QosError`."""
    if mode not in MODES:
        raise QosError(f"mode must be one of {MODES}, got {mode!r}")
    return mode


def topic_spec(topic: str) -> TopicSpec:
    """The :class:`TopicSpec` of a graph topic (full name, e.g. ``/multicam/estop``).

    Raises:
        QosError: the topic is not part of the graph.
    """
    try:
        return _BY_NAME[topic]
    except KeyError:
        raise QosError(f"{topic!r} is not a multicam graph topic") from None


def topic_qos(topic: str, mode: str = "lockstep", newest_only: bool = False) -> QoSProfile:
    """The QoS profile publishers and subscribers of ``topic`` use in ``mode``.

    ``/diagnostics`` keeps its ROS-wide conventional profile (reliable, keep-last 10) in
    both modes, since other tools publish on it too.

    Args:
        topic: full topic name.
        mode: ``lockstep`` or ``realtime``.
        newest_only: a realtime reader of an observation that wants only the newest
            frame (sensor data QoS); ignored in lockstep, where nothing may be lost.

    Raises:
        QosError: unknown topic or mode.
    """
    check_mode(mode)
    if topic == topics.DIAGNOSTICS:
        return _STATUS
    qos_class = topic_spec(topic).qos_class
    if newest_only and mode == "realtime" and qos_class == OBSERVATION:
        return qos_profile_sensor_data
    return _PROFILES[(qos_class, mode)]


def message_class(type_name: str) -> type:
    """``"sensor_msgs/msg/Image"`` -> the rclpy message class."""
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


def message_type(topic: str) -> type:
    """The message class of a graph topic (e.g. ``sensor_msgs.msg.PointCloud2``)."""
    return message_class(topic_spec(topic).type_name)


RECORDING_DEPTH = 100  # samples a keep-last subscription of the recorder holds (~3 s)


def graph_publisher(node: Any, topic: str, mode: str = "lockstep") -> Any:
    """``node``'s publisher of the graph topic ``topic`` (its type, its QoS in ``mode``)."""
    return node.create_publisher(message_type(topic), topic, topic_qos(topic, mode))


def recording_qos(profile: QoSProfile) -> QoSProfile:
    """The recorder's subscription profile for a topic offered with ``profile``: the same,
    but a keep-last history at least :data:`RECORDING_DEPTH` deep. Depth does not enter QoS
    matching; it is how many received samples wait for the recorder's callback, so a
    realtime command (offered keep-last 1: a driver wants only the newest) is not lost
    when a 460 kB cloud holds the recorder up for a moment."""
    if profile.history != HistoryPolicy.KEEP_LAST or profile.depth >= RECORDING_DEPTH:
        return profile
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=RECORDING_DEPTH,
        reliability=profile.reliability,
        durability=profile.durability,
    )
