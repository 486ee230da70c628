"""Write a real rosbag2 / MCAP bag of a short simulated run, with its online metrics.

The messages are the graph's own: :func:`multicam_sim.nodes.sim_node.frame_messages` for
what the sim publishes, the magnet commands the policy sends, and ``/multicam/metrics``
computed by :class:`OnlineMetrics` from the decoded cloud and poses exactly as the metrics
node does. They are CDR-serialised by rclpy (see :func:`wire_bytes`) and written by
``bags.BagWriter``, so the bag is what the recorder would have written.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from multicam_common import topics
from multicam_common.ros import convert
from multicam_metrics.bags import BagWriter
from multicam_metrics.online import OnlineMetrics
from multicam_sim.config import SceneConfig
from multicam_sim.nodes.sim_node import frame_messages
from multicam_sim.simulation import Simulation

TYPE_NAMES = {
    topics.TISSUE_POINTS: "sensor_msgs/msg/PointCloud2",
    topics.CAMERA_POSES: "geometry_msgs/msg/PoseArray",
    topics.TOOL_POSE: "geometry_msgs/msg/PoseStamped",
    topics.REWARD: "sensor_msgs/msg/JointState",
    topics.METRICS: "sensor_msgs/msg/JointState",
    topics.EPISODE_INFO: "std_msgs/msg/String",
    **{topics.camera_cmd(i): "geometry_msgs/msg/Vector3Stamped" for i in topics.CAMERA_IDS},
}


TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def wire_bytes(message: object, type_name: str) -> bytes:
    """The CDR bytes of ``message`` as DDS carries them (and the recorder stores them).

    ``rclpy.serialization.serialize_message`` returns 8 bytes of uninitialised padding
    after a JointState (it ends in an empty float64 sequence) that are not on the wire:
    a recorded reward is 156 bytes, serialize_message gives 164. Cut to the end of the
    last field, 4-aligned, as on the wire.
    """
    raw = bytes(serialize_message(message))
    definition = TYPESTORE.get_msgdef(type_name)
    _, end = definition.deserialize_cdr_le(raw[4:], 0, definition.cls, TYPESTORE)
    return raw[: 4 + end + (-end % 4)]


def online_values(online: OnlineMetrics, messages: dict) -> dict[str, float]:
    """What the metrics node computes from one frame's cloud and poses."""
    cloud = convert.cloud_from_message(messages[topics.TISSUE_POINTS])
    n_views, tool_weight = convert.cloud_channels(cloud)[:2]
    wall_mm = convert.wall_mm_from_poses(
        convert.poses_from_message(messages[topics.CAMERA_POSES])[0]
    )
    return online.update(n_views, tool_weight, wall_mm / 1000.0)


def write_run_bag(
    path: Path,
    algorithm: str = "random",
    seed: int = 1000,
    frames: int = 70,
    skip_topics: tuple[str, ...] = (),
) -> Path:
    """Simulate ``frames`` frames of seeded random moves and write the bag at ``path``."""
    config = SceneConfig()
    simulation = Simulation(config, seed)
    rng = np.random.default_rng(seed)
    online = OnlineMetrics()
    info = {"algorithm": algorithm, "seed": seed, "frames": frames, "fps": config.fps}
    with BagWriter(path) as bag:
        for topic, type_name in TYPE_NAMES.items():
            if topic not in skip_topics:
                bag.add_topic(topic, type_name)

        def write(topic: str, frame_index: int, message: object) -> None:
            if topic not in skip_topics:
                stamp_ns = round(frame_index * 1e9 / config.fps)
                bag.write(topic, stamp_ns, wire_bytes(message, TYPE_NAMES[topic]))

        write(topics.EPISODE_INFO, 0, String(data=json.dumps(info)))
        frame = simulation.reset()
        for index in range(frames):
            messages = frame_messages(frame, config.fps)
            messages[topics.METRICS] = convert.named_values_to_message(
                online_values(online, messages), messages[topics.TISSUE_POINTS].header
            )
            for topic in (
                topics.TISSUE_POINTS,
                topics.CAMERA_POSES,
                topics.TOOL_POSE,
                topics.REWARD,
                topics.METRICS,
            ):
                write(topic, index, messages[topic])
            if index == frames - 1:
                break
            action = rng.integers(-1, 2, 6)
            header = convert.header(index, config.fps, topics.WALL_FRAME)
            for camera in topics.CAMERA_IDS:
                step_m = action[2 * camera - 2 : 2 * camera] / 1000.0
                write(topics.camera_cmd(camera), index, convert.vector_to_message(step_m, header))
            frame = simulation.step(action)
    return path
