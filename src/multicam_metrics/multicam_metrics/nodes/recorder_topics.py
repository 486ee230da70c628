"""What the recorder subscribes to, with which QoS, and whose messages it takes.

Every topic of ``multicam_common.ros.qos.GRAPH_TOPICS`` (and, with ``record_bridge``, the
bridge setpoint / feedback topics), read with its publishers' QoS
(:func:`~multicam_common.ros.qos.recording_qos`), serialised (``raw=True``). The sim's
topics are taken from ``observation_source`` only and the commands from
``command_source`` only: a foreign publisher's messages are counted on /diagnostics, never
stored as the graph's (:class:`~multicam_common.ros.source.PublisherCheck`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.serialization import serialize_message

from multicam_common import topics
from multicam_common.ros.diagnostics import diagnostic_array
from multicam_common.ros.input_guard import InputGuard
from multicam_common.ros.qos import (
    BRIDGE_TOPICS,
    GRAPH_TOPICS,
    message_class,
    recording_qos,
    topic_qos,
)
from multicam_common.ros.source import PublisherCheck
from multicam_metrics.bags.completeness import bag_qos

COMMAND_TOPICS = frozenset(topics.camera_cmd(i) for i in topics.CAMERA_IDS)
# Messages that keep coming after the episode: they do not hold the bag open (linger_s).
QUIET_TOPICS = frozenset([topics.DIAGNOSTICS, *(spec.name for spec in BRIDGE_TOPICS)])
# A study graph's episode ends with each driver's answer to the last frame's commands.
ANSWER_TOPICS = frozenset(topics.magnet_position(camera_id) for camera_id in topics.CAMERA_IDS)


def recorded_topics(mode: str, bridge: bool) -> dict[str, tuple[str, Any]]:
    """``{topic: (type name, rosbags QoS)}``: every graph topic (and the bridge's)."""
    specs = GRAPH_TOPICS + (BRIDGE_TOPICS if bridge else ())
    return {spec.name: (spec.type_name, bag_qos(topic_qos(spec.name, mode))) for spec in specs}


def subscribe_recorded(
    node: Node,
    recorded: dict[str, tuple[str, Any]],
    mode: str,
    sources: dict[str, str],
    on_message: Callable[[str, bytes], None],
) -> InputGuard:
    """Subscribe ``node`` to every ``recorded`` topic: ``on_message(topic, data)``; returns
    the guard that counts the messages it refused.

    Args:
        sources: the ``observation_source`` and ``command_source`` parameters.
    """
    guard = InputGuard(node)
    sim, policy = (PublisherCheck(node, sources[name], guard, name, 0.1) for name in sources)
    taken = {**dict.fromkeys(topics.SIM_TOPICS, sim), **dict.fromkeys(COMMAND_TOPICS, policy)}
    anyone = PublisherCheck(node, "", guard)
    for topic, (type_name, _) in recorded.items():
        profile = recording_qos(topic_qos(topic, mode))
        callback = lambda data, topic=topic: on_message(topic, data)
        kind = message_class(type_name)
        taken.get(topic, anyone).subscribe(kind, topic, profile, callback, raw=True)
    return guard


def rejection_counts(guard: InputGuard, recorded: dict[str, Any]) -> bytes | None:
    """``guard``'s counts as a serialised /diagnostics message of its node (None: nothing
    rejected, or /diagnostics is not recorded)."""
    if not guard.rejected or topics.DIAGNOSTICS not in recorded:
        return None
    return serialize_message(diagnostic_array(guard.node, guard.status()))
