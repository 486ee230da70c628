"""The root of multicam_metrics' named errors, and the metrics core's: every exception
class of the package (the bags' too) derives from :class:`MulticamMetricsError` (tested),
and so from the project's :class:`~multicam_common.errors.MulticamError`."""

from __future__ import annotations

from multicam_common.errors import MulticamError


class MulticamMetricsError(MulticamError):
    """An error of multicam_metrics: the metrics, the bags, the reports."""


class MetricsError(MulticamMetricsError, ValueError):
    """An input to a metric has the wrong shape, dtype or value; the message says which."""
