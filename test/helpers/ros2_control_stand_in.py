"""A stand-in ros2_control stack for the magnet drivers' ``ros2_control`` backend.

:class:`Ros2ControlStack` behaves like a controller manager running, per camera, a
forward_command_controller (``position_controllers/JointGroupPositionController``: the
newest ``std_msgs/Float64MultiArray`` on ``<controller>/commands`` is applied at the next
update) or a joint_trajectory_controller (a one-point ``JointTrajectory`` on
``<controller>/joint_trajectory``, reached linearly at its ``time_from_start``), plus a
joint_state_broadcaster: every 10 ms (100 Hz) one ``sensor_msgs/JointState`` on
``/joint_states`` with every joint of the "robot" (the three gantries and some joints of
other equipment), in an order of its own that changes from message to message, with
default QoS.

Each camera's gantry has three joints (a lift it holds, y and x, in that controller
order) under names of its own, in units and directions of its own (:data:`GANTRIES`);
:func:`driver_parameters` writes the drivers' ROS parameters file that maps them. The
stand-in measures, for every command it gets, how far it is (per wall axis, mm) from where
that magnet really is, and the smallest distance between two real magnets; and it can
inject one fault (:data:`FAULTS`). :func:`run_ros2_control_fault` runs one ``multicam run
--driver-backend ros2_control`` against it
(``PYTHONPATH=test python -m helpers.ros2_control_stand_in`` prints the table of
docs/safety.md).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from multicam_common import topics
from multicam_common.ros.qos import topic_qos
from multicam_common.units import quantise_mm
from multicam_sim.cameras import start_positions
from multicam_sim.config import SceneConfig

CONFIG = SceneConfig()
START_MM = start_positions(CONFIG)
UPDATE_S = 0.01  # the controller manager's update period (100 Hz)
RATE_LIMIT_MM = 0.05  # rate_limit: per axis per update (5 mm/s)
OTHER_JOINTS = {"endoscope_roll": 0.1, "table_tilt": -0.05, "light_arm_joint": 1.2}
OFF_START_MM = np.array([[7.0, -8.0], [-6.0, 7.0], [8.0, 6.0]])

FAULTS: dict[str, str] = {
    "ideal": "applies every command at its next update (the reference)",
    "off_start": "magnets start 7-11 mm off the start triangle",
    "rate_limit": "moves at most 0.05 mm per axis per update (5 mm/s)",
    "nan": "every fourth joint state has NaN positions",
    "mm_not_m": "reports the gantries in mm where metres are due (x1000)",
    "out_of_order": "re-sends the previous joint state (older stamp) after each new one",
    "joints_missing": "camera 2's y joint is never in the joint states",
    "frozen": "camera 2's gantry (its joints and its controller) goes silent after 20 commands",
    "frozen_realtime": "as frozen, in a realtime run",
}


@dataclass(frozen=True)
class Gantry:
    """One camera's gantry: its controller, its joints and how they map onto the wall."""

    camera_id: int
    controller: str
    lift: str
    x_joint: str
    y_joint: str
    joint_units: str  # m or mm
    axis_signs: tuple[float, float]
    axis_offsets_mm: tuple[float, float]

    @property
    def joints(self) -> list[str]:
        return [self.lift, self.y_joint, self.x_joint]  # the controller's order

    @property
    def scale(self) -> float:
        return 1000.0 if self.joint_units == "m" else 1.0

    def wall_mm(self, x_value: float, y_value: float) -> np.ndarray:
        values = np.array([x_value, y_value]) * self.scale * np.array(self.axis_signs)
        return quantise_mm(values + np.array(self.axis_offsets_mm))

    def axis_values(self, wall_mm: np.ndarray) -> np.ndarray:
        offsets = np.asarray(wall_mm) - np.array(self.axis_offsets_mm)
        return offsets / self.scale * np.array(self.axis_signs)


GANTRIES = (
    Gantry(
        1,
        "/gantry_1_position_controller",
        "gantry_1_lift",
        "gantry_1_prismatic_x",
        "gantry_1_prismatic_y",
        "m",
        (1.0, 1.0),
        (0.0, 0.0),
    ),
    Gantry(
        2,
        "/gantry_2_position_controller",
        "gantry_2_lift",
        "gantry_2_prismatic_x",
        "gantry_2_prismatic_y",
        "mm",
        (-1.0, 1.0),
        (0.0, 0.0),
    ),
    Gantry(
        3,
        "/gantry_3_position_controller",
        "gantry_3_lift",
        "gantry_3_prismatic_x",
        "gantry_3_prismatic_y",
        "m",
        (1.0, -1.0),
        (5.0, -2.5),
    ),
)


