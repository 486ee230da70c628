"""The ``ros2_control`` magnet backend: joint commands out, ``sensor_msgs/JointState`` in.

A lab's actuation stack built on ros2_control moves each magnet with a position controller
and reports every joint through joint_state_broadcaster. This backend speaks that stack's
own interfaces (docs/magnet_driver.md), so no adapter node sits between the driver's
checks and the hardware:

- commands to the camera's controller: ``std_msgs/Float64MultiArray`` on
  ``<controller_name>/commands`` (forward_command_controller, e.g.
  ``position_controllers/JointGroupPositionController``), or a one-point
  ``trajectory_msgs/JointTrajectory`` on ``<controller_name>/joint_trajectory``
  (joint_trajectory_controller), positions in the controller's joint order;
- state from ``sensor_msgs/JointState`` on ``/joint_states``: any number of joints, in any
  order, at the stack's own rate; only this camera's joints are read.

The wall position (x, y) in mm of a joint state is ``sign * joint * scale + offset`` per
axis (``scale`` 1000 for joints in metres, 1 in mm). A controller joint that is neither the
x nor the y joint is commanded its own measured position (it holds).

Safety is the driver's (:mod:`~multicam_sim.magnet.limits`); this backend adds the stack's
side of it. At most one command is in flight: the driver computes the next one from the
measurement that answers the last. A joint state answers a command when it is newer than
the newest state known when the command was sent and shows the magnet either at the
target or standing still there for ``state_settle_s`` (both within
``position_tolerance_mm``): a slow stack is reported where it stopped, never where it was
told to go, and the next command is within the limit of where the magnet really is (a
magnet still on its way would have moved on by the time the command arrives). A state
that lacks some of the camera's joints, has a non-finite or implausible (beyond twice the
workspace: mm sent as m) position, or is stamped older than the newest is counted in
:attr:`Ros2ControlBackend.rejected_feedback` and ignored; a state without any of the
camera's joints is another robot's and is skipped. A stack that
stamps nothing (stamp 0) is timed by arrival. No rclpy: the ROS side is the node's
:class:`JointTransport`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from multicam_common.units import MM_PER_M, quantise_mm
from multicam_sim.config import SceneConfig
from multicam_sim.magnet.backends import BackendContext
from multicam_sim.magnet.limits import (
    FEEDBACK_RANGE_FACTOR,
    JOINT_STATE_REJECT_REASONS,
    MALFORMED,
    MISSING_JOINT,
    NOT_FINITE,
    OUT_OF_ORDER,
    OUT_OF_RANGE,
    STAMP_TOLERANCE_S,
    BackendLoadError,
    DriverParameterError,
    MagnetError,
)

FORWARD_COMMAND = "forward_command"  # std_msgs/Float64MultiArray on <controller>/commands
JOINT_TRAJECTORY = "joint_trajectory"  # trajectory_msgs/JointTrajectory on .../joint_trajectory
CONTROLLER_TYPES = (FORWARD_COMMAND, JOINT_TRAJECTORY)
CONTROLLER_TOPICS = {FORWARD_COMMAND: "commands", JOINT_TRAJECTORY: "joint_trajectory"}
MM_PER_JOINT_UNIT = {"m": MM_PER_M, "mm": 1.0}
PREFIX = "ros2_control."  # the ROS parameters' prefix, also in every error message

# The backend's parameters (ROS: ``ros2_control.<name>``): name, default, description.
# ``{camera}`` in a default is the camera id.
PARAMETERS: tuple[tuple[str, Any, str], ...] = (
    (
        "controller_type",
        FORWARD_COMMAND,
        "forward_command (Float64MultiArray) or joint_trajectory (JointTrajectory)",
    ),
    (
        "controller_name",
        "/camera_{camera}_magnet_controller",
        "the camera's controller (fully qualified); commands go to its ~/commands or "
        "~/joint_trajectory",
    ),
    ("controller_topic", "", "the command topic ('' = from controller_name and type)"),
    ("joint_states_topic", "/joint_states", "sensor_msgs/JointState of the stack"),
    (
        "joints",
        ["camera_{camera}_magnet_x", "camera_{camera}_magnet_y"],
        "the controller's joints, in its order",
    ),
    ("x_joint", "", "the joint that moves the wall x axis ('' = the first of joints)"),
    ("y_joint", "", "the joint that moves the wall y axis ('' = the second of joints)"),
    ("joint_units", "m", "m or mm: the unit of the x and y joints' positions"),
    ("axis_signs", [1.0, 1.0], "wall axis = sign * joint (+1.0 or -1.0 per axis) + offset"),
    ("axis_offsets_mm", [0.0, 0.0], "wall (x, y) in mm where both joints read 0"),
    (
        "state_settle_s",
        0.1,
        "a magnet that stood still this long (stack time) answers a command off its target; "
        "longer than the stack takes to start moving",
    ),
    (
        "position_tolerance_mm",
        0.001,
        "at the target, or standing still, within this (above the encoders' noise)",
    ),
    (
        "trajectory_duration_s",
        0.0,
        "joint_trajectory: time_from_start of the point (0 = one frame)",
    ),
)


class StackStateError(MagnetError):
    """The backend was asked to command a magnet it has no joint state of yet."""


class JointTransport(Protocol):
    """How the backend talks to a ros2_control stack (the node provides it over ROS).

    ``publish_command(positions)`` sends the controller's joint positions (its joint order,
    joint units); ``subscribe_states(handler)`` registers ``handler(names, positions,
    stamp_s, now_s)`` for every JointState (``now_s`` the arrival time, monotonic). A
    transport that may keep a command until the controller has subscribed says so with a
    ``pending`` attribute (True while kept): no joint state answers a command not sent.
    """

    def publish_command(self, positions: Sequence[float]) -> None: ...

    def subscribe_states(
        self, handler: Callable[[Sequence[str], Sequence[float], float, float], None]
    ) -> None: ...


def _pair(values: Any, name: str) -> tuple[float, float]:
    pair = tuple(float(v) for v in values)
    if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
        raise DriverParameterError(name, list(values), "must be two finite numbers (x, y)")
    return pair  # type: ignore[return-value]


@dataclass(frozen=True)
class JointMap:
    """How one camera's wall axes map onto the stack's joints.

    Attributes:
        joints: the controller's joints, in the order of its commands.
        x_joint, y_joint: the joints that move the wall x and y axes (among ``joints``).
        joint_units: ``m`` or ``mm``, the unit of the x and y joints.
        axis_signs: +1.0 or -1.0 per axis (a joint that runs against the wall axis).
        axis_offsets_mm: the wall (x, y) in mm where both joints read 0.
    """

    joints: tuple[str, ...]
    x_joint: str
    y_joint: str
    joint_units: str = "m"
    axis_signs: tuple[float, float] = (1.0, 1.0)
    axis_offsets_mm: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.joints or len(set(self.joints)) != len(self.joints) or "" in self.joints:
            raise DriverParameterError(
                f"{PREFIX}joints", list(self.joints), "must be distinct names"
            )
        for name, joint in (("x_joint", self.x_joint), ("y_joint", self.y_joint)):
            if joint not in self.joints:
                raise DriverParameterError(PREFIX + name, joint, f"must be one of {self.joints}")
        if self.x_joint == self.y_joint:
            raise DriverParameterError(f"{PREFIX}y_joint", self.y_joint, "must differ from x_joint")
        if self.joint_units not in MM_PER_JOINT_UNIT:
            raise DriverParameterError(f"{PREFIX}joint_units", self.joint_units, "must be m or mm")
        if any(sign not in (1.0, -1.0) for sign in _pair(self.axis_signs, f"{PREFIX}axis_signs")):
            raise DriverParameterError(
                f"{PREFIX}axis_signs", list(self.axis_signs), "must be +1 or -1"
            )
        _pair(self.axis_offsets_mm, f"{PREFIX}axis_offsets_mm")

    @property
    def axis_joints(self) -> tuple[str, str]:
        return self.x_joint, self.y_joint

    def wall_mm(self, axis_values: np.ndarray) -> np.ndarray:
        """The wall (x, y) in mm of the x and y joints' positions (joint units)."""
        scale = MM_PER_JOINT_UNIT[self.joint_units]
        return quantise_mm(
            np.asarray(self.axis_signs) * np.asarray(axis_values, dtype=np.float64) * scale
            + np.asarray(self.axis_offsets_mm)
        )

    def axis_values(self, wall_mm: np.ndarray) -> np.ndarray:
        """The x and y joints' positions (joint units) that put the magnet at ``wall_mm``."""
        scale = MM_PER_JOINT_UNIT[self.joint_units]
        offsets = np.asarray(self.axis_offsets_mm)
        return (
            (np.asarray(wall_mm, dtype=np.float64) - offsets) / scale * np.asarray(self.axis_signs)
        )

    def command(self, wall_mm: np.ndarray, measured: Mapping[str, float]) -> list[float]:
        """The controller's positions for ``wall_mm``; its other joints hold ``measured``."""
        x_value, y_value = self.axis_values(wall_mm)
        values = {**measured, self.x_joint: float(x_value), self.y_joint: float(y_value)}
        return [values[joint] for joint in self.joints]


