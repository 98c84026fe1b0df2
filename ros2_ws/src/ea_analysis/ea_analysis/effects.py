"""EA's effect over paired flights, in the paper's form and ours, with a multiple-comparison correction and an
equivalence test (ROS-free).

The paper reports an improvement as the change of the mean error, 100 (b̄ − ē) / b̄ (its Tables t:err_1 and
t:err_2 compare single runs; over seeds that is the ratio of the means). Our pages have given the mean of the
per-seed changes, mean_s 100 (b_s − e_s) / b_s; the two differ when the per-seed errors spread (a seed with a
small baseline error weighs more in the second). Both are given, each with its 95 % interval:

* the paper's form: a paired bootstrap over seeds (scipy.stats.bootstrap, BCa, ``RESAMPLES`` resamples, a fixed
  random state so that a page rebuilds to the same digits);
* the mean of per-seed changes: Student-t.

Across the cells of one table the two-sided paired t-test p-values of b − e are Holm-corrected (Holm 1979:
step-down, family-wise error ≤ 5 %). A cell says "no difference" only after an equivalence test: TOST at
± :data:`EQUIVALENCE_MARGIN_PCT` on the paper's form, done as the 90 % bootstrap interval lying inside the
margin (two one-sided tests at 5 %, Schuirmann 1987). Otherwise a non-significant cell is "inconclusive".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy import stats

from ea_analysis.statistics import Interval, relative_improvement_interval

RESAMPLES = 9999
"""Bootstrap resamples of every paired interval."""
BOOTSTRAP_SEED = 20261222
"""The bootstrap's random state (fixed: a page rebuilt from the same rows shows the same digits)."""
EQUIVALENCE_MARGIN_PCT = 2.0
"""TOST margin on the paper's form of the effect [%]: |100 (b̄ − ē) / b̄| < 2 % counts as no difference."""
FAMILY_ALPHA = 0.05
"""Family-wise error rate of the Holm correction across one table's cells."""


class Verdict(StrEnum):
    """What a cell's paired comparison says, after the Holm correction and the equivalence test."""

    BETTER = "EA better"
    WORSE = "EA worse"
    EQUIVALENT = "no difference (±2 %)"
    INCONCLUSIVE = "inconclusive"


def paper_form(baseline: np.ndarray, ea: np.ndarray) -> float:
    """100 (b̄ − ē) / b̄: the change of the mean error in percent (positive = EA has the lower mean error)."""
    b = float(np.mean(baseline))
    return 100.0 * (b - float(np.mean(ea))) / b


def _paper_form_statistic(baseline: np.ndarray, ea: np.ndarray, axis: int = -1) -> np.ndarray:
    b = np.mean(baseline, axis=axis)
    return np.asarray(100.0 * (b - np.mean(ea, axis=axis)) / b)


def paper_form_interval(baseline: Sequence[float], ea: Sequence[float], confidence: float = 0.95) -> Interval:
    """100 (b̄ − ē) / b̄ with its paired bootstrap interval (BCa over seeds; the value itself for < 3 pairs or
    identical pairs, where no interval exists)."""
    b, e = np.asarray(baseline, dtype=float), np.asarray(ea, dtype=float)
    if b.shape != e.shape:
        raise ValueError(f"paired samples differ in size: {b.size} vs {e.size}")
    value = paper_form(b, e)
    if b.size < 3 or not np.all(np.isfinite(b)) or not np.all(np.isfinite(e)) or np.all(b - e == b[0] - e[0]):
        return Interval(value, value, value, int(b.size))
    result = stats.bootstrap((b, e), _paper_form_statistic, paired=True, vectorized=True, n_resamples=RESAMPLES,
                             confidence_level=confidence, method="BCa",
                             random_state=np.random.default_rng(BOOTSTRAP_SEED))
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    if not (math.isfinite(low) and math.isfinite(high)):  # BCa degenerate (e.g. constant jackknife): percentile
        result = stats.bootstrap((b, e), _paper_form_statistic, paired=True, vectorized=True,
                                 n_resamples=RESAMPLES, confidence_level=confidence, method="percentile",
                                 random_state=np.random.default_rng(BOOTSTRAP_SEED))
        low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    return Interval(value, low, high, int(b.size))


