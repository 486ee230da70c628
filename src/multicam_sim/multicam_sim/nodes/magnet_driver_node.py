"""magnet_driver_node: one camera's magnet driver as a managed ROS node (docs/magnet_driver.md).

A lifecycle node (``rclpy.lifecycle``: ``~/change_state``, ``~/get_state``,
``~/get_available_transitions``, ``~/transition_event``) over
:class:`multicam_sim.magnet.MagnetDriver`:

- ``configure``: read and check the parameters, connect the backend, read the magnet
  (:class:`~multicam_sim.nodes.magnet_connection.DriverConnection`); a bad parameter
  fails the transition with the reason on /diagnostics and ``camera_i/magnet/status``;
- ``activate``: the start handshake (walk to the start triangle, ``ready``), then normal
  operation; again after a deactivate: on from the measured position;
- ``deactivate``: hold at the measured position, then send nothing (frames are answered
  with the held position);
- ``cleanup`` / ``shutdown``: release the backend (shutdown holds first);
- an error in any state: ErrorProcessing, the magnet holds, the cause on diagnostics, then
  unconfigured.

With ``study:=true`` (a study graph, :mod:`multicam_common.ros.study`) an active driver
starts afresh at each episode's ``drivers`` phase (same topics, a new backend and core: the
start triangle, frame 0) and reports ``ready`` once it announces ready again.

With ``autostart`` (the default) the node configures and activates itself, so ``ros2 run
multicam_sim magnet_driver_node`` runs at once; a bad parameter then ends it with status 2
and the reason. Run one per camera, each with its own node name:
``ros2 run multicam_sim magnet_driver_node --ros-args -r __node:=magnet_driver_2 -p camera_id:=2``.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros.lifecycle import ManagedNode
from multicam_common.ros.params import declare_all, install_choice_check, shared_table
from multicam_common.ros.qos import topic_qos
from multicam_common.ros.runtime import run_node
from multicam_common.ros.study import READY, StudyFollower, declare_study
from multicam_sim.magnet import available_backends, ros2_control
from multicam_sim.nodes.magnet_connection import (
    DIAGNOSTICS_PERIOD_S,
    DriverConnection,
    DriverSettings,
    publish_status,
)

# name, default, description, declare() options ("backend" choices are added at run time)
PARAMETERS: tuple[tuple[str, object, str, dict], ...] = (
    (
        "camera_id",
        1,
        "camera whose magnet this node drives",
        {"integer_range": (1, len(topics.CAMERA_IDS)), "read_only": True},
    ),
    (
        "backend",
        "sim",
        "magnet backend (entry point group multicam.magnet_backends)",
        {"read_only": True},
    ),
    (
        "watchdog_s",
        1.0,
        "hold position after this long without a command",
        {"float_range": (0.01, 3600.0)},
    ),
    (
        "lag_time_constant_s",
        0.0,
        "sim backend: first-order lag (0 = ideal)",
        {"float_range": (0.0, 10.0), "read_only": True},
    ),
    (
        "feedback_timeout_s",
        5.0,
        "stop waiting for the backend's measurement after this long",
        {"float_range": (0.01, 3600.0)},
    ),
    (
        "command_source",
        "",
        "obey commands only from this node (fully qualified; the graph "
        "sets /multicam/policy_node); '' = any publisher",
        {"read_only": True},
    ),
    (
        "position_subscribers",
        3,
        "announce ready once the position topic has this many readers "
        "(the sim and the two peers; +1 with the recorder)",
        {"integer_range": (0, 100), "read_only": True},
    ),
    (
        "autostart",
        True,
        "configure and activate at start-up (false: wait for ~/change_state)",
        {"read_only": True},
    ),
)
BACKEND_CHOICES = {
    "controller_type": ros2_control.CONTROLLER_TYPES,
    "joint_units": tuple(ros2_control.MM_PER_JOINT_UNIT),
}


class MagnetDriverNode(ManagedNode):
    """Parameters, lifecycle and status of one camera's driver (module docstring)."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("magnet_driver", namespace=topics.NAMESPACE, **node_options)
        choices = {"backend": available_backends()}
        self.values, self.problems = declare_all(self, PARAMETERS, choices)
        install_choice_check(self, choices)
        shared, problems = declare_all(self, shared_table("mode", "config_file"))
        self.values.update(shared)
        self.problems.update(problems)
        self.backend_parameters: dict[str, Any] = {}
        if self.values["backend"] == "ros2_control":
            table = [
                (*entry, {"read_only": True})
                for entry in ros2_control.parameter_table(self.values["camera_id"])
            ]
            self.backend_parameters, problems = declare_all(
                self, table, BACKEND_CHOICES, ros2_control.PREFIX
            )
            self.problems.update({ros2_control.PREFIX + k: v for k, v in problems.items()})
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self.camera_id = self.values["camera_id"]
        self.diagnostics = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topic_qos(topics.DIAGNOSTICS)
        )
        self.status = None  # no camera's status topic for a driver whose camera_id is bad
        if "camera_id" not in self.problems:
            status_topic = topics.magnet_status(self.camera_id)
            self.status = self.create_publisher(
                DiagnosticStatus, status_topic, topic_qos(status_topic)
            )
        self.connection: DriverConnection | None = None
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.report_unconfigured)
        self.study = StudyFollower(self, drivers=self.restart) if declare_study(self) else None
        if self.values["autostart"]:
            self.bring_up()
        else:
            self.report()

    # --- the lifecycle (multicam_common.ros.lifecycle.ManagedNode) ------------------------
    def configure(self) -> None:
        if self.problems:
            raise ParameterError("; ".join(self.problems.values()))
        names = DriverSettings.__dataclass_fields__.keys() - {"backend_parameters"}
        settings = DriverSettings(
            **{name: self.values[name] for name in names},
            backend_parameters=self.backend_parameters,
        )
        self.connection = DriverConnection(self, settings, self.diagnostics, self.status)

    def activate(self) -> None:
        self.connection.activate()

    def deactivate(self) -> None:
        self.connection.deactivate()

    def release(self, hold: bool = False) -> None:
        connection, self.connection = self.connection, None
        if connection is not None:
            connection.close(hold)

    def restart(self, spec: dict[str, Any]) -> None:
        """A study graph's next episode: start afresh (module docstring)."""
        if self.connection is None or self.lifecycle != "active":
            self.get_logger().error(f"study episode {spec['index']}: not active ({self.lifecycle})")
            return
        self.connection.restart(lambda: self.study.report(READY))

    def report(self) -> None:
        """The state on /diagnostics and ``camera_i/magnet/status`` (after a transition)."""
        if self.connection is not None:
            self.connection.last_status = ("", False, "")  # a transition is always news
            self.connection.publish_diagnostics()
        else:
            self.report_unconfigured(self.status)

    def report_unconfigured(self, status=None) -> None:
        """Diagnostics (1 Hz) while there is no connection (a connection has its own)."""
        if self.connection is None:
            values = {"state": self.lifecycle, "ready": "false", "fault": self.problem or ""}
            message = self.problem or f"{self.lifecycle}: not driving the magnet"
            publish_status(
                self,
                self.camera_id,
                2 if self.problem else 0,
                message,
                values,
                self.diagnostics,
                status,
            )

    def on_parameters_set(self, parameters: list[Parameter]) -> None:
        for parameter in parameters:
            if parameter.name in ("watchdog_s", "feedback_timeout_s"):
                self.values[parameter.name] = float(parameter.value)
                if self.connection is not None:
                    setattr(self.connection.driver, parameter.name, float(parameter.value))

    def destroy_node(self) -> None:
        self.release()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_sim magnet_driver_node``."""
    return run_node(MagnetDriverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
