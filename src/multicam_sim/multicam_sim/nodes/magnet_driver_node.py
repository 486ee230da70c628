"""magnet_driver_node: one camera's magnet driver as a ROS node (docs/magnet_driver.md).

A thin shell over :class:`multicam_sim.magnet.MagnetDriver`. Subscribes to all three
``camera_i/cmd`` (the joint clamp needs every camera's step, so that the three drivers
decide alike and a lockstep run equals the in-process episode), the other cameras'
``camera_i/magnet/position`` and ``/multicam/estop``; commands are obeyed only from the
``command_source`` node when it is set (:mod:`~multicam_sim.nodes.command_source`).
Publishes its own ``camera_i/magnet/position`` (PointStamped, frame abdominal_wall, metres)
at start-up and after every frame it answers, its state on ``camera_i/magnet/status``
(latched, on every change: the sim's start handshake and fault signal) and
``/diagnostics``. One timer
(watchdog, timeouts, realtime deadlines, diagnostics). A malformed message is a counted
rejection (:class:`~multicam_common.ros.runtime.InputGuard`), never a crash.

Run one per camera, each with its own node name:
``ros2 run multicam_sim magnet_driver_node --ros-args -r __node:=magnet_driver_2 -p camera_id:=2``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Bool

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros import convert
from multicam_common.ros.params import declare, declare_shared, install_choice_check
from multicam_common.ros.qos import topic_qos
from multicam_common.ros.runtime import InputGuard, check_finite, run_node
from multicam_common.units import MM_PER_M
from multicam_sim.config import scene_config_file
from multicam_sim.magnet import (
    BackendContext,
    MagnetDriver,
    MagnetError,
    PositionReport,
    available_backends,
    load_backend,
)
from multicam_sim.nodes.command_source import CommandSource
from multicam_sim.nodes.magnet_transport import RosSetpointTransport

DIAGNOSTICS_PERIOD_S = 1.0
TICK_S = 0.1  # lockstep: watchdog and timeouts need no finer grain
# name, default, description, declare() options ("backend" choices are added at run time)
PARAMETERS: tuple[tuple[str, object, str, dict], ...] = (
    ("camera_id", 1, "camera whose magnet this node drives",
     {"integer_range": (1, len(topics.CAMERA_IDS)), "read_only": True}),
    ("backend", "sim", "magnet backend (entry point group multicam.magnet_backends)",
     {"read_only": True}),
    ("watchdog_s", 1.0, "hold position after this long without a command",
     {"float_range": (0.01, 3600.0)}),
    ("lag_time_constant_s", 0.0, "sim backend: first-order lag (0 = ideal)",
     {"float_range": (0.0, 10.0), "read_only": True}),
    ("feedback_timeout_s", 5.0, "stop waiting for the backend's measurement after this long",
     {"float_range": (0.01, 3600.0)}),
    ("command_source", "", "obey commands only from this node (fully qualified; the graph "
     "sets /multicam/policy_node); '' = any publisher", {"read_only": True}),
    ("position_subscribers", 3, "announce ready once the position topic has this many readers "
     "(the sim and the two peers; +1 with the recorder)",
     {"integer_range": (0, 100), "read_only": True}),
)  # fmt: skip


class MagnetDriverNode(Node):
    """Parameters, publishers and subscriptions around one :class:`MagnetDriver`."""

    def __init__(self, **node_options: Any) -> None:
        # node_options: rclpy Node keywords (a container passes each node its own cli_args).
        super().__init__("magnet_driver", namespace=topics.NAMESPACE, **node_options)
        backends = available_backends()
        choices = {"backend": backends}
        value = {
            name: declare(self, name, default, text, **{"choices": choices.get(name), **options})
            for name, default, text, options in PARAMETERS
        }
        install_choice_check(self, choices)
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self.mode, config_file = declare_shared(self, "mode", "config_file")
        self.camera_id = value["camera_id"]
        self.config = scene_config_file(config_file)
        self.fps = self.config.fps
        self.transport = RosSetpointTransport(self, self.camera_id, self.mode)
        context = BackendContext(
            camera_id=self.camera_id,
            config=self.config,
            synchronous=self.mode == "lockstep",
            lag_time_constant_s=value["lag_time_constant_s"],
            transport=self.transport,
            notify=self.on_measurement,
        )
        try:
            backend = load_backend(value["backend"], context)
        except MagnetError as error:
            raise ParameterError(f"parameter backend={value['backend']!r}: {error}") from None
        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        silent = (
            f"no actuation stack answers on {topics.magnet_setpoint(self.camera_id)} "
            f"(domain {domain})"
        )
        try:
            self.driver = MagnetDriver(
                self.camera_id,
                backend,
                self.config,
                mode=self.mode,
                watchdog_s=value["watchdog_s"],
                feedback_timeout_s=value["feedback_timeout_s"],
                backend_name=value["backend"],
                silent_backend=silent,
            )
        except MagnetError as error:
            raise ParameterError(str(error)) from None
        self.position_subscribers = value["position_subscribers"]
        own = topics.magnet_position(self.camera_id)
        self.position_publisher = self.create_publisher(
            PointStamped, own, topic_qos(own, self.mode)
        )
        status_topic = topics.magnet_status(self.camera_id)
        self.status_publisher = self.create_publisher(
            DiagnosticStatus, status_topic, topic_qos(status_topic)
        )
        self.diagnostics_publisher = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topic_qos(topics.DIAGNOSTICS)
        )
        self.guard = InputGuard(self, self.diagnostics_publisher)
        self.commands = CommandSource(self, value["command_source"], self.guard)
        for i in topics.CAMERA_IDS:
            cmd = topics.camera_cmd(i)  # obeyed from command_source only (docs/safety.md)
            on_command = self.guard.wrap(cmd, lambda m, i=i: self.on_command(i, m))
            self.commands.subscribe(Vector3Stamped, cmd, topic_qos(cmd, self.mode), on_command)
            if i != self.camera_id:
                self.subscribe(
                    PointStamped, topics.magnet_position(i), lambda m, i=i: self.on_peer(i, m)
                )
        self.subscribe(Bool, topics.ESTOP, self.on_estop)
        # One timer: realtime needs half a frame for its deadlines, lockstep much less.
        self.tick_s = TICK_S if self.mode == "lockstep" else 0.5 / self.fps
        self.tick_timer = self.create_timer(self.tick_s, self.on_tick)
        self.diagnostics_due = 0.0
        self.last_status: tuple[str, bool, str] = ("", False, "")
        self.frame0: PositionReport | None = None
        self.heard = False  # every reader of the position topic has matched
        self.publish(self.driver.start(time.monotonic()))

    def subscribe(self, kind: type, topic: str, callback: Callable[[object], None]) -> None:
        """A guarded subscription with the topic's QoS for this mode (kept by the node)."""
        qos = topic_qos(topic, self.mode)
        self.create_subscription(kind, topic, self.guard.wrap(topic, callback), qos)

    # --- inputs ---------------------------------------------------------------------------
    def on_command(self, camera_id: int, message: Vector3Stamped) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        delta_m = convert.vector_from_message(message)
        now = time.monotonic()
        frame_id = message.header.frame_id
        self.publish(self.driver.on_command(camera_id, frame, delta_m, now, frame_id))

    def on_peer(self, camera_id: int, message: PointStamped) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        position_mm = check_finite(convert.point_from_message(message)[:2] * MM_PER_M, "position")
        frame_id = message.header.frame_id
        self.publish(
            self.driver.on_peer_position(camera_id, frame, position_mm, time.monotonic(), frame_id)
        )

    def on_estop(self, message: Bool) -> None:
        self.publish(self.driver.set_estop(bool(message.data), time.monotonic()))
        self.get_logger().warning(f"e-stop {'engaged' if message.data else 'released'}")

    def on_measurement(self) -> None:
        self.publish(self.driver.on_measurement(time.monotonic()))

    def on_tick(self) -> None:
        self.transport.resend_pending()
        self.commands.retry_pending()
        now = time.monotonic()
        self.publish(self.driver.tick(now))
        if now >= self.diagnostics_due:
            self.diagnostics_due = now + DIAGNOSTICS_PERIOD_S
            self.publish_diagnostics()
            if self.frame0 is not None and self.driver.next_frame == 0:
                self.publish([self.frame0])  # for peers still walking to their start

    def on_parameters_set(self, parameters: list[Parameter]) -> None:
        for parameter in parameters:
            if parameter.name in ("watchdog_s", "feedback_timeout_s"):
                setattr(self.driver, parameter.name, float(parameter.value))

    # --- outputs --------------------------------------------------------------------------
    def publish(self, reports: list[PositionReport]) -> None:
        for report in reports:
            if report.frame == 0:
                self.frame0 = report
            header = convert.header(report.frame, self.fps, topics.WALL_FRAME)
            self.position_publisher.publish(
                convert.point_to_message(report.position_mm / MM_PER_M, header)
            )
        if self.status_key() != self.last_status:
            self.publish_diagnostics()

    def status_key(self) -> tuple[str, bool, str]:
        """What makes a new camera_i/magnet/status message: state, ready, fault."""
        return (self.driver.state, self.announced_ready(), self.driver.fault or "")

    def announced_ready(self) -> bool:
        """At the start corner and heard by every reader of the position topic."""
        if not self.driver.ready:
            return False
        if not self.heard:  # (once every reader has matched, stay announced: cheap ticks)
            readers = self.position_publisher.get_subscription_count()
            self.heard = readers >= self.position_subscribers
        return self.heard

    def status_message(self, status=None) -> DiagnosticStatus:
        """The driver's state as one DiagnosticStatus (also on camera_i/magnet/status)."""
        status = status or self.driver.status()
        values = {**status.values, "ready": str(self.announced_ready()).lower()}
        values.update(self.commands.values())
        values.update(self.guard.values() if self.guard.rejected else {})
        return DiagnosticStatus(
            level=bytes([status.level]),
            name=f"multicam/magnet_driver_{self.camera_id}",
            message=status.message,
            hardware_id=f"camera_{self.camera_id}_magnet",
            values=[KeyValue(key=key, value=value) for key, value in values.items()],
        )

    def publish_diagnostics(self, status=None) -> None:
        status = status or self.driver.status()
        entry = self.status_message(status)
        key = self.status_key()
        if key != self.last_status:
            self.last_status = key
            self.status_publisher.publish(entry)
            if status.values["fault"]:
                self.get_logger().error(f"fault: {status.values['fault']}")
        array = DiagnosticArray(status=[entry])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diagnostics_publisher.publish(array)

    def destroy_node(self) -> None:
        self.driver.backend.close()
        self.commands.destroy()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_sim magnet_driver_node``."""
    return run_node(MagnetDriverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
