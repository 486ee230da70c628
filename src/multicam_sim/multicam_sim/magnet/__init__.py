"""Magnet drivers, one concern per module (docs/magnet_driver.md, docs/safety.md):

================  ===================================================================
``limits``        the checks: command validation, :func:`safe_setpoint`, parameter ranges
``driver``        :class:`MagnetDriver`, one camera's state machine
``backends``      the :class:`MagnetBackend` protocol, :class:`SimBackend`, :class:`BridgeBackend`
``ros2_control``  :class:`Ros2ControlBackend`: controller commands out, joint states in
``plugins``       finding a backend by entry point (:func:`load_backend`, :func:`make_driver`)
================  ===================================================================

No rclpy import; ``multicam_sim.nodes.magnet_driver_node`` is the ROS shell. The names
below are the package's API (``from multicam_sim import magnet``).
"""

from __future__ import annotations

from multicam_sim.magnet.backends import (
    BackendContext,
    BridgeBackend,
    MagnetBackend,
    SetpointTransport,
    SimBackend,
)
from multicam_sim.magnet.driver import DriverCounters, DriverStatus, MagnetDriver, PositionReport
from multicam_sim.magnet.limits import (
    DUPLICATE,
    FEEDBACK_REJECT_REASONS,
    LIMIT_REASONS,
    MAX_PENDING_FRAMES,
    NOT_FINITE,
    OUT_OF_ORDER,
    OUT_OF_RANGE,
    OUT_OF_SEQUENCE,
    OVERSIZED,
    REJECT_REASONS,
    STALE,
    STALE_PEER,
    STEP_LIMITED,
    WRONG_FRAME_ID,
    BackendLoadError,
    DriverParameterError,
    MagnetError,
    Setpoint,
    check_driver_parameters,
    safe_setpoint,
    validate_step,
)
from multicam_sim.magnet.plugins import (
    ENTRY_POINT_GROUP,
    BackendNotFoundError,
    available_backends,
    load_backend,
    make_driver,
)
from multicam_sim.magnet.ros2_control import (
    JointMap,
    JointTransport,
    Ros2ControlBackend,
    Ros2ControlSettings,
    StackStateError,
)

__all__ = [
    "DUPLICATE",
    "ENTRY_POINT_GROUP",
    "FEEDBACK_REJECT_REASONS",
    "LIMIT_REASONS",
    "MAX_PENDING_FRAMES",
    "NOT_FINITE",
    "OUT_OF_ORDER",
    "OUT_OF_RANGE",
    "OUT_OF_SEQUENCE",
    "OVERSIZED",
    "REJECT_REASONS",
    "STALE",
    "STALE_PEER",
    "STEP_LIMITED",
    "WRONG_FRAME_ID",
    "BackendContext",
    "BackendLoadError",
    "BackendNotFoundError",
    "BridgeBackend",
    "DriverCounters",
    "DriverParameterError",
    "DriverStatus",
    "MagnetBackend",
    "MagnetDriver",
    "MagnetError",
    "PositionReport",
    "SetpointTransport",
    "Setpoint",
    "SimBackend",
    "available_backends",
    "check_driver_parameters",
    "load_backend",
    "make_driver",
    "safe_setpoint",
    "validate_step",
    "JointMap",
    "JointTransport",
    "Ros2ControlBackend",
    "Ros2ControlSettings",
    "StackStateError",
]
