"""What a configured magnet driver says: its positions, its status, and when it is ready.

:class:`DriverAnnouncer` publishes the driver core's position reports on
``camera_i/magnet/position`` and its status on /diagnostics (1 Hz and on every change)
and on ``camera_i/magnet/status`` (latched: only when state, ready or fault change). The
driver announces ``ready`` once it stands at the start corner and its position writer has
``wait_for_subscribers`` readers (the sim, the two peers, the recorder: the start
handshake, :class:`~multicam_common.ros.readiness.Readiness`); frame 0 then goes out once
more, so that a reader that matched after it was first sent has it too.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from geometry_msgs.msg import PointStamped

from multicam_common import topics
from multicam_common.ros import convert
from multicam_common.ros.diagnostics import Diagnostics
from multicam_common.ros.qos import topic_qos
from multicam_common.ros.readiness import Readiness
from multicam_common.units import MM_PER_M
from multicam_sim.magnet import PositionReport


class DriverReporter:
    """Driver ``camera_id``'s DiagnosticStatus on /diagnostics (and ``camera_i/magnet/status``).

    Args:
        node: the managed driver node (its ``lifecycle`` goes into every status).
        status: the ``camera_i/magnet/status`` publisher (None: a bad ``camera_id``).
    """

    def __init__(self, node: Any, camera_id: int, status: Any | None) -> None:
        self.node, self.camera_id, self.status = node, camera_id, status
        self.diagnostics = Diagnostics(node)

    def publish(self, level: int, message: str, values: dict[str, str], news: bool) -> None:
        """One status (``news``: on ``camera_i/magnet/status`` too)."""
        self.diagnostics.report(
            f"multicam/magnet_driver_{self.camera_id}",
            level,
            message,
            {**values, "lifecycle": self.node.lifecycle},
            hardware_id=f"camera_{self.camera_id}_magnet",
            also=self.status if news else None,
        )


class DriverAnnouncer:
    """The positions and the status of one configured driver (module docstring).

    Args:
        connection: the driver's connection (its ``driver`` core, ``commands``, ``guard``).
        reporter: the node's :class:`DriverReporter`.
        readers: the position topic's readers to wait for before ``ready``.
    """

    def __init__(self, connection: Any, reporter: DriverReporter, readers: int) -> None:
        self.connection, self.reporter = connection, reporter
        node, camera_id = connection.node, connection.camera_id
        own = topics.magnet_position(camera_id)
        self.publisher = node.create_publisher(PointStamped, own, topic_qos(own, connection.mode))
        self.readiness = Readiness(node, readers=[(self.publisher, readers)])
        self.readiness.wait(self.resend_frame0, period_s=None)  # checked at each status
        self.last_status: tuple[str, bool, str] | None = ("", False, "")
        self.frame0: PositionReport | None = None
        self.on_ready: Callable[[], None] | None = None  # once, when it announces ready

    def close(self) -> None:
        self.connection.node.destroy_publisher(self.publisher)

    def publish(self, reports: list[PositionReport]) -> None:
        """The positions, and the status if it changed."""
        self.publish_positions(reports)
        if self.status_key() != self.last_status:
            self.publish_status()

    def publish_positions(self, reports: list[PositionReport]) -> None:
        for report in reports:
            if report.frame == 0:
                self.frame0 = report
            header = convert.header(report.frame, self.connection.fps, topics.WALL_FRAME)
            self.publisher.publish(convert.point_to_message(report.position_mm / MM_PER_M, header))

    def resend_frame0(self) -> None:
        """Every reader has matched: frame 0 again, for those that matched after it went out
        (volatile: they never got it), unless the run is past it."""
        if self.frame0 is not None and self.connection.driver.next_frame == 0:
            self.publish_positions([self.frame0])

    def status_key(self) -> tuple[str, bool, str]:
        """What makes a new camera_i/magnet/status message: state, ready, fault."""
        driver = self.connection.driver
        return (driver.state, self.announced_ready(), driver.fault or "")

    def announced_ready(self) -> bool:
        """At the start corner and heard by every reader of the position topic (once
        heard, it stays announced)."""
        return self.connection.driver.ready and self.readiness.poll()

    def publish_status(self) -> None:
        """The status on /diagnostics (and camera_i/magnet/status when it is news)."""
        connection = self.connection
        status = connection.driver.status()
        key = self.status_key()
        changed, self.last_status = key != self.last_status, key
        values = {**status.values, "ready": str(key[1]).lower(), **connection.commands.values()}
        values.update(connection.guard.values() if connection.guard.rejected else {})
        self.reporter.publish(status.level, status.message, values, news=changed)
        if changed and status.values["fault"]:
            connection.node.get_logger().error(f"fault: {status.values['fault']}")
        if changed and key[1] and self.on_ready is not None:
            on_ready, self.on_ready = self.on_ready, None
            on_ready()