@dataclass(frozen=True)
class Ros2ControlSettings:
    """The backend's parameters, checked (:data:`PARAMETERS` documents each)."""

    controller_type: str
    command_topic: str
    joint_states_topic: str
    joint_map: JointMap
    state_settle_s: float
    position_tolerance_mm: float
    trajectory_duration_s: float

    @classmethod
    def from_parameters(
        cls, parameters: Mapping[str, Any], camera_id: int, fps: float
    ) -> Ros2ControlSettings:
        """Settings from ``parameters`` (missing names take :data:`PARAMETERS`' defaults).

        Raises:
            DriverParameterError: a value is out of range (the message names it).
        """
        value = {
            name: parameters.get(name, default_value(name, camera_id)) for name, _, _ in PARAMETERS
        }
        kind = value["controller_type"]
        if kind not in CONTROLLER_TYPES:
            raise DriverParameterError(
                f"{PREFIX}controller_type", kind, f"must be one of {', '.join(CONTROLLER_TYPES)}"
            )
        name = str(value["controller_name"]).rstrip("/")
        topic = value["controller_topic"] or f"{name}/{CONTROLLER_TOPICS[kind]}"
        for key, text in (
            ("controller_topic", topic),
            ("joint_states_topic", value["joint_states_topic"]),
        ):
            if not str(text).startswith("/"):
                raise DriverParameterError(
                    PREFIX + key, text, "must be a fully qualified topic name"
                )
        joints = tuple(str(joint) for joint in value["joints"])
        joint_map = JointMap(
            joints=joints,
            x_joint=value["x_joint"] or (joints[0] if joints else ""),
            y_joint=value["y_joint"] or (joints[1] if len(joints) > 1 else ""),
            joint_units=value["joint_units"],
            axis_signs=_pair(value["axis_signs"], f"{PREFIX}axis_signs"),
            axis_offsets_mm=_pair(value["axis_offsets_mm"], f"{PREFIX}axis_offsets_mm"),
        )
        for key in ("state_settle_s", "position_tolerance_mm", "trajectory_duration_s"):
            number = float(value[key])
            if (
                not math.isfinite(number)
                or number < 0
                or (key != "trajectory_duration_s" and number == 0)
            ):
                raise DriverParameterError(PREFIX + key, number, "must be finite, > 0")
        duration = float(value["trajectory_duration_s"]) or 1.0 / fps
        return cls(
            kind,
            topic,
            value["joint_states_topic"],
            joint_map,
            float(value["state_settle_s"]),
            float(value["position_tolerance_mm"]),
            duration,
        )


