"""What a configured magnet driver holds: its backend, its core, its topics and its timer.

:class:`DriverConnection` is made by the driver node's ``configure`` and released by its
``cleanup`` / ``shutdown`` / ErrorProcessing (docs/magnet_driver.md). It subscribes to all
three ``camera_i/cmd`` (obeyed only from ``command_source``:
:mod:`~multicam_sim.nodes.command_source`), the other cameras' ``camera_i/magnet/position``
and ``/multicam/estop``, publishes its own ``camera_i/magnet/position`` at start-up and
after every frame it answers, and runs one timer (watchdog, timeouts, realtime deadlines,
1 Hz diagnostics). A malformed message is a counted rejection
(:class:`~multicam_common.ros.input_guard.InputGuard`), never a crash; any other exception in
a callback is an error of the managed node (``fail``: ErrorProcessing, the magnet holds).
:meth:`DriverConnection.restart` starts afresh on the same topics (a study graph's next
episode, :mod:`multicam_common.ros.study`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Vector3Stamped
from rclpy.node import Node
from std_msgs.msg import Bool

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros import convert
from multicam_common.ros.input_guard import BAD_INPUT_ERRORS, InputGuard, check_finite
from multicam_common.ros.qos import topic_qos
from multicam_common.units import MM_PER_M
from multicam_sim.config import scene_config_file
from multicam_sim.magnet import (
    BackendContext,
    DriverStatus,
    MagnetDriver,
    MagnetError,
    PositionReport,
    load_backend,
)
from multicam_sim.nodes.command_source import CommandSource
from multicam_sim.nodes.magnet_transport import RosJointTransport, RosSetpointTransport

DIAGNOSTICS_PERIOD_S = 1.0
TICK_S = 0.1  # lockstep: watchdog and timeouts need no finer grain


@dataclass(frozen=True)
class DriverSettings:
    """The driver node's parameters as read at configure."""

    camera_id: int
    backend: str
    mode: str
    config_file: str
    watchdog_s: float
    feedback_timeout_s: float
    lag_time_constant_s: float
    command_source: str
    position_subscribers: int
    backend_parameters: dict[str, Any] = field(default_factory=dict)