def paired_p_value(baseline: Sequence[float], ea: Sequence[float]) -> float:
    """Two-sided paired t-test p-value of b − e (1.0 when every difference is zero: nothing to test)."""
    d = np.asarray(baseline, dtype=float) - np.asarray(ea, dtype=float)
    if d.size < 2 or not np.all(np.isfinite(d)):
        return math.nan
    if np.all(d == d[0]):
        return 1.0 if d[0] == 0.0 else 0.0
    return float(stats.ttest_1samp(d, 0.0).pvalue)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-adjusted p-values (step-down, monotone, capped at 1; NaN stays NaN and is not counted)."""
    order = [i for i in sorted(range(len(p_values)), key=lambda i: p_values[i]) if math.isfinite(p_values[i])]
    m = len(order)
    adjusted = [math.nan] * len(p_values)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


@dataclass(frozen=True)
class PairedEffectEstimate:
    """EA's effect on one metric over the paired flights of one cell (see the module docstring)."""

    paper: Interval  # 100 (b̄ − ē) / b̄, paired bootstrap 95 %
    per_seed: Interval  # mean of 100 (b_s − e_s) / b_s, Student-t 95 %
    equivalence: Interval  # the paper's form, 90 % bootstrap (TOST)
    p_value: float  # two-sided paired t-test of b − e
    p_holm: float = math.nan  # Holm-adjusted across the table (set by :func:`with_holm`)

    @property
    def equivalent(self) -> bool:
        """TOST at ± EQUIVALENCE_MARGIN_PCT: the 90 % interval of the paper's form inside the margin."""
        return self.equivalence.low > -EQUIVALENCE_MARGIN_PCT and self.equivalence.high < EQUIVALENCE_MARGIN_PCT

    @property
    def verdict(self) -> Verdict:
        """Better / worse when the Holm-adjusted p < 5 %, else equivalent when TOST holds, else inconclusive."""
        if math.isfinite(self.p_holm) and self.p_holm < FAMILY_ALPHA:
            return Verdict.BETTER if self.paper.mean > 0 else Verdict.WORSE
        return Verdict.EQUIVALENT if self.equivalent else Verdict.INCONCLUSIVE


def paired_effect(baseline: Sequence[float], ea: Sequence[float]) -> PairedEffectEstimate:
    """EA's effect over paired flights (same seeds, same order): both forms, the TOST interval, the p-value."""
    return PairedEffectEstimate(paper=paper_form_interval(baseline, ea),
                                per_seed=relative_improvement_interval(baseline, ea),
                                equivalence=paper_form_interval(baseline, ea, confidence=0.90),
                                p_value=paired_p_value(baseline, ea))


def with_holm(effects: Sequence[PairedEffectEstimate]) -> list[PairedEffectEstimate]:
    """The effects of one table with their Holm-adjusted p-values."""
    adjusted = holm([e.p_value for e in effects])
    return [PairedEffectEstimate(e.paper, e.per_seed, e.equivalence, e.p_value, p) for e, p in
            zip(effects, adjusted, strict=True)]


def difference_of_effects(baseline_a: Sequence[float], ea_a: Sequence[float], baseline_b: Sequence[float],
                          ea_b: Sequence[float], confidence: float = 0.95) -> Interval:
    """effect_b − effect_a in the paper's form, with a paired bootstrap interval over the seeds all four samples
    share (the filtering-agnostic question: is EA's effect the same with filter b as with filter a?)."""
    arrays = [np.asarray(x, dtype=float) for x in (baseline_a, ea_a, baseline_b, ea_b)]
    if len({a.shape for a in arrays}) != 1:
        raise ValueError("the four paired samples must have the same seeds")
    value = paper_form(arrays[2], arrays[3]) - paper_form(arrays[0], arrays[1])
    if arrays[0].size < 3 or not all(np.all(np.isfinite(a)) for a in arrays):
        return Interval(value, value, value, int(arrays[0].size))

    def statistic(ba: np.ndarray, ea_: np.ndarray, bb: np.ndarray, eb: np.ndarray, axis: int = -1) -> np.ndarray:
        return _paper_form_statistic(bb, eb, axis) - _paper_form_statistic(ba, ea_, axis)

    result = stats.bootstrap(tuple(arrays), statistic, paired=True, vectorized=True, n_resamples=RESAMPLES,
                             confidence_level=confidence, method="percentile",
                             random_state=np.random.default_rng(BOOTSTRAP_SEED))
    return Interval(value, float(result.confidence_interval.low), float(result.confidence_interval.high),
                    int(arrays[0].size))
