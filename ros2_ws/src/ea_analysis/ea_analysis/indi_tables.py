"""The INDI study's tables, from its per-flight rows: one row per cell, one per (cell, mode, source ≠ model).

:func:`aggregate` turns the rows of the study's flights into :class:`CellRow` (per cell: each mode's
:class:`ea_analysis.statistics.ModeSummary` and the seed-paired EA-vs-baseline comparison) and
:class:`SourceRow` (per cell with source ≠ model and mode: the seed-paired comparison of that source with
model-based INDI in the same cell, and how many of the paired flights of each stopped early); both
comparisons through :func:`paired_comparison` on :mod:`ea_analysis.statistics`. Each row writes itself as
the flat columns of ``cells.csv`` / ``vs_model.csv``, in their committed column order. :func:`verdict` reads
an interval. ROS-free, flies nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from ea_controller.config import Mode, XdotSource

from ea_analysis.effects import PairedEffectEstimate, paired_effect, with_holm
from ea_analysis.indi_cells import MODES, Cell
from ea_analysis.run_rows import Metric, RunRow, metric_value
from ea_analysis.statistics import ModeSummary, mode_summary, relative_improvement_interval

STUDY_METRICS: tuple[Metric, ...] = ("trk_pos_rmse_m", "trk_horizontal_rmse_m", "trk_vertical_rmse_m",
                                     "est_pos_rmse_m")
HEADLINE_METRIC: Metric = "trk_pos_rmse_m"

RowGroups = dict[tuple[str, str, float], list[RunRow]]
"""Flights by (label, preset, period): the flights of each cell."""


def group_rows(rows: Sequence[RunRow]) -> RowGroups:
    """Rows by (label, preset, period)."""
    out: RowGroups = {}
    for row in rows:
        out.setdefault((row["label"], row["preset"], float(row["value"])), []).append(row)
    return out


def cell_runs(groups: RowGroups, cell: Cell) -> list[RunRow]:
    """The flights of ``cell`` (both modes)."""
    return groups.get((cell.label, cell.preset, cell.period_s), [])


@dataclass(frozen=True)
class PairedEffect:
    """Seed-paired relative improvement of the other flights over the reference ones for one metric,
    100 (ref − other) / ref per seed in percent (positive = the other has the lower error), with its Student-t
    95 % interval, and both means over the paired seeds."""

    pct: float
    low: float
    high: float
    reference_mean: float
    other_mean: float


@dataclass(frozen=True)
class PairedComparison:
    """Two sets of flights compared seed by seed (flights with the same seed share every random stream,
    whatever the mode or xdot source): how many seeds pair up, and the :class:`PairedEffect` per metric."""

    paired_n: int
    effects: Mapping[Metric, PairedEffect]
    headline: PairedEffectEstimate | None = None  # HEADLINE_METRIC in the paper's form, Holm across its table

    def columns(self, prefix: str) -> dict[str, int | float | str]:
        """``paired_n`` and, per metric, ``{prefix}_{metric}_pct/_low/_high/_reference_mean/_other_mean``; then, for
        the headline metric, ``{prefix}_{metric}_paper_pct/_paper_low/_paper_high`` (the paper's form),
        ``_tost_low_90/_tost_high_90``, ``_p``, ``_p_holm`` and ``_verdict``."""
        out: dict[str, int | float | str] = {"paired_n": self.paired_n}
        for metric, effect in self.effects.items():
            out.update({f"{prefix}_{metric}_pct": effect.pct, f"{prefix}_{metric}_low": effect.low,
                        f"{prefix}_{metric}_high": effect.high,
                        f"{prefix}_{metric}_reference_mean": effect.reference_mean,
                        f"{prefix}_{metric}_other_mean": effect.other_mean})
        if self.headline is not None:
            e, name = self.headline, f"{prefix}_{HEADLINE_METRIC}"
            out.update({f"{name}_paper_pct": e.paper.mean, f"{name}_paper_low": e.paper.low,
                        f"{name}_paper_high": e.paper.high, f"{name}_tost_low_90": e.equivalence.low,
                        f"{name}_tost_high_90": e.equivalence.high, f"{name}_p": e.p_value,
                        f"{name}_p_holm": e.p_holm, f"{name}_verdict": str(e.verdict)})
        return out


def paired_comparison(reference: Sequence[RunRow], other: Sequence[RunRow]) -> PairedComparison:
    """Seed-paired relative improvement of ``other`` over ``reference`` flights for each of
    :data:`STUDY_METRICS` (the intervals are NaN when no seed pairs up), and the headline metric's effect in the
    paper's form (not yet Holm-corrected: :func:`aggregate` does that per table)."""
    theirs = {r["seed"]: r for r in reference}
    ours = {r["seed"]: r for r in other}
    seeds = sorted(set(theirs) & set(ours))
    effects = {}
    for metric in STUDY_METRICS:
        before = [metric_value(theirs[s], metric) for s in seeds]
        after = [metric_value(ours[s], metric) for s in seeds]
        ci = relative_improvement_interval(before, after)
        effects[metric] = PairedEffect(ci.mean, ci.low, ci.high,
                                       float(np.mean(before)) if seeds else math.nan,
                                       float(np.mean(after)) if seeds else math.nan)
    headline = (paired_effect([metric_value(theirs[s], HEADLINE_METRIC) for s in seeds],
                              [metric_value(ours[s], HEADLINE_METRIC) for s in seeds]) if seeds else None)
    return PairedComparison(len(seeds), effects, headline)


def holm_corrected(comparisons: Sequence[PairedComparison]) -> list[PairedComparison]:
    """``comparisons`` (one table's rows) with their headline effects Holm-corrected together."""
    present = [i for i, c in enumerate(comparisons) if c.headline is not None]
    corrected = with_holm([h for i in present if (h := comparisons[i].headline) is not None])
    out = list(comparisons)
    for i, effect in zip(present, corrected, strict=True):
        out[i] = replace(comparisons[i], headline=effect)
    return out


@dataclass(frozen=True)
class CellRow:
    """One cell with flights: each mode's summary and EA against baseline, seed-paired (positive = EA has the
    lower error)."""

    cell: Cell
    modes: Mapping[str, ModeSummary]  # baseline, ea
    ea_vs_baseline: PairedComparison

    @property
    def where(self) -> str:
        """How a finding names the row: '`cell`, source'."""
        return f"`{self.cell.key}`, {self.cell.source}"

    def columns(self) -> dict[str, str | int | float]:
        """The row of cells.csv: the cell's columns, both modes' columns, ``improvement_*`` of EA vs baseline."""
        out: dict[str, str | int | float] = dict(self.cell.columns())
        for mode, summary in self.modes.items():
            out.update(summary.columns(mode))
        out.update(self.ea_vs_baseline.columns("improvement"))
        return out


@dataclass(frozen=True)
class SourceRow:
    """One (cell with source ≠ model, mode): the source against model-based INDI in the same cell and mode,
    seed-paired (positive = the source has the lower error), and how many of the paired flights of the source
    (``stopped``) and of model-based INDI (``model_stopped``) stopped early."""

    cell: Cell
    mode: str
    vs_model: PairedComparison
    stopped: int
    model_stopped: int

    @property
    def where(self) -> str:
        """How a finding names the row: '`cell`, mode'."""
        return f"`{self.cell.key}`, {self.mode}"

    def columns(self) -> dict[str, str | int | float]:
        """The row of vs_model.csv: the cell's columns, the mode, ``vs_model_*`` and both stop counts."""
        return {**self.cell.columns(), "mode": self.mode, **self.vs_model.columns("vs_model"),
                "stopped": self.stopped, "model_stopped": self.model_stopped}


def aggregate(rows: Sequence[RunRow], cells: Sequence[Cell]) -> tuple[list[CellRow], list[SourceRow]]:
    """(cell rows, source rows) from the rows of the study's flights, in the order of ``cells`` (cells without
    flights have no row; a source row needs at least one seed flown by both); the headline effects Holm-corrected
    across all cell rows (EA vs baseline) and across all source rows (source vs model)."""
    groups = group_rows(rows)
    cell_rows, source_rows = [], []
    by_key = {(c.key, c.source): c for c in cells}
    for cell in cells:
        runs = cell_runs(groups, cell)
        if not runs:
            continue
        by_mode = {mode: [r for r in runs if r["mode"] == mode] for mode in MODES}
        cell_rows.append(CellRow(
            cell, {mode: mode_summary(by_mode[mode], (*STUDY_METRICS, "saturation_fraction"), flown_duration=True)
                   for mode in MODES},
            paired_comparison(by_mode[Mode.BASELINE], by_mode[Mode.EA])))
        reference = by_key.get((cell.key, XdotSource.MODEL.value))
        if cell.source == XdotSource.MODEL or reference is None:
            continue
        model_runs = cell_runs(groups, reference)
        for mode in MODES:
            model_mode = [r for r in model_runs if r["mode"] == mode]
            comparison = paired_comparison(model_mode, by_mode[mode])
            if not comparison.paired_n:
                continue
            seeds = {r["seed"] for r in model_mode} & {r["seed"] for r in by_mode[mode]}
            source_rows.append(SourceRow(
                cell, mode, comparison,
                stopped=sum(1 for r in by_mode[mode] if r["seed"] in seeds and r.get("stopped")),
                model_stopped=sum(1 for r in model_mode if r["seed"] in seeds and r.get("stopped"))))
    cell_rows = [replace(r, ea_vs_baseline=c)
                 for r, c in zip(cell_rows, holm_corrected([r.ea_vs_baseline for r in cell_rows]), strict=True)]
    source_rows = [replace(r, vs_model=c)
                   for r, c in zip(source_rows, holm_corrected([r.vs_model for r in source_rows]), strict=True)]
    return cell_rows, source_rows


def verdict(low: float, high: float) -> str:
    """'better' when the interval of the improvement lies above zero, 'worse' below, else no difference."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "undetermined"
    return "better" if low > 0 else "worse" if high < 0 else "no significant difference"


EA_VERDICTS = {"better": "EA helps", "worse": "EA hurts", "no significant difference": "EA makes no significant "
               "difference", "undetermined": "EA's effect is undetermined"}
