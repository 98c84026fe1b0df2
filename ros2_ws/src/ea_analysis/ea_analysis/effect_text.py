"""How a page writes a paired effect: numbers with a real minus sign, the paper's form beside the mean of per-seed
changes, Holm-corrected p-values, and the note above every table of effects (ROS-free, imports nothing of the pages).

The statistics are :mod:`ea_analysis.effects`' (the paper's form 100 (b̄ − ē) / b̄ with its paired bootstrap, the
Holm correction across one table's cells, TOST at ±2 % before 'no difference'); this module only prints them, for
the results, paper-length, INDI and claims pages alike. :func:`pct` and :func:`num` are the README's numbers too
(:mod:`ea_analysis.prose` re-exports them).
"""

from __future__ import annotations

import math

from ea_analysis.effects import EQUIVALENCE_MARGIN_PCT, FAMILY_ALPHA, RESAMPLES, PairedEffectEstimate


def decimals(value: float, digits: int) -> int:
    """Decimal places that show ``value`` to ``digits`` significant digits (none for the integer part's own)."""
    if value == 0 or not math.isfinite(value):
        return 0
    return max(0, digits - 1 - math.floor(math.log10(abs(value))))


def pct(value: float) -> str:
    """A signed percentage to two significant digits (all the integer digits), '−' for minus: '−1.9', '+14',
    '−448', '−0.0081'."""
    return f"{value:+.{decimals(value, 2)}f}".replace("-", "−")


def num(value: float, digits: int = 3) -> str:
    """A value to ``digits`` significant digits (all the integer digits), '−' for minus."""
    return f"{value:.{decimals(value, digits)}f}".replace("-", "−")


def interval(mean: float, low: float, high: float) -> str:
    """'−1.9 % [−2.7, −1.1]'."""
    return f"{pct(mean)} % [{pct(low)}, {pct(high)}]"


def p_text(value: float) -> str:
    """A p-value for a table: '< 0.001', else three decimals; — when undefined."""
    if not math.isfinite(value):
        return "—"
    return "< 0.001" if value < 1e-3 else f"{value:.3f}"


def paper_form_text(effect: PairedEffectEstimate | None) -> str:
    """EA's effect in the paper's form with its bootstrap interval, '−1.9 % [−2.7, −1.1]'; — when undefined."""
    if effect is None or not math.isfinite(effect.paper.mean):
        return "—"
    return interval(effect.paper.mean, effect.paper.low, effect.paper.high)


def per_seed_text(effect: PairedEffectEstimate | None) -> str:
    """The mean of per-seed changes with its Student-t interval; — when undefined."""
    if effect is None or not math.isfinite(effect.per_seed.mean):
        return "—"
    return interval(effect.per_seed.mean, effect.per_seed.low, effect.per_seed.high)


def effects_note(cells: int, what: str = "EA vs baseline") -> str:
    """The line above a table of paired effects: the paper's form beside the mean of per-seed changes, the Holm
    correction across its ``cells`` and the equivalence test behind 'no difference' (``ea_analysis.effects``)."""
    return (f"{what}: the paper's form 100 (b̄ − ē) / b̄ (the change of the mean error; paired bootstrap BCa 95 %, "
            f"{RESAMPLES} resamples, positive = lower error) beside the mean of per-seed changes 100 (b − e) / b "
            "(Student-t 95 %). p: two-sided paired t-test of b − e, **Holm-corrected across the "
            f"{cells} cells of this table** (family-wise error {FAMILY_ALPHA:g}). Verdict: better / worse when the "
            f"Holm p < {FAMILY_ALPHA:g}; 'no difference (±{EQUIVALENCE_MARGIN_PCT:g} %)' only when the equivalence "
            f"test holds (TOST at ±{EQUIVALENCE_MARGIN_PCT:g} % on the paper's form: its 90 % bootstrap interval "
            f"inside ±{EQUIVALENCE_MARGIN_PCT:g} %); otherwise inconclusive.")
