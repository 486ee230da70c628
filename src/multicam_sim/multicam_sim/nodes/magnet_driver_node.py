"""magnet_driver_node: one camera's magnet driver as a managed ROS node (docs/magnet_driver.md).

A lifecycle node over :class:`multicam_sim.magnet.MagnetDriver`: ``configure`` checks the
parameters and connects the backend (:mod:`.magnet_connection`; a bad parameter fails it,
the reason on /diagnostics and ``camera_i/magnet/status``); ``activate`` walks to the start
triangle, then ``ready``; ``deactivate`` holds; ``cleanup`` / ``shutdown`` release; an
error holds, reports, ends unconfigured. ``study:=true``: it starts afresh at each study
episode's ``drivers`` phase. ``autostart`` (the default) configures and activates it:
``ros2 run multicam_sim magnet_driver_node --ros-args -r __node:=magnet_driver_2 -p camera_id:=2``.
"""

from __future__ import annotations

from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros.lifecycle import ManagedNode
from multicam_common.ros.params import Param, declare_all, shared
from multicam_common.ros.qos import topic_qos
from multicam_common.ros.runtime import run_node
from multicam_common.ros.study_follower import READY, follow_study
from multicam_sim.magnet import available_backends, ros2_control
from multicam_sim.nodes.magnet_backend import DriverSettings
from multicam_sim.nodes.magnet_connection import DIAGNOSTICS_PERIOD_S, DriverConnection
from multicam_sim.nodes.magnet_status import DriverReporter

# ("backend" choices are added at run time: the installed entry points)
PARAMETERS = (
    Param("camera_id", 1, "camera whose magnet this node drives", (1, len(topics.CAMERA_IDS))),
    Param("backend", "sim", "magnet backend (entry point group multicam.magnet_backends)"),
    Param("watchdog_s", 1.0, "hold after this long uncommanded", (0.01, 3600.0), read_only=False),
    Param("lag_time_constant_s", 0.0, "sim backend: first-order lag (0 = ideal)", (0.0, 10.0)),
    Param("feedback_timeout_s", 5.0, "wait for a measurement", (0.01, 3600.0), read_only=False),
    Param(
        "command_source",
        "",
        "obey commands only from this node (fully qualified; the graph "
        "sets /multicam/policy_node); '' = any publisher",
    ),
    Param(
        "wait_for_subscribers",
        3,
        "announce ready once the position topic has this many readers "
        "(the sim and the two peers; +1 with the recorder)",
        (0, 100),
    ),
    Param("autostart", True, "configure and activate at start-up (false: ~/change_state)"),
    *shared("mode", "config_file"),
)
BACKEND_CHOICES = {
    "controller_type": ros2_control.CONTROLLER_TYPES,
    "joint_units": tuple(ros2_control.MM_PER_JOINT_UNIT),
}
SETTABLE = ("watchdog_s", "feedback_timeout_s")  # also while configured: the core takes them


class MagnetDriverNode(ManagedNode):
    """Parameters, lifecycle and status of one camera's driver (module docstring)."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("magnet_driver", namespace=topics.NAMESPACE, **node_options)
        choices = {"backend": available_backends()}
        self.values, self.problems = declare_all(self, PARAMETERS, choices)
        self.camera_id = self.values["camera_id"]
        self.backend_parameters: dict[str, Any] = {}
        if self.values["backend"] == "ros2_control":
            table = [Param(*row) for row in ros2_control.parameter_table(self.camera_id)]
            prefix = ros2_control.PREFIX
            self.backend_parameters, problems = declare_all(self, table, BACKEND_CHOICES, prefix)
            self.problems.update({prefix + name: text for name, text in problems.items()})
        self.add_post_set_parameters_callback(self.on_parameters_set)
        status = None  # no camera's status topic for a driver whose camera_id is bad
        if "camera_id" not in self.problems:
            topic = topics.magnet_status(self.camera_id)
            status = self.create_publisher(DiagnosticStatus, topic, topic_qos(topic))
        self.reporter = DriverReporter(self, self.camera_id, status)
        self.connection: DriverConnection | None = None
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.report_unconfigured)
        self.study = follow_study(self, drivers=self.restart)
        if self.values["autostart"]:
            self.bring_up()
        else:
            self.report()

    def configure(self) -> None:
        if self.problems:
            raise ParameterError("; ".join(self.problems.values()))
        names = DriverSettings.__dataclass_fields__.keys() - {"backend_parameters"}
        settings = DriverSettings(
            **{name: self.values[name] for name in names},
            backend_parameters=self.backend_parameters,
        )
        self.connection = DriverConnection(self, settings, self.reporter)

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
            self.connection.announcer.last_status = ("", False, "")  # a transition is news
            self.connection.announcer.publish_status()
        else:
            self.report_unconfigured(news=True)

    def report_unconfigured(self, news: bool = False) -> None:
        """Diagnostics (1 Hz) while there is no connection (a connection has its own)."""
        if self.connection is None:
            values = {"state": self.lifecycle, "ready": "false", "fault": self.problem or ""}
            message = self.problem or f"{self.lifecycle}: not driving the magnet"
            self.reporter.publish(2 if self.problem else 0, message, values, news)

    def on_parameters_set(self, parameters: list[Parameter]) -> None:
        for parameter in (p for p in parameters if p.name in SETTABLE):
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
