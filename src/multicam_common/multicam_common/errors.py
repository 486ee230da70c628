"""The error contract: one root for every error the project raises on purpose, the exit
statuses of every command and node, and the named errors more than one package raises or
catches (no rclpy import).

Every exception class in ``src/`` derives from :class:`MulticamError` (tested), and also
from the builtin it refines (``ValueError`` for bad input, ``RuntimeError`` for a failed
run), so callers may catch either. A ``multicam`` sub-command raises what stops it; the
``multicam`` command alone prints a MulticamError (or ``OSError``) as one line,
``multicam COMMAND: error: ...``, and exits with :data:`EXIT_ERROR`.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILED = 1  # the command ran; what it found is a failure (e.g. nothing eligible)
EXIT_ERROR = 2  # bad input or a run that could not be made: the one-line message says why
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT), after what was recorded was kept


class MulticamError(Exception):
    """The root of every error this project raises on purpose (the message says what to
    change)."""


class StartupError(MulticamError, ValueError):
    """A node cannot start with what it was given; ``main()`` prints it and exits 2."""


class ParameterError(StartupError):
    """A node parameter has a value outside its declared range or choices."""


class ObservationError(MulticamError, ValueError):
    """An observation (or the frame it is built from) does not have what its kind or an
    algorithm's layout needs: the message names the kind, shape or topic."""
