"""Without ROS: what a pip-only user runs works with every ROS package hidden.

A fresh interpreter refuses to import rclpy and the ROS message packages, then writes a
bag with the rosbags writer, reads it back, runs ``multicam bag info``, ``multicam
evaluate`` and ``multicam episode``: the core, the bag io and the metrics need no ROS
(docs/architecture.md).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = r"""
import importlib.abc, json, sys

ROS = {"rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "diagnostic_msgs",
       "rcl_interfaces", "builtin_interfaces", "rosgraph_msgs", "launch", "launch_ros"}


class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ROS:
            raise ModuleNotFoundError(f"no module named {name!r} (hidden: pip-only)", name=name)
        return None


sys.meta_path.insert(0, NoRos())

import numpy as np
from rosbags.typesys import Stores, get_typestore

from multicam_bringup import cli
from multicam_common import topics
from multicam_metrics import bags

out = sys.argv[1]
store = get_typestore(Stores.ROS2_JAZZY)
T = store.types
qos = bags.make_qos("reliable", "volatile", "keep_all", 0)


def header(frame):
    ns = round(frame * 1e9 / 30.0)
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="abdomen")


def serialise(message, type_name):
    return bytes(store.serialize_cdr(message, type_name))


cloud = np.zeros((120, 160), dtype=[(name, "<f4") for name in topics.TISSUE_FIELDS])
cloud["n_views"] = 1
fields = [T["sensor_msgs/msg/PointField"](name=n, offset=4 * i, datatype=7, count=1)
          for i, n in enumerate(topics.TISSUE_FIELDS)]
with bags.BagWriter(out + "/bag") as bag:
    bag.add_topic(topics.TISSUE_POINTS, "sensor_msgs/msg/PointCloud2", [qos])
    bag.add_topic(topics.CAMERA_POSES, "geometry_msgs/msg/PoseArray", [qos])
    bag.add_topic(topics.EPISODE_INFO, "std_msgs/msg/String", [qos])
    info = {"algorithm": "static", "seed": 7, "frames": 6, "fps": 30.0}
    bag.write(topics.EPISODE_INFO, 1, serialise(T["std_msgs/msg/String"](data=json.dumps(info)),
                                                "std_msgs/msg/String"))
    for frame in range(6):
        message = T["sensor_msgs/msg/PointCloud2"](
            header=header(frame), height=120, width=160, fields=fields, is_bigendian=False,
            point_step=24, row_step=24 * 160, data=np.frombuffer(cloud.tobytes(), np.uint8),
            is_dense=True)
        cdr = serialise(message, "sensor_msgs/msg/PointCloud2")
        bag.write(topics.TISSUE_POINTS, 10 + frame, cdr)
        poses = [T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=(i + frame) * 1e-3, y=0.0, z=0.1),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            for i in range(3)]
        message = T["geometry_msgs/msg/PoseArray"](header=header(frame), poses=poses)
        cdr = serialise(message, "geometry_msgs/msg/PoseArray")
        bag.write(topics.CAMERA_POSES, 10 + frame, cdr)

record = bags.read_run(out + "/bag")
statuses = [
    cli.main(["bag", "info", out + "/bag"]),
    cli.main(["evaluate", out + "/bag", "--out", out + "/evaluation", "--no-figures"]),
    cli.main(["episode", "--algorithm", "random", "--frames", "5", "--quiet",
              "--json", out + "/episode.json"]),
]
hidden = sorted(name for name in sys.modules if name.split(".")[0] in ROS)
print(json.dumps({"frames": record.frames_present, "statuses": statuses, "hidden": hidden}))
"""


def test_bag_info_evaluate_and_episode_run_without_any_ros_package(tmp_path: Path):
    result = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr[-3000:]
    outcome = json.loads(result.stdout.strip().splitlines()[-1])
    assert outcome == {"frames": 6, "statuses": [0, 0, 0], "hidden": []}
    assert json.loads((tmp_path / "episode.json").read_text())["frames"] == 5
