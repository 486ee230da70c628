"""Finding a magnet backend by name (entry points in ``multicam.magnet_backends``), and
making a driver core over it.

A third-party package registers ``name = package.module:Factory`` in that group and the
driver parameter ``backend:=name`` selects it (docs/magnet_driver.md). No rclpy import.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from multicam_sim.magnet.backends import BackendContext, MagnetBackend
from multicam_sim.magnet.driver import MagnetDriver
from multicam_sim.magnet.limits import BackendLoadError, MagnetError

ENTRY_POINT_GROUP = "multicam.magnet_backends"


class BackendNotFoundError(MagnetError):
    """No backend of that name is registered in the entry point group."""

    def __init__(self, name: str, available: list[str]) -> None:
        super().__init__(
            f"no magnet backend {name!r} in entry point group {ENTRY_POINT_GROUP!r}; "
            f"available: {', '.join(available) or 'none'}"
        )
        self.name = name
        self.available = available


def available_backends() -> list[str]:
    """Names registered in the ``multicam.magnet_backends`` entry point group."""
    return sorted({ep.name for ep in entry_points(group=ENTRY_POINT_GROUP)})


def load_backend(name: str, context: BackendContext) -> MagnetBackend:
    """Build the backend registered as ``name`` in ``multicam.magnet_backends``.

    The entry point names a factory: a class with a ``from_context(context)``
    classmethod, or any callable taking the :class:`BackendContext`.

    Raises:
        BackendNotFoundError: nothing is registered under ``name``.
        BackendLoadError: the entry point does not import, its factory fails, or what it
            returns does not implement :class:`MagnetBackend`.
    """
    matches = [ep for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name == name]
    if not matches:
        raise BackendNotFoundError(name, available_backends())
    entry_point = matches[0]
    try:
        factory = entry_point.load()
    except Exception as error:  # an import error in a third-party package
        raise BackendLoadError(
            f"magnet backend {name!r} ({entry_point.value}) failed to import: {error}"
        ) from error
    make = getattr(factory, "from_context", factory)
    try:
        backend = make(context)
    except MagnetError:
        raise
    except Exception as error:
        raise BackendLoadError(
            f"magnet backend {name!r} ({entry_point.value}) failed to start: {error}"
        ) from error
    if not isinstance(backend, MagnetBackend):
        raise BackendLoadError(
            f"magnet backend {name!r} ({entry_point.value}) returned {type(backend).__name__}, "
            "which lacks start/command/position_mm/hold/close"
        )
    return backend


def make_driver(
    name: str, context: BackendContext, silent_default: str, silent_suffix: str = "", **options
) -> MagnetDriver:
    """Load backend ``name`` and make the driver core of ``context.camera_id`` over it.

    Args:
        silent_default: what a silent backend means, unless the backend says
            (``silent_description``); ``silent_suffix`` is added (the ROS domain).
        options: :class:`MagnetDriver` keywords (``mode``, ``watchdog_s``, ...).

    Raises:
        MagnetError: the backend does not load, or the driver refuses an option (the
            backend is closed again).
    """
    backend = load_backend(name, context)
    silent = getattr(backend, "silent_description", None) or silent_default
    try:
        return MagnetDriver(
            context.camera_id,
            backend,
            context.config,
            backend_name=name,
            silent_backend=f"{silent}{silent_suffix}",
            **options,
        )
    except MagnetError:
        backend.close()
        raise
