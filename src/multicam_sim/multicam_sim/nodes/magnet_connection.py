"""What a configured magnet driver holds: its backend, its core, its topics and its timer.

:class:`DriverConnection` is made by the driver node's ``configure`` and released by its
``cleanup`` / ``shutdown`` / ErrorProcessing (docs/magnet_driver.md). It reads all three
``camera_i/cmd`` (obeyed only from ``command_source``: :mod:`.command_source`), the other
cameras' positions and ``/multicam/estop``; it says what the core reports through a
:class:`~.magnet_status.DriverAnnouncer`, its backend through a
:class:`~.magnet_backend.DriverBackend`, and runs one timer (watchdog, timeouts, realtime
deadlines, 1 Hz diagnostics). A malformed message is counted (``InputGuard``); any other
exception in a callback is an error of the managed node (``fail``: the magnet holds).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from rclpy.node import Node

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.input_guard import BAD_INPUT_ERRORS, InputGuard, check_finite
from multicam_common.units import MM_PER_M
from multicam_sim.config import scene_config_file
from multicam_sim.magnet import PositionReport
from multicam_sim.nodes.command_source import CommandSource
from multicam_sim.nodes.magnet_backend import DriverBackend, DriverSettings
from multicam_sim.nodes.magnet_status import DriverAnnouncer, DriverReporter

DIAGNOSTICS_PERIOD_S = 1.0
TICK_S = 0.1  # lockstep: watchdog and timeouts need no finer grain


class DriverConnection:
    """The configured driver of one camera (module docstring).

    Raises:
        ParameterError, ConfigError: a parameter, the config file or the backend is bad
            (nothing stays created).
    """

    def __init__(self, node: Node, settings: DriverSettings, reporter: DriverReporter) -> None:
        self.node, self.settings = node, settings
        self.camera_id, self.mode = settings.camera_id, settings.mode
        self._destroy: list[Callable[[], None]] = []
        try:
            self._connect(reporter)
        except Exception:
            self.close()
            raise

    def _connect(self, reporter: DriverReporter) -> None:
        node, settings = self.node, self.settings
        self.config = scene_config_file(settings.config_file)
        self.fps = self.config.fps
        self.guard = InputGuard(node, reporter.diagnostics, self.mode)
        measured = lambda: self.run(self.driver.on_measurement, time.monotonic())
        self.backend = DriverBackend(node, settings, self.config, self.guard, measured)
        self._destroy.append(self.backend.close)
        self.driver = self.backend.make_driver()
        self._destroy.append(lambda: self.driver.backend.close())
        self.announcer = DriverAnnouncer(self, reporter, settings.wait_for_subscribers)
        self._destroy.append(self.announcer.close)
        self.commands = CommandSource(node, settings.command_source, self.guard)
        self._destroy.append(self.commands.destroy)
        for i in topics.CAMERA_IDS:
            cmd = topics.camera_cmd(i)  # obeyed from command_source only (docs/safety.md)
            self.commands.subscribe_topic(cmd, lambda m, i=i: self.on_command(i, m))
            if i != self.camera_id:
                self.subscribe(topics.magnet_position(i), lambda m, i=i: self.on_peer(i, m))
        self.subscribe(topics.ESTOP, self.on_estop)
        # One timer: realtime needs half a frame for its deadlines, lockstep much less.
        timer = node.create_timer(
            TICK_S if self.mode == "lockstep" else 0.5 / self.fps, self.on_tick
        )
        self._destroy.append(lambda: node.destroy_timer(timer))
        self.diagnostics_due = 0.0
        self.announcer.publish(self.driver.start(time.monotonic()))

    def restart(self, on_ready: Callable[[], None]) -> None:
        """Start afresh on the same topics: a new backend and driver core, the magnet read
        again and walked to the start triangle, frame 0 again (as a fresh configure and
        activate); ``on_ready()`` once the driver announces ready again."""
        active = self.driver.active
        self.driver.backend.close()
        self.driver = self.backend.make_driver()
        self.announcer.frame0 = None
        self.announcer.last_status = None  # the next status is news (not ready yet)
        self.announcer.on_ready = on_ready
        self.announcer.publish(self.driver.start(time.monotonic()))
        if active:
            self.activate()

    def subscribe(self, topic: str, callback: Callable[[Any], None]) -> None:
        """A guarded subscription with the topic's QoS for this mode, destroyed on close."""
        subscription = self.guard.subscribe(topic, callback)
        self._destroy.append(lambda: self.node.destroy_subscription(subscription))

    def run(self, action: Callable[..., list[PositionReport]], *args: Any) -> None:
        """Call the driver core and publish what it reports; an exception that is not bad
        input (which the guard counts) is an error of the managed node."""
        try:
            self.announcer.publish(action(*args))
        except BAD_INPUT_ERRORS:
            raise
        except Exception as error:
            self.node.fail(f"{type(error).__name__}: {error}")

    def activate(self) -> None:
        self.run(self.driver.activate, time.monotonic())

    def deactivate(self) -> None:
        self.run(self.driver.deactivate, time.monotonic())

    def close(self, hold: bool = False) -> None:
        """Release everything (``hold``: first hold at the measured position)."""
        driver = getattr(self, "driver", None)
        if hold and driver is not None and driver.active:
            driver.deactivate(time.monotonic())
        for destroy in reversed(self._destroy):
            destroy()
        self._destroy.clear()

    def on_command(self, camera_id: int, message: Any) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        delta_m = convert.vector_from_message(message)
        frame_id = message.header.frame_id
        self.run(self.driver.on_command, camera_id, frame, delta_m, time.monotonic(), frame_id)

    def on_peer(self, camera_id: int, message: Any) -> None:
        frame = convert.frame_from_stamp(message.header.stamp, self.fps)
        position_mm = check_finite(convert.point_from_message(message)[:2] * MM_PER_M, "position")
        args = (camera_id, frame, position_mm, time.monotonic(), message.header.frame_id)
        self.run(self.driver.on_peer_position, *args)

    def on_estop(self, message: Any) -> None:
        self.run(self.driver.set_estop, bool(message.data), time.monotonic())
        self.node.get_logger().warning(f"e-stop {'engaged' if message.data else 'released'}")

    def on_tick(self) -> None:
        self.backend.resend_pending()
        self.commands.retry_pending()
        now = time.monotonic()
        self.run(self.driver.tick, now)
        if self._destroy and now >= self.diagnostics_due:  # (not if the tick failed the node)
            self.diagnostics_due = now + DIAGNOSTICS_PERIOD_S
            self.announcer.publish_status()
            if self.announcer.frame0 is not None and self.driver.next_frame == 0:
                self.announcer.publish([self.announcer.frame0])  # for peers still walking
