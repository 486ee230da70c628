"""A configured magnet driver's backend on ROS: its transports, its context, its core.

:class:`DriverBackend` gives the backend named by the ``backend`` parameter the ROS side it
may use (:mod:`.magnet_transport`: the bridge's setpoint / feedback topics, a ros2_control
stack's controller and joint states, created only when the backend asks) and makes the
driver core over it (:func:`multicam_sim.magnet.make_driver`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from rclpy.node import Node

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros.input_guard import InputGuard
from multicam_sim.config import SceneConfig
from multicam_sim.magnet import BackendContext, MagnetDriver, MagnetError, make_driver
from multicam_sim.nodes.magnet_transport import RosJointTransport, RosSetpointTransport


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
    wait_for_subscribers: int
    backend_parameters: dict[str, Any] = field(default_factory=dict)


class DriverBackend:
    """The backend side of one configured driver (module docstring).

    Args:
        notify: called when the backend has a new measurement.
    """

    def __init__(
        self,
        node: Node,
        settings: DriverSettings,
        config: SceneConfig,
        guard: InputGuard,
        notify: Callable[[], None],
    ) -> None:
        self.node, self.settings, self.guard = node, settings, guard
        self.transports: list = [RosSetpointTransport(node, settings.camera_id, settings.mode)]
        self.context = BackendContext(
            camera_id=settings.camera_id,
            config=config,
            synchronous=settings.mode == "lockstep",
            lag_time_constant_s=settings.lag_time_constant_s,
            transport=self.transports[0],
            notify=notify,
            parameters=settings.backend_parameters,
            joint_transport=self.joint_transport,
        )

    def joint_transport(self, backend_settings: Any) -> RosJointTransport:
        """The ros2_control backend's controller and joint states (when it asks)."""
        self.transports.append(RosJointTransport(self.node, backend_settings, self.guard.wrap))
        return self.transports[-1]

    def make_driver(self) -> MagnetDriver:
        """Load the backend and make the driver core (inactive until activated).

        Raises:
            ParameterError: the backend does not load or refuses a parameter.
        """
        settings = self.settings
        setpoint = topics.magnet_setpoint(settings.camera_id)
        domain = f" (domain {os.environ.get('ROS_DOMAIN_ID', '0')})"
        try:
            return make_driver(
                settings.backend,
                self.context,
                f"no actuation stack answers on {setpoint}",
                domain,
                mode=settings.mode,
                watchdog_s=settings.watchdog_s,
                feedback_timeout_s=settings.feedback_timeout_s,
                active=False,
            )
        except MagnetError as error:
            raise ParameterError(f"parameter backend={settings.backend!r}: {error}") from None

    def resend_pending(self) -> None:
        """Send what the stack has not subscribed to yet, if it listens now."""
        for transport in self.transports:
            transport.resend_pending()

    def close(self) -> None:
        for transport in self.transports:
            transport.close()
