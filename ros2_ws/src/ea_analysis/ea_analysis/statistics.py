"""Statistics of repeated flights: means over seeds, paired confidence intervals, early stops (ROS-free).

The paper reports single runs; we report distributions. EA and baseline flights with the same seed
share every random stream, so their difference is a paired comparison. A flight that diverged or
stopped early is never hidden in an average: every table of the generated pages counts them per cell
(:func:`stopped_count`, :func:`stopped_text`) under the line :data:`STOPPED_NOTE`. :class:`ModeSummary`
is one mode's flights of one table cell (count, early stops, mean ± std per metric), the building block
of the sweep's and the INDI study's tables; :func:`three_digits` and :func:`mean_std_text` print it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.integrate import quad
from scipy.optimize import brentq

from ea_analysis.run_rows import Metric, RunRow, metric_value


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


def mean_interval(values: Sequence[float] | np.ndarray, confidence: float = 0.95) -> Interval:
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


def relative_improvements(baseline: Sequence[float], ea: Sequence[float]) -> np.ndarray:
    """Per-seed relative improvement of EA over baseline in percent, 100 (b − e) / b (positive = EA better)."""
    b, e = np.asarray(baseline, dtype=float), np.asarray(ea, dtype=float)
    return 100.0 * (b - e) / b


def relative_improvement_interval(
    baseline: Sequence[float], ea: Sequence[float], confidence: float = 0.95
) -> Interval:
    """Relative improvement of EA over baseline in percent, 100 (b − e) / b per seed, with its interval.

    Positive means EA has the lower error, as in the paper's yellow rows of Table t:err_1.
    """
    return mean_interval(relative_improvements(baseline, ea), confidence)


def paired_t_power(effect_size: float, n: int, alpha: float = 0.05) -> float:
    """Power of the two-sided paired (one-sample) t-test for a standardized effect d = mean/std of differences.

    The test statistic under the alternative follows a noncentral t with n − 1 degrees of freedom and
    noncentrality d √n (Cohen 1988, ch. 2).
    """
    if n < 2:
        return math.nan
    dof = n - 1
    critical = stats.t.ppf(1.0 - alpha / 2.0, dof)
    noncentrality = effect_size * math.sqrt(n)

    # T = (Z + δ) / sqrt(V/ν), V ~ χ²_ν: integrate the normal tails over V (scipy's nct is unstable at ν = 1).
    def rejection_given_chi2(chi2: float) -> float:
        threshold = critical * math.sqrt(chi2 / dof)
        return (stats.norm.sf(threshold - noncentrality) + stats.norm.cdf(-threshold - noncentrality)) * \
            stats.chi2.pdf(chi2, dof)

    value, _ = quad(rejection_given_chi2, 0.0, math.inf, limit=200, epsabs=1e-13)
    return float(min(max(value, 0.0), 1.0))


@functools.cache
def minimum_detectable_effect(n: int, power: float = 0.8, alpha: float = 0.05) -> float:
    """Smallest standardized paired effect d (in standard deviations of the differences) that n pairs
    detect with the given power: what a sweep with n seeds can and cannot resolve (cached: a root
    search over the noncentral t, about a second, that depends on n, power and alpha only)."""
    if n < 2:
        return math.inf
    return float(brentq(lambda d: paired_t_power(d, n, alpha) - power, 1e-6, 100.0, xtol=1e-12))


# ------------------------------------------------------------------------------------ flights that stopped early

STOPPED_NOTE = ("Flights that diverged or stopped early stay in every mean, spread and interval of the table below, "
                "each scored over the part it flew; its 'stopped' column counts them per cell (k of n flights).")
"""The line above every table of a generated page: whether its means include the stopped flights (they do)."""


def stopped_count(runs: Iterable[RunRow]) -> int:
    """How many of the flights ``runs`` stopped early (diverged or otherwise: a non-empty ``stopped`` reason)."""
    return sum(1 for run in runs if run.get("stopped"))


def stopped_text(stopped: int, total: int) -> str:
    """'k of n': the cell of a table's 'stopped' column."""
    return f"{stopped} of {total}"


