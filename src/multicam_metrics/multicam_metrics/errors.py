"""Named errors of the metrics core."""

from __future__ import annotations

from multicam_common.errors import MulticamError


class MetricsError(MulticamError, ValueError):
    """An input to a metric has the wrong shape, dtype or value; the message says which."""