class DriverConnection:
    """The configured driver of one camera (module docstring).

    Args:
        node: the managed driver node (its ``fail``, ``lifecycle`` and ``problem``).
        settings: its parameters.
        diagnostics: the node's /diagnostics publisher.
        status: the node's ``camera_i/magnet/status`` publisher.

    Raises:
        ParameterError, ConfigError: a parameter, the config file or the backend is bad
            (nothing stays created).
    """

    def __init__(self, node: Node, settings: DriverSettings, diagnostics, status) -> None:
        self.node, self.settings = node, settings
        self.diagnostics, self.status = diagnostics, status
        self.camera_id, self.mode = settings.camera_id, settings.mode
        self._destroy: list[Callable[[], None]] = []
        self.driver: MagnetDriver | None = None
        try:
            self._connect()
        except Exception:
            self.close()
            raise

    def _connect(self) -> None:
        node, settings = self.node, self.settings
        self.config = scene_config_file(settings.config_file)
        self.fps = self.config.fps
        self.guard = InputGuard(node, self.diagnostics)
        self.transports: list = [RosSetpointTransport(node, self.camera_id, self.mode)]
        self._destroy.append(lambda: [t.close() for t in self.transports])

        def joint_transport(backend_settings) -> RosJointTransport:
            self.transports.append(RosJointTransport(node, backend_settings, self.guard.wrap))
            return self.transports[-1]

        self.context = BackendContext(
            camera_id=self.camera_id,
            config=self.config,
            synchronous=self.mode == "lockstep",
            lag_time_constant_s=settings.lag_time_constant_s,
            transport=self.transports[0],
            notify=lambda: self.run(self.driver.on_measurement, time.monotonic()),
            parameters=settings.backend_parameters,
            joint_transport=joint_transport,
        )
        self._make_driver()
        self._destroy.append(lambda: self.driver.backend.close())
        own = topics.magnet_position(self.camera_id)
        qos = topic_qos(own, self.mode)
        self.position_publisher = node.create_publisher(PointStamped, own, qos)
        self._destroy.append(lambda: node.destroy_publisher(self.position_publisher))
        self.commands = CommandSource(node, settings.command_source, self.guard)
        self._destroy.append(self.commands.destroy)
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
        tick_s = TICK_S if self.mode == "lockstep" else 0.5 / self.fps
        timer = node.create_timer(tick_s, self.on_tick)
        self._destroy.append(lambda: node.destroy_timer(timer))
        self.diagnostics_due = 0.0
        self.last_status: tuple[str, bool, str] | None = ("", False, "")
        self.frame0: PositionReport | None = None
        self.heard = False  # every reader of the position topic has matched
        self.on_ready: Callable[[], None] | None = None  # once, when it announces ready
        self.publish(self.driver.start(time.monotonic()))

    def _make_driver(self) -> None:
        """Load the backend and make the driver core (inactive until activated)."""
        settings = self.settings
        try:
            backend = load_backend(settings.backend, self.context)
        except MagnetError as error:
            raise ParameterError(f"parameter backend={settings.backend!r}: {error}") from None
        domain = os.environ.get("ROS_DOMAIN_ID", "0")
        silent = getattr(backend, "silent_description", None) or (
            f"no actuation stack answers on {topics.magnet_setpoint(self.camera_id)}"
        )
        try:
            self.driver = MagnetDriver(
                self.camera_id,
                backend,
                self.config,
                mode=self.mode,
                watchdog_s=settings.watchdog_s,
                feedback_timeout_s=settings.feedback_timeout_s,
                backend_name=settings.backend,
                silent_backend=f"{silent} (domain {domain})",
                active=False,
            )
        except MagnetError as error:
            backend.close()
            raise ParameterError(f"parameter backend={settings.backend!r}: {error}") from None

    def restart(self, on_ready: Callable[[], None]) -> None:
        """Start afresh on the same topics: a new backend and driver core, the magnet read
        again and walked to the start triangle, frame 0 again (as a fresh configure and
        activate); ``on_ready()`` once the driver announces ready again."""
        active = self.driver.active
        self.driver.backend.close()
        self._make_driver()
        self.frame0 = None
        self.last_status = None  # the next status is news (not ready yet)
        self.on_ready = on_ready
        self.publish(self.driver.start(time.monotonic()))
        if active:
            self.activate()

    def subscribe(self, kind: type, topic: str, callback: Callable[[Any], None]) -> None:
        """A guarded subscription with the topic's QoS for this mode, destroyed on close."""
        qos = topic_qos(topic, self.mode)
        subscription = self.node.create_subscription(
            kind, topic, self.guard.wrap(topic, callback), qos
        )
        self._destroy.append(lambda: self.node.destroy_subscription(subscription))

    def run(self, action: Callable[..., list[PositionReport]], *args: Any) -> None:
        """Call the driver core and publish what it reports; an exception that is not bad
        input (which the guard counts) is an error of the managed node."""
        try:
            self.publish(action(*args))
        except BAD_INPUT_ERRORS:
            raise
        except Exception as error:
            self.node.fail(f"{type(error).__name__}: {error}")

    # --- lifecycle ------------------------------------------------------------------------
    def activate(self) -> None:
        self.run(self.driver.activate, time.monotonic())

    def deactivate(self) -> None:
        self.run(self.driver.deactivate, time.monotonic())

    def close(self, hold: bool = False) -> None:
        """Release everything (``hold``: first hold at the measured position)."""
        if hold and self.driver is not None and self.driver.active:
            self.driver.deactivate(time.monotonic())
        for destroy in reversed(self._destroy):
            destroy()
        self._destroy.clear()

    # --- inputs ---------------------------------------------------------------------------
    def on_command(self, camera_id: int, message: Vector3Stamped) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        delta_m = convert.vector_from_message(message)
        frame_id = message.header.frame_id
        self.run(self.driver.on_command, camera_id, frame, delta_m, time.monotonic(), frame_id)

    def on_peer(self, camera_id: int, message: PointStamped) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        position_mm = check_finite(convert.point_from_message(message)[:2] * MM_PER_M, "position")
        frame_id = message.header.frame_id
        now = time.monotonic()
        self.run(self.driver.on_peer_position, camera_id, frame, position_mm, now, frame_id)

    def on_estop(self, message: Bool) -> None:
        self.run(self.driver.set_estop, bool(message.data), time.monotonic())
        self.node.get_logger().warning(f"e-stop {'engaged' if message.data else 'released'}")

    def on_tick(self) -> None:
        for transport in self.transports:
            transport.resend_pending()
        self.commands.retry_pending()
        now = time.monotonic()
        self.run(self.driver.tick, now)
        if self._destroy and now >= self.diagnostics_due:  # (not if the tick failed the node)
            self.diagnostics_due = now + DIAGNOSTICS_PERIOD_S
            self.publish_diagnostics()
            if self.frame0 is not None and self.driver.next_frame == 0:
                self.publish([self.frame0])  # for peers still walking to their start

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
            self.heard = readers >= self.settings.position_subscribers
        return self.heard

    def status_values(self, status: DriverStatus) -> dict[str, str]:
        values = {**status.values, "ready": str(self.announced_ready()).lower()}
        values.update(self.commands.values())
        values.update(self.guard.values() if self.guard.rejected else {})
        return values

    def publish_diagnostics(self) -> None:
        status = self.driver.status()
        key = self.status_key()
        changed = key != self.last_status
        self.last_status = key
        publish_status(
            self.node,
            self.camera_id,
            status.level,
            status.message,
            self.status_values(status),
            self.diagnostics,
            self.status if changed else None,
        )
        if changed and status.values["fault"]:
            self.node.get_logger().error(f"fault: {status.values['fault']}")
        if changed and key[1] and self.on_ready is not None:
            on_ready, self.on_ready = self.on_ready, None
            on_ready()


def publish_status(
    node: Any,
    camera_id: int,
    level: int,
    message: str,
    values: dict[str, str],
    diagnostics: Any,
    status: Any | None,
) -> None:
    """One DiagnosticStatus of driver ``camera_id`` on /diagnostics (and on
    ``camera_i/magnet/status`` when ``status`` is given), with the node's lifecycle state."""
    values = {**values, "lifecycle": node.lifecycle}
    entry = DiagnosticStatus(
        level=bytes([level]),
        name=f"multicam/magnet_driver_{camera_id}",
        message=message,
        hardware_id=f"camera_{camera_id}_magnet",
        values=[KeyValue(key=key, value=value) for key, value in values.items()],
    )
    if status is not None:
        status.publish(entry)
    array = DiagnosticArray(status=[entry])
    array.header.stamp = node.get_clock().now().to_msg()
    diagnostics.publish(array)
