"""Statistics of repeated flights: means over seeds and paired confidence intervals (ROS-free).

The paper reports single runs; we report distributions. EA and baseline flights with the same seed
share every random stream, so their difference is a paired comparison.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class Interval:
    """A mean with its two-sided confidence interval."""

    mean: float
    low: float
    high: float
    n: int

    def text(self, digits: int = 3) -> str:
        """'m [lo, hi]' for tables."""
        return f"{self.mean:.{digits}g} [{self.low:.{digits}g}, {self.high:.{digits}g}]"


def mean_interval(values: Sequence[float], confidence: float = 0.95) -> Interval:
    """Student-t interval of the mean (degenerate for n < 2: the interval is the value itself)."""
    data = np.asarray(values, dtype=float)
    n = data.size
    mean = float(np.mean(data)) if n else math.nan
    if n < 2:
        return Interval(mean, mean, mean, n)
    half = stats.t.ppf(0.5 + confidence / 2.0, n - 1) * float(np.std(data, ddof=1)) / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n)


def paired_difference_interval(first: Sequence[float], second: Sequence[float], confidence: float = 0.95) -> Interval:
    """Interval of the mean of second − first over paired samples (same seeds)."""
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"paired samples differ in size: {a.size} vs {b.size}")
    return mean_interval(b - a, confidence)


def relative_improvement_interval(
    baseline: Sequence[float], ea: Sequence[float], confidence: float = 0.95
) -> Interval:
    """Relative improvement of EA over baseline in percent, 100 (b − e) / b per seed, with its interval.

    Positive means EA has the lower error, as in the paper's yellow rows of Table t:err_1.
    """
    b, e = np.asarray(baseline, dtype=float), np.asarray(ea, dtype=float)
    return mean_interval(100.0 * (b - e) / b, confidence)
