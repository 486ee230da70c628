"""Test helpers for the magnet driver graph tests: a probe node and node processes.

The probe is a real rclpy node on its own context and domain: it plays the policy (the
three ``camera_i/cmd``), the other drivers (their ``magnet/position``) and the e-stop
button, and collects what the driver under test publishes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Bool

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.qos import topic_qos
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

FPS = SceneConfig().fps
START_MM = start_positions(SceneConfig())


def node_env(domain_id: int) -> dict[str, str]:
    """The environment of a node process: localhost DDS on ``domain_id``."""
    return {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain_id),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "PYTHONUNBUFFERED": "1",
    }


@contextmanager
def node_process(
    module: str, parameters: dict[str, object], domain_id: int, log_dir: Path, name: str
) -> Iterator[subprocess.Popen]:
    """Run ``python -m module --ros-args -r __node:=name -p k:=v ...``; SIGINT it at the end."""
    arguments = [sys.executable, "-m", module, "--ros-args", "-r", f"__node:={name}"]
    for key, value in parameters.items():
        arguments += ["-p", f"{key}:={value}"]
    with (log_dir / f"{name}.log").open("w") as log:
        process = subprocess.Popen(
            arguments, env=node_env(domain_id), stdout=log, stderr=subprocess.STDOUT
        )
        try:
            yield process
        finally:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()


class Probe:
    """Publishes commands / peer positions / e-stop; records positions and diagnostics."""

    def __init__(
        self, domain_id: int, mode: str = "lockstep", drivers: Sequence[int] = (1,)
    ) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("probe", namespace=topics.NAMESPACE, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.mode = mode
        self.positions: dict[int, dict[int, np.ndarray]] = {i: {} for i in topics.CAMERA_IDS}
        self.diagnostics: list[dict[str, str]] = []
        self.cmd = {
            i: self._publisher(Vector3Stamped, topics.camera_cmd(i)) for i in topics.CAMERA_IDS
        }
        self.drivers = tuple(
            drivers
        )  # the cameras whose real drivers run; the probe plays the rest
        self.peer = {
            i: self._publisher(PointStamped, topics.magnet_position(i))
            for i in topics.CAMERA_IDS
            if i not in self.drivers
        }
        self.estop = self.node.create_publisher(Bool, topics.ESTOP, topic_qos(topics.ESTOP))
        for i in topics.CAMERA_IDS:
            self.node.create_subscription(
                PointStamped,
                topics.magnet_position(i),
                lambda m, i=i: self._on_position(i, m),
                topic_qos(topics.magnet_position(i), mode),
            )
        self.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, topic_qos(topics.DIAGNOSTICS)
        )

    def _publisher(self, kind: type, topic: str):
        return self.node.create_publisher(kind, topic, topic_qos(topic, self.mode))

    def _on_position(self, camera_id: int, message: PointStamped) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, FPS)
        self.positions[camera_id][frame] = convert.point_from_message(message)[:2] * 1000.0

    def _on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            values = {kv.key: kv.value for kv in status.values}
            self.diagnostics.append(
                {
                    "name": status.name,
                    "level": str(status.level[0]),
                    "message": status.message,
                    **values,
                }
            )

    # --- driving --------------------------------------------------------------------------
    def spin_until(self, condition: Callable[[], bool], timeout_s: float = 60.0) -> bool:
        """Spin until ``condition()`` holds; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return condition()

    def wait_for_drivers(self) -> bool:
        """Until every real driver subscribes to the cmds, the peers and the e-stop."""
        count = len(self.drivers)
        return self.spin_until(
            lambda: (
                all(p.get_subscription_count() >= count for p in self.cmd.values())
                and all(p.get_subscription_count() >= count for p in self.peer.values())
                and self.estop.get_subscription_count() >= count
                and all(
                    self.node.count_publishers(topics.magnet_position(i)) > 0 for i in self.drivers
                )
            )
        )

    def command(self, frame: int, steps_m: Sequence[Sequence[float]]) -> None:
        """Publish the three cameras' steps (metres) for ``frame``."""
        for camera_id, step in zip(topics.CAMERA_IDS, steps_m, strict=True):
            header = convert.header(frame, FPS, topics.WALL_FRAME)
            self.cmd[camera_id].publish(convert.vector_to_message(step, header))

    def publish_peer(self, camera_id: int, frame: int, position_mm: np.ndarray) -> None:
        """Publish camera ``camera_id``'s position for ``frame``, as its driver would."""
        header = convert.header(frame, FPS, topics.WALL_FRAME)
        self.peer[camera_id].publish(
            convert.point_to_message(np.asarray(position_mm) / 1000.0, header)
        )

    def step_camera_1(self, frame: int, step_m: Sequence[float]) -> np.ndarray:
        """Play ``frame`` for a lone camera-1 driver: the peers hold at the start triangle
        (their positions first), camera 1 steps ``step_m``; camera 1's next position."""
        if frame > 0:
            for camera_id in (2, 3):
                self.publish_peer(camera_id, frame, START_MM[camera_id - 1])
        self.command(frame, [step_m, (0.0, 0.0), (0.0, 0.0)])
        return self.wait_position(1, frame + 1)

    def wait_position(self, camera_id: int, frame: int, timeout_s: float = 60.0) -> np.ndarray:
        """The position of ``camera_id`` for ``frame`` (AssertionError on timeout)."""
        assert self.spin_until(lambda: frame in self.positions[camera_id], timeout_s), (
            f"no position of camera {camera_id} for frame {frame}"
        )
        return self.positions[camera_id][frame]

    def latest_diagnostics(self, camera_id: int) -> dict[str, str]:
        """The newest diagnostics entry of driver ``camera_id`` ({} if none)."""
        name = f"multicam/magnet_driver_{camera_id}"
        entries = [d for d in self.diagnostics if d["name"] == name]
        return entries[-1] if entries else {}

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