# ------------------------------------------------------------------------------------ one mode's flights of a cell


@dataclass(frozen=True)
class MetricSpread:
    """The mean and the sample standard deviation of one metric over a mode's flights (NaN std for one flight)."""

    mean: float
    std: float


@dataclass(frozen=True)
class ModeSummary:
    """One mode's flights in one cell of a table: how many, how many stopped early (and the first one's reason),
    the mean flown duration (``flown_s_mean``, tabulated by the INDI study only: None elsewhere) and the mean and
    spread of each metric. Flights that stopped early are in the means."""

    runs: int
    stopped: int
    stop_reason: str
    metrics: Mapping[Metric, MetricSpread]
    flown_s_mean: float | None = None

    def mean(self, metric: Metric) -> float:
        """The mean of ``metric`` over the flights (NaN when it is not tabulated)."""
        spread = self.metrics.get(metric)
        return math.nan if spread is None else spread.mean

    def std(self, metric: Metric) -> float:
        """The sample standard deviation of ``metric`` over the flights (NaN for fewer than two)."""
        spread = self.metrics.get(metric)
        return math.nan if spread is None else spread.std

    def mean_interval(self, metric: Metric) -> Interval:
        """Student-t 95 % interval of the mean of ``metric`` from the flights' mean, spread and count (the
        interval is the mean itself for fewer than two flights or an undefined spread)."""
        mean, std, n = self.mean(metric), self.std(metric), self.runs
        if n < 2 or not math.isfinite(std):
            return Interval(mean, mean, mean, n)
        half = float(stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n)
        return Interval(mean, mean - half, mean + half, n)

    def columns(self, mode: str) -> dict[str, str | int | float]:
        """The summary as the flat columns of a CSV row: ``{mode}_n``, ``_stopped``, ``_stop_reason``,
        ``_flown_s_mean`` (when tabulated), then ``{mode}_{metric}_mean`` and ``_std`` per metric."""
        out: dict[str, str | int | float] = {f"{mode}_n": self.runs, f"{mode}_stopped": self.stopped,
                                             f"{mode}_stop_reason": self.stop_reason}
        if self.flown_s_mean is not None:
            out[f"{mode}_flown_s_mean"] = self.flown_s_mean
        for metric, spread in self.metrics.items():
            out[f"{mode}_{metric}_mean"] = spread.mean
            out[f"{mode}_{metric}_std"] = spread.std
        return out


def mode_summary(runs: Sequence[RunRow], metrics: Sequence[Metric], *, flown_duration: bool = False
                 ) -> ModeSummary:
    """The :class:`ModeSummary` of one mode's flights ``runs`` (in the order given: it is the order of the sums)
    over ``metrics``; ``flown_duration``: tabulate the mean flown duration too."""
    stopped = [r for r in runs if r.get("stopped")]
    spreads = {}
    for metric in metrics:
        values = [metric_value(r, metric) for r in runs]
        spreads[metric] = MetricSpread(float(np.mean(values)) if values else math.nan,
                                       float(np.std(values, ddof=1)) if len(values) > 1 else math.nan)
    flown = (float(np.mean([r["duration_s"] for r in runs])) if runs else math.nan) if flown_duration else None
    return ModeSummary(len(runs), stopped_count(runs), str(stopped[0]["stopped"]) if stopped else "", spreads, flown)


def three_digits(value: float | None, scale: float = 1.0) -> str:
    """value × scale to three significant digits; — when missing or not finite (a table's number)."""
    return "—" if value is None or not math.isfinite(value) else f"{value * scale:.3g}"


def mean_std_text(summary: ModeSummary, metric: Metric, scale: float = 1.0) -> str:
    """'mean ± std' of one mode's metric (× ``scale``), three significant digits each."""
    return f"{three_digits(summary.mean(metric), scale)} ± {three_digits(summary.std(metric), scale)}"
