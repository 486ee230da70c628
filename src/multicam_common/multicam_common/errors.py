"""Named errors more than one package raises or catches (no rclpy import)."""

from __future__ import annotations


class StartupError(ValueError):
    """A node cannot start with what it was given; ``main()`` prints it and exits 2."""


class ParameterError(StartupError):
    """A node parameter has a value outside its declared range or choices."""


class ObservationError(ValueError):
    """An observation (or the frame it is built from) does not have what its kind or an
    algorithm's layout needs: the message names the kind, shape or topic."""
