"""Statistics over seeds: the mean of a metric and its Student-t confidence interval.

The paper reports every metric of Table I on a single surgical sequence. ``multicam
compare`` runs each algorithm on several seeds; a metric's value is then the mean over
seeds, with the two-sided confidence interval

    mean +- t_{(1 + c) / 2, n - 1} * s / sqrt(n)

where ``s`` is the sample standard deviation (``n - 1`` in the denominator) and ``c`` the
confidence (0.95). With a single seed there is no interval: :class:`MeanInterval` then
holds ``None`` for the bounds, and tables say "n = 1: no interval".
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from scipy import stats

from multicam_metrics.errors import MetricsError

CONFIDENCE = 0.95


class StatisticsError(MetricsError):
    """Values or a confidence level a statistic cannot be computed from (the message says why)."""


@dataclass(frozen=True)
class MeanInterval:
    """A mean over ``n`` values and its confidence interval (``None`` bounds when n = 1).

    Attributes:
        mean: the arithmetic mean.
        n: how many values (seeds).
        confidence: the two-sided confidence level of the interval.
        half_width: ``t * s / sqrt(n)``; ``None`` when n = 1.
        low, high: ``mean -+ half_width``; ``None`` when n = 1.
    """

    mean: float
    n: int
    confidence: float
    half_width: float | None
    low: float | None
    high: float | None

    @property
    def has_interval(self) -> bool:
        """Whether there were enough values (n >= 2) for an interval."""
        return self.half_width is not None

    def to_dict(self) -> dict[str, float | int | None]:
        """The fields as a JSON-ready dict."""
        return {
            "mean": self.mean,
            "n": self.n,
            "confidence": self.confidence,
            "half_width": self.half_width,
            "low": self.low,
            "high": self.high,
        }


def mean_interval(values: Iterable[float], confidence: float = CONFIDENCE) -> MeanInterval:
    """The mean of ``values`` and its Student-t confidence interval (``n - 1`` dof).

    Args:
        values: one number per seed (at least one, all finite).
        confidence: two-sided confidence level in (0, 1); default 0.95.

    Raises:
        StatisticsError: no values, a non-finite value, or a confidence outside (0, 1).
    """
    if not (isinstance(confidence, int | float) and 0.0 < confidence < 1.0):
        raise StatisticsError(f"confidence must be in (0, 1), got {confidence!r}")
    array = np.asarray(list(values), dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise StatisticsError(f"need a non-empty list of numbers, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise StatisticsError(f"values must be finite, got {array.tolist()}")
    n = int(array.size)
    mean = float(array.mean())
    if n == 1:
        return MeanInterval(mean, 1, float(confidence), None, None, None)
    standard_error = float(array.std(ddof=1)) / math.sqrt(n)
    quantile = float(stats.t.ppf(0.5 + confidence / 2.0, df=n - 1))
    half_width = quantile * standard_error
    return MeanInterval(
        mean, n, float(confidence), half_width, mean - half_width, mean + half_width
    )


def format_interval(interval: MeanInterval, digits: int = 3) -> str:
    """``"0.640 ± 0.012"`` (the ± is the interval's half width), or ``"0.640"`` when n = 1."""
    if not interval.has_interval:
        return f"{interval.mean:.{digits}f}"
    return f"{interval.mean:.{digits}f} ± {interval.half_width:.{digits}f}"