def parameter_table(camera_id: int) -> list[tuple[str, Any, str]]:
    """:data:`PARAMETERS` with camera ``camera_id``'s defaults (what a node declares)."""
    return [(name, default_value(name, camera_id), text) for name, _, text in PARAMETERS]


def default_value(name: str, camera_id: int) -> Any:
    """The default of backend parameter ``name`` for camera ``camera_id``."""
    default = {entry[0]: entry[1] for entry in PARAMETERS}[name]
    if isinstance(default, str):
        return default.format(camera=camera_id)
    if isinstance(default, list):
        return [v.format(camera=camera_id) if isinstance(v, str) else v for v in default]
    return default


class Ros2ControlBackend:
    """A ros2_control stack: controller commands out, joint states in (module docstring).

    Args:
        settings: the checked parameters.
        transport: the ROS side (:class:`JointTransport`).
        notify: called when a joint state was accepted (the driver retries its answer).
        config: the scene (workspace, for the plausibility check).
    """

    asynchronous = True  # states arrive on their own: the driver watches their age
    feedback_reject_reasons = JOINT_STATE_REJECT_REASONS

    def __init__(
        self,
        settings: Ros2ControlSettings,
        transport: JointTransport,
        notify: Callable[[], None] | None = None,
        config: SceneConfig | None = None,
    ) -> None:
        config = config or SceneConfig()
        self.settings = settings
        self._map = settings.joint_map
        self._transport = transport
        self._notify = notify or (lambda: None)
        self._plausible_mm = FEEDBACK_RANGE_FACTOR * np.array(
            [config.workspace_x_mm, config.workspace_y_mm]
        )
        self._needed = tuple(dict.fromkeys((*self._map.axis_joints, *self._map.joints)))
        self._latest_mm: np.ndarray | None = None
        self._latest_joints: dict[str, float] = {}
        self._latest_time_s = -math.inf
        self._answered = True
        self._reference_time_s = -math.inf  # the newest state's time when the command went
        self._still: tuple[float, np.ndarray] | None = None  # (since, where) after the command
        self._target_mm: np.ndarray | None = None
        self._command: list[float] | None = None
        self.state_count = 0
        self.rejected_feedback: Counter = Counter()
        self.silent_description = (
            f"no actuation stack answers on {settings.command_topic}: no valid joint state of "
            f"{', '.join(self._map.axis_joints)} on {settings.joint_states_topic}"
        )
        transport.subscribe_states(self.on_joint_state)

    @classmethod
    def from_context(cls, context: BackendContext) -> Ros2ControlBackend:
        """The entry point factory: parameters from ``context.parameters`` (the node's
        ``ros2_control.*``), the transport from ``context.joint_transport(settings)``."""
        settings = Ros2ControlSettings.from_parameters(
            context.parameters, context.camera_id, context.config.fps
        )
        if context.joint_transport is None:
            raise BackendLoadError(
                "the ros2_control magnet backend needs a joint transport (run it in "
                "magnet_driver_node, which provides one over ROS topics)"
            )
        transport = context.joint_transport(settings)
        return cls(settings, transport, context.notify, context.config)

    def on_joint_state(
        self, names: Sequence[str], positions: Sequence[float], stamp_s: float, now_s: float
    ) -> None:
        """A JointState from the stack (called by the transport)."""
        names = list(names)
        if len(names) != len(positions) or len(set(names)) != len(names):
            self.rejected_feedback[MALFORMED] += 1
            return
        index = {name: i for i, name in enumerate(names)}
        present = [joint in index for joint in self._needed]
        if not any(present):
            return  # another robot's (or camera's) joints
        if not all(present):
            self.rejected_feedback[MISSING_JOINT] += 1
            return
        values = np.array([positions[index[joint]] for joint in self._needed], dtype=np.float64)
        wall = self._map.wall_mm(values[:2]) if np.all(np.isfinite(values)) else None
        time_s = float(stamp_s) if stamp_s > 0 else float(now_s)
        reason = None
        if wall is None:
            reason = NOT_FINITE
        elif np.any(np.abs(wall) > self._plausible_mm):
            reason = OUT_OF_RANGE
        elif time_s < self._latest_time_s - STAMP_TOLERANCE_S:
            reason = OUT_OF_ORDER
        if reason is not None:
            self.rejected_feedback[reason] += 1
            return
        self._latest_mm = wall
        self._latest_joints = dict(zip(self._needed, values.tolist(), strict=True))
        self._latest_time_s = max(self._latest_time_s, time_s)
        self.state_count += 1
        if not self._answered and self._answers(time_s, wall):
            self._answered = True
        self._notify()

    def _answers(self, time_s: float, wall_mm: np.ndarray) -> bool:
        if getattr(self._transport, "pending", False):  # not sent yet: nothing can answer
            self._reference_time_s = time_s
            return False
        if time_s <= self._reference_time_s + STAMP_TOLERANCE_S:
            return False  # not newer than what was known when the command went
        tolerance = self.settings.position_tolerance_mm
        if np.all(np.abs(wall_mm - self._target_mm) <= tolerance):
            return True
        if self._still is None or np.any(np.abs(wall_mm - self._still[1]) > tolerance):
            self._still = (time_s, wall_mm)  # it moved: standing still from now on, if at all
        return time_s - self._still[0] >= self.settings.state_settle_s - STAMP_TOLERANCE_S

    def start(self, initial_mm: np.ndarray, time_s: float) -> None:
        """Nothing is sent: the driver first reads where the magnet is (the first state)."""

    def command(self, target_mm: np.ndarray, time_s: float) -> None:
        """Command the controller to ``target_mm``; the next joint state answering it counts."""
        if self._latest_mm is None:
            raise StackStateError("a ros2_control magnet is commanded before any joint state")
        target = quantise_mm(np.asarray(target_mm, dtype=np.float64).reshape(2))
        self._answered = False
        self._reference_time_s = self._latest_time_s
        self._still = None
        self._publish(target)

    def resend(self) -> None:
        """Publish the unanswered command again (a controller that restarted lost it)."""
        if not self._answered and self._command is not None:
            self._transport.publish_command(self._command)

    def position_mm(self, time_s: float) -> np.ndarray | None:
        """The newest measured position, or ``None`` while the last command is unanswered."""
        if self._latest_mm is None or not self._answered:
            return None
        return self._latest_mm.copy()

    def hold(self, time_s: float) -> None:
        """Command the newest measured position (the magnet stops there).

        It starts no new exchange: a state still due for the command in flight answers
        the hold as well.
        """
        if self._latest_mm is not None:
            self._publish(self._latest_mm.copy())

    def close(self) -> None:
        """The transport belongs to the node; nothing to release here."""

    def _publish(self, target_mm: np.ndarray) -> None:
        self._target_mm = target_mm
        self._command = self._map.command(target_mm, self._latest_joints)
        self._transport.publish_command(self._command)
