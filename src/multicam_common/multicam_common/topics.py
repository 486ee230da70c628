"""Names of the ROS graph (docs/ros_graph.md): one place, no rclpy import.

Every topic lives under the namespace ``/multicam``; cameras are numbered 1, 2, 3.
"""

from __future__ import annotations

NAMESPACE = "/multicam"
CAMERA_IDS = (1, 2, 3)

# Frames (REP 103: metres, x right, y forward, z up).
WORLD_FRAME = "abdomen"
WALL_FRAME = "abdominal_wall"

TISSUE_POINTS = f"{NAMESPACE}/tissue/points"  # sensor_msgs/PointCloud2
CAMERA_POSES = f"{NAMESPACE}/cameras/poses"  # geometry_msgs/PoseArray
TOOL_POSE = f"{NAMESPACE}/tool/pose"  # geometry_msgs/PoseStamped (tip; x axis along shaft)
STATE_IMAGE = f"{NAMESPACE}/state/image"  # sensor_msgs/Image rgb8 120x160
REWARD = f"{NAMESPACE}/reward"  # sensor_msgs/JointState: names + values (plottable)
METRICS = f"{NAMESPACE}/metrics"  # sensor_msgs/JointState: names + values (plottable)
# sensor_msgs/JointState per frame: ``camera<i>_<reason>`` = 1 for each camera that held on
# the frame (multicam_sim.health); no names when every camera answered in time.
HEALTH = f"{NAMESPACE}/health"
ESTOP = f"{NAMESPACE}/estop"  # std_msgs/Bool, transient-local (latched)
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray
CLOCK = "/clock"  # rosgraph_msgs/Clock (sim time)
EPISODE_DONE = f"{NAMESPACE}/episode/done"  # std_msgs/Bool, transient-local
# std_msgs/String, transient-local: JSON {"algorithm", "seed", "frames", "fps", "mode",
# "config": SceneConfig.to_dict()}, published once by the sim at start-up (the bag's
# episode metadata, read back by multicam_metrics.bags.read_run).
EPISODE_INFO = f"{NAMESPACE}/episode/info"


# What the sim publishes every frame (multicam_sim.nodes.sim_messages.frame_messages).
OBSERVATION_TOPICS = (TISSUE_POINTS, STATE_IMAGE, CAMERA_POSES, TOOL_POSE, REWARD, CLOCK, HEALTH)

# Everything the sim publishes (its observation_source subscribers take these from it only).
SIM_TOPICS = (*OBSERVATION_TOPICS, EPISODE_INFO, EPISODE_DONE)

# What the policy subscribes to for each observation kind (multicam_common.names).
NEEDED_TOPICS = {
    "image_r": (STATE_IMAGE,),
    "image_rg": (STATE_IMAGE,),
    "image_rgb": (STATE_IMAGE,),
    "image_motion": (STATE_IMAGE, CAMERA_POSES),
    "keypoints": (CAMERA_POSES, TOOL_POSE, TISSUE_POINTS),
    "scene": (CAMERA_POSES, TOOL_POSE, TISSUE_POINTS),
}


def camera_topic(camera_id: int, leaf: str) -> str:
    """``/multicam/camera_<id>/<leaf>`` for a camera id in 1..3."""
    if camera_id not in CAMERA_IDS:
        raise ValueError(f"camera_id must be one of {CAMERA_IDS}, got {camera_id!r}")
    return f"{NAMESPACE}/camera_{camera_id}/{leaf}"


def camera_cmd(camera_id: int) -> str:
    """geometry_msgs/Vector3Stamped: the step (dx, dy) in metres for the next frame."""
    return camera_topic(camera_id, "cmd")


def magnet_position(camera_id: int) -> str:
    """geometry_msgs/PointStamped in frame abdominal_wall: the magnet's wall position."""
    return camera_topic(camera_id, "magnet/position")


def magnet_status(camera_id: int) -> str:
    """diagnostic_msgs/DiagnosticStatus, transient-local: driver i's state on every change
    (``values``: state, ready, fault, ...); the sim waits for ``ready`` and stops on a fault."""
    return camera_topic(camera_id, "magnet/status")


def magnet_setpoint(camera_id: int) -> str:
    """geometry_msgs/PointStamped: bridge backend -> external actuation stack."""
    return camera_topic(camera_id, "magnet/setpoint")


def magnet_feedback(camera_id: int) -> str:
    """geometry_msgs/PointStamped: external actuation stack -> bridge backend."""
    return camera_topic(camera_id, "magnet/feedback")


# Fields of the tissue cloud, in order (float32 each): SPEC 6.
TISSUE_FIELDS = ("x", "y", "z", "n_views", "tool_weight", "staleness")

# A study graph's control (multicam_common.ros.study_follower; not recorded): std_msgs/String JSON,
# transient-local. The episode to prepare or start, controller -> nodes; each node's state.
STUDY_EPISODE = f"{NAMESPACE}/study/episode"
STUDY_STATUS = f"{NAMESPACE}/study/status"
