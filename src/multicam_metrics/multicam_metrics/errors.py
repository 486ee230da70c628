"""Named errors of the metrics core."""

from __future__ import annotations


class MetricsError(ValueError):
    """An input to a metric has the wrong shape, dtype or value; the message says which."""