# The stand-in runs on the test process's executor, beside whatever else that process does
# (an earlier test's Ray client threads, probes): it can pause for longer than the 0.1 s a
# real stack's magnet may stand still before its driver takes it as stopped short of the
# target. No fault here stops a magnet short, so the drivers wait a whole second.
STATE_SETTLE_S = 1.0


def driver_parameters(path: Path, controller_type: str = "forward_command", **extra) -> Path:
    """Write the drivers' ROS parameters file for :data:`GANTRIES`; return its path."""
    extra.setdefault("state_settle_s", STATE_SETTLE_S)
    document = {
        f"/multicam/magnet_driver_{g.camera_id}": {
            "ros__parameters": {
                "ros2_control": {
                    "controller_type": controller_type,
                    "controller_name": g.controller,
                    "joints": g.joints,
                    "x_joint": g.x_joint,
                    "y_joint": g.y_joint,
                    "joint_units": g.joint_units,
                    "axis_signs": list(g.axis_signs),
                    "axis_offsets_mm": list(g.axis_offsets_mm),
                    **extra,
                }
            }
        }
        for g in GANTRIES
    }
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


class Ros2ControlStack:
    """The stand-in stack (module docstring), on ``node``'s executor."""

    def __init__(
        self, node: Node, fault: str = "ideal", controller_type: str = "forward_command"
    ) -> None:
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; one of {', '.join(FAULTS)}")
        self.node, self.fault, self.controller_type = node, fault, controller_type
        offset = OFF_START_MM if fault == "off_start" else np.zeros((3, 2))
        self.joints = dict(OTHER_JOINTS)
        for gantry, start in zip(GANTRIES, quantise_mm(START_MM + offset), strict=True):
            x_value, y_value = gantry.axis_values(start)
            self.joints.update(
                {gantry.lift: 0.02, gantry.x_joint: x_value, gantry.y_joint: y_value}
            )
        self.goals: dict[int, tuple] = {}  # (since, start, target, duration_s, lift)
        self.received = dict.fromkeys(topics.CAMERA_IDS, 0)
        self.commands: dict[int, list[tuple[float, np.ndarray, np.ndarray]]] = {
            i: [] for i in topics.CAMERA_IDS
        }  # (arrival, commanded wall mm, real wall mm)
        self.max_step_mm = 0.0
        self.min_separation_mm = self.separation()
        self.fault_at: float | None = None
        self.fault_wall: float | None = None
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.rng = np.random.default_rng(7)
        self.previous: JointState | None = None
        self.published = 0
        kind, leaf = (
            (Float64MultiArray, "commands")
            if controller_type == "forward_command"
            else (JointTrajectory, "joint_trajectory")
        )
        for gantry in GANTRIES:
            node.create_subscription(
                kind,
                f"{gantry.controller}/{leaf}",
                lambda m, g=gantry: self.on_command(g, m),
                QoSProfile(depth=10),
            )
        self.states = node.create_publisher(JointState, "/joint_states", QoSProfile(depth=10))
        node.create_timer(UPDATE_S, self.update)
        node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS, self.on_diagnostics, topic_qos(topics.DIAGNOSTICS)
        )

    def real_mm(self, gantry: Gantry) -> np.ndarray:
        return gantry.wall_mm(self.joints[gantry.x_joint], self.joints[gantry.y_joint])

    def separation(self) -> float:
        real = [self.real_mm(g) for g in GANTRIES]
        return float(min(np.linalg.norm(real[a] - real[b]) for a in range(3) for b in range(a)))

    def frozen(self, camera_id: int) -> bool:
        return self.fault.startswith("frozen") and camera_id == 2 and self.received[2] > 20

    def on_diagnostics(self, message: DiagnosticArray) -> None:
        for status in message.status:
            if status.name.startswith("multicam/magnet_driver_"):
                values = {kv.key: kv.value for kv in status.values}
                self.diagnostics[status.name] = {"message": status.message, **values}

    def on_command(self, gantry: Gantry, message) -> None:
        """A controller's subscription: keep the newest command for the next update."""
        camera_id = gantry.camera_id
        self.received[camera_id] += 1
        if self.controller_type == "forward_command":
            names, values, duration_s = gantry.joints, list(message.data), 0.0
        else:
            point = message.points[-1]
            names, values = list(message.joint_names), list(point.positions)
            duration_s = point.time_from_start.sec + point.time_from_start.nanosec * 1e-9
        command = dict(zip(names, values, strict=True))
        target = gantry.wall_mm(command[gantry.x_joint], command[gantry.y_joint])
        real = self.real_mm(gantry)
        self.commands[camera_id].append((time.monotonic(), target, real))
        self.max_step_mm = max(self.max_step_mm, float(np.max(np.abs(target - real))))
        if self.frozen(camera_id):
            if self.fault_at is None:
                self.fault_at, self.fault_wall = time.monotonic(), time.time()
            return
        lift = command[gantry.lift]
        self.goals[camera_id] = (time.monotonic(), real, target, duration_s, lift)

    def update(self) -> None:
        """The controller manager's update: the controllers, then the broadcaster."""
        now = time.monotonic()
        for gantry in GANTRIES:
            if gantry.camera_id not in self.goals or self.frozen(gantry.camera_id):
                continue
            since, start, target, duration_s, lift = self.goals[gantry.camera_id]
            fraction = 1.0 if duration_s <= 0 else min(1.0, (now - since) / duration_s)
            goal = start + fraction * (target - start)
            if self.fault == "rate_limit":
                real = self.real_mm(gantry)
                goal = real + np.clip(goal - real, -RATE_LIMIT_MM, RATE_LIMIT_MM)
            x_value, y_value = gantry.axis_values(quantise_mm(goal))
            self.joints.update(
                {gantry.x_joint: x_value, gantry.y_joint: y_value, gantry.lift: lift}
            )
        self.min_separation_mm = min(self.min_separation_mm, self.separation())
        self.broadcast()

    def broadcast(self) -> None:
        joints = dict(self.joints)
        if self.fault == "joints_missing":
            joints.pop(GANTRIES[1].y_joint)
        if self.fault.startswith("frozen") and self.frozen(2):
            for joint in GANTRIES[1].joints:
                joints.pop(joint)
        self.published += 1
        for gantry in GANTRIES:
            if self.fault == "mm_not_m" and gantry.joint_units == "m":
                joints[gantry.x_joint] *= 1000.0
                joints[gantry.y_joint] *= 1000.0
            if self.fault == "nan" and self.published % 4 == 0:
                joints[gantry.x_joint] = joints[gantry.y_joint] = float("nan")
        names = list(joints)
        self.rng.shuffle(names)  # any order, changing from message to message
        message = JointState(name=names, position=[float(joints[n]) for n in names])
        message.header.stamp = self.node.get_clock().now().to_msg()
        self.states.publish(message)
        if self.fault == "out_of_order" and self.previous is not None:
            self.states.publish(self.previous)
        self.previous = message
        if (
            self.fault in ("mm_not_m", "joints_missing")
            and self.fault_at is None
            and self.states.get_subscription_count() >= len(GANTRIES)
        ):
            # the drivers are up and hear only unusable states from now on
            self.fault_at, self.fault_wall = time.monotonic(), time.time()


def run_ros2_control_fault(fault: str, out: Path, domain_id: int, env: dict[str, str]):
    """One ``multicam run --driver-backend ros2_control`` against :class:`Ros2ControlStack`."""
    from helpers.fault_suite import run_fault

    parameters = driver_parameters(out.parent / f"{out.name}_drivers.yaml")
    return run_fault(
        fault,
        out,
        domain_id,
        env,
        make_stack=lambda node, _, mode: Ros2ControlStack(node, fault),
        backend="ros2_control",
        extra_arguments=["--driver-params", str(parameters)],
    )


def main(argv: list[str] | None = None) -> int:
    """``PYTHONPATH=test python -m helpers.ros2_control_stand_in [FAULT ...]``: run the
    faults, print the table."""
    from helpers.fault_suite import print_table

    return print_table(
        (argv if argv is not None else sys.argv[1:]) or list(FAULTS), run_ros2_control_fault, FAULTS
    )


if __name__ == "__main__":
    raise SystemExit(main())
