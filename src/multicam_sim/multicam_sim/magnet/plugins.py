"""Finding a magnet backend by name: Python entry points in ``multicam.magnet_backends``.

A third-party package registers ``name = package.module:Factory`` in that group and the
driver parameter ``backend:=name`` selects it (docs/magnet_driver.md). No rclpy import.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from multicam_sim.magnet.backends import BackendContext, MagnetBackend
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
