"""docs/indi.md: the INDI study's page, its figures and its CSVs, from the rows of its flights (ROS-free).

:func:`write_study_outputs` is everything the study derives from its per-flight rows: ``cells.csv`` and
``vs_model.csv`` (:mod:`ea_analysis.indi_tables`), ``summary.json``, the figures, the page (stamped with the
command and git revision; its findings are generated from the tables, and every table counts, per cell, the
flights that stopped early: they stay in the means) and the README's block (:mod:`ea_analysis.prose`).
``ea_experiments.indi_study`` calls it after flying; :func:`rebuild_pages` (``scripts/study.py
--pages-only``) calls it on a committed ``runs.csv``, flying nothing.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from ea_bag.provenance import stamp
from ea_controller.config import XdotSource
from ea_flight.flight_config import flight_config
from ea_model.mixer import wrench_to_rotor_thrusts
from ea_model.timing import StateSource
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ea_analysis.effect_text import effects_note, p_text, paper_form_text
from ea_analysis.effects import PairedEffectEstimate, Verdict
from ea_analysis.indi_cells import (
    ESTIMATED_SUFFIX,
    MAIN_PERIOD_S,
    MAIN_PRESET,
    MISMATCH_PARAMETERS,
    MODES,
    XDOT_SOURCES,
    Cell,
    default_cells,
    sources_for,
)
from ea_analysis.indi_tables import (
    EA_VERDICTS,
    HEADLINE_METRIC,
    STUDY_METRICS,
    CellRow,
    PairedEffect,
    RowGroups,
    SourceRow,
    aggregate,
    cell_runs,
    group_rows,
    verdict,
)
from ea_analysis.plotting import EXTRA_COLOURS, input_limits
from ea_analysis.prose import indi_summary, write_block
from ea_analysis.rebuild import Printer, Settings, flight_provenance, load_rebuild_source
from ea_analysis.run_rows import Metric, RunRow, metric_value, write_csv
from ea_analysis.statistics import (
    STOPPED_NOTE,
    mean_interval,
    mean_std_text,
    minimum_detectable_effect,
    stopped_text,
    three_digits,
)

METRIC_TITLES: dict[Metric, str] = {"trk_pos_rmse_m": "trk. total", "trk_horizontal_rmse_m": "trk. horizontal",
                                    "trk_vertical_rmse_m": "trk. vertical", "est_pos_rmse_m": "est. pos"}
SOURCE_COLOURS = dict(zip(XDOT_SOURCES, EXTRA_COLOURS, strict=False))
MODE_STYLES = {"baseline": "--", "ea": "-"}
FIGURE_SUBDIR = Path("figures") / "indi"


@dataclass(frozen=True)
class IndiPageOptions:
    """Where the study's outputs go and which cells it has (the page's part of ``scripts/study.py``'s flags).

    ``out``: the results directory (cells.csv, vs_model.csv, summary.json); ``page``: the generated page (its
    figures under ``figures/indi/`` beside it); ``cells``: the study's cells, in the order of its tables (only
    those with flights among the rows are shown); ``readme``: the README whose generated block of this page to
    rewrite (None: leave it).
    """

    out: Path
    page: Path
    cells: tuple[Cell, ...] = field(default_factory=default_cells)
    readme: Path | None = None


# ------------------------------------------------------------------------------------ figures


def _interval(runs: Sequence[RunRow], metric: Metric) -> tuple[float, float]:
    """(mean, half width of its Student-t 95 % interval) over runs (half width 0 for one run)."""
    ci = mean_interval([metric_value(r, metric) for r in runs])
    return ci.mean, (ci.high - ci.low) / 2.0


def _runs_of(groups: RowGroups, cell: Cell, mode: str) -> list[RunRow]:
    """The flights of ``cell`` in ``mode``."""
    return [r for r in cell_runs(groups, cell) if r["mode"] == mode]


def _scale_sweep(cells: Sequence[Cell], preset: str, period: float, parameter: str, source: str) -> list[Cell]:
    """The matched cell and the cells mismatching ``parameter`` (state estimate), ordered by scale."""
    chosen = [c for c in cells if c.preset == preset and c.period_s == period and c.source == source
              and c.state_source == StateSource.ESTIMATE and (c.perturbation.kind == "matched" or
                                                             c.perturbation.parameter == parameter)]
    return sorted(chosen, key=lambda c: c.perturbation.scale)


def _scale_lines(ax: Axes, groups: RowGroups, cells: Sequence[Cell], preset: str, period: float, parameter: str,
                 metric: Metric) -> None:
    """One line per source and mode: mean ± 95 % CI of ``metric`` against the model scale of ``parameter``
    (sources dodged by ±0.008 in scale so their bars do not hide each other)."""
    for index, source in enumerate(XDOT_SOURCES):
        sweep = _scale_sweep(cells, preset, period, parameter, source)
        for mode in MODES:
            points = [(c.perturbation.scale, *_interval(_runs_of(groups, c, mode), metric)) for c in sweep
                      if _runs_of(groups, c, mode)]
            if not points:
                continue
            scale, mean, half = (np.array(v) for v in zip(*points, strict=True))
            ax.errorbar(scale + 0.008 * (index - 1), mean, yerr=np.nan_to_num(half), color=SOURCE_COLOURS[source],
                        linestyle=MODE_STYLES[mode], marker="o", markersize=3, capsize=3, label=f"{source} {mode}")


def mismatch_figure(rows: Sequence[RunRow], cells: Sequence[Cell], path: Path) -> Path:
    """paper_text T = 20 s: each error (rows) against each model scale (columns), every source and mode."""
    groups = group_rows(rows)
    parameters = [p for p in MISMATCH_PARAMETERS if any(c.perturbation.parameter == p for c in cells)]
    columns = max(1, len(parameters))
    fig, axes = plt.subplots(len(STUDY_METRICS), columns, figsize=(max(7.0, 3.6 * columns), 11), dpi=100,
                             squeeze=False, sharex="col")
    for column, parameter in enumerate(parameters):
        for line, metric in enumerate(STUDY_METRICS):
            ax = axes[line, column]
            _scale_lines(ax, groups, cells, MAIN_PRESET, MAIN_PERIOD_S, parameter, metric)
            ax.grid(alpha=0.3)
            if column == 0:
                ax.set_ylabel(f"{METRIC_TITLES[metric]} RMSE [m]")
        axes[-1, column].set_xlabel(f"controller.model.{parameter}_scale")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{MAIN_PRESET}, T = {MAIN_PERIOD_S:g} s: RMSE vs model mismatch\n(mean, 95 % CI over the seeds; "
                 "baseline dashed, EA solid)", fontsize=10)
    return _save(fig, path)


def mass_figure(rows: Sequence[RunRow], cells: Sequence[Cell], path: Path) -> Path:
    """Tracking RMSE against the mass scale for each (preset, period) flown with a mass mismatch."""
    groups = group_rows(rows)
    settings = sorted({(c.preset, c.period_s) for c in cells if c.perturbation.parameter == "mass"},
                      key=lambda s: (s[0], -s[1]))
    fig, axes = plt.subplots(1, max(1, len(settings)), figsize=(3.8 * max(1, len(settings)), 4), dpi=100,
                             squeeze=False)
    for ax, (preset, period) in zip(axes[0], settings, strict=False):
        _scale_lines(ax, groups, cells, preset, period, "mass", HEADLINE_METRIC)
        ax.set_title(f"{preset}, T = {period:g} s", fontsize=9)
        ax.set_xlabel("controller.model.mass_scale")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("trk. total RMSE [m]")
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)


def disturbance_figure(rows: Sequence[RunRow], cells: Sequence[Cell], path: Path) -> Path:
    """Bars of tracking and estimation RMSE for the matched and disturbed cells of paper_text T = 20 s."""
    groups = group_rows(rows)
    chosen = [c for c in cells if c.preset == MAIN_PRESET and c.period_s == MAIN_PERIOD_S
              and c.perturbation.kind in ("matched", "disturbance")]
    settings = sorted({(c.perturbation.name, c.state_source) for c in chosen}, key=lambda s: (s[1], s[0] != "matched",
                                                                                               s[0]))
    bars = [(source, mode) for source in XDOT_SOURCES for mode in MODES]
    width = 0.8 / len(bars)
    fig, axes = plt.subplots(2, 1, figsize=(11, 7.5), dpi=100, sharex=True)
    panels: tuple[Metric, Metric] = (HEADLINE_METRIC, "est_pos_rmse_m")
    for ax, metric in zip(axes, panels, strict=True):
        for b, (source, mode) in enumerate(bars):
            xs, means, halves = [], [], []
            for i, (name, state) in enumerate(settings):
                cell = next((c for c in chosen if (c.perturbation.name, c.state_source, c.source) ==
                             (name, state, source)), None)
                runs = _runs_of(groups, cell, mode) if cell else []
                if runs:
                    mean, half = _interval(runs, metric)
                    xs.append(i + (b - (len(bars) - 1) / 2) * width)
                    means.append(mean)
                    halves.append(half)
            if xs:
                ax.bar(xs, means, width, yerr=np.nan_to_num(halves), color=SOURCE_COLOURS[source], capsize=2,
                       alpha=0.55 if mode == "baseline" else 1.0, label=f"{source} {mode}")
        ax.set_yscale("log")
        ax.set_ylabel(f"{METRIC_TITLES[metric]} RMSE [m]")
        ax.grid(alpha=0.3, which="both", axis="y")
    axes[1].set_xticks(range(len(settings)), [f"{name}\nstate {state}" for name, state in settings], fontsize=8)
    axes[0].legend(fontsize=7, ncol=3)
    axes[0].set_title(f"{MAIN_PRESET}, T = {MAIN_PERIOD_S:g} s: disturbances (mean, 95 % CI; baseline pale, EA solid)",
                      fontsize=10)
    return _save(fig, path)


def _save(fig: Figure, path: Path) -> Path:
    """Lay out, write, close."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------ tables


def _ci(effect: PairedEffect) -> str:
    """'+m % [lo, hi]' of a paired effect; — when it is undefined."""
    if not math.isfinite(effect.pct):
        return "—"
    return f"{effect.pct:+.2f} % [{effect.low:+.2f}, {effect.high:+.2f}]"


def _both(entry: CellRow, metric: Metric, scale: float = 1.0) -> str:
    """'baseline mean ± std / EA mean ± std' of a metric in a cell row."""
    baseline, ea = entry.modes["baseline"], entry.modes["ea"]
    return f"{mean_std_text(baseline, metric, scale)} / {mean_std_text(ea, metric, scale)}"


def _cell_head(cell: Cell) -> str:
    """The first five columns of a table row: preset, T, perturbation, state source, xdot source."""
    return f"| {cell.preset} | {cell.period_s:g} | {cell.perturbation.name} | {cell.state_source} | {cell.source} |"


def verdict_text(verdict: Verdict, subject: str = "EA") -> str:
    """A verdict of :mod:`ea_analysis.effects` naming who is better or worse ('source worse' for source rows)."""
    return str(verdict).replace("EA ", f"{subject} ", 1)


def _corrected(effect: PairedEffectEstimate | None, subject: str = "EA") -> str:
    """'paper's form [95 % CI] | p (Holm) | verdict' cells of a headline effect."""
    if effect is None:
        return "— | — | —"
    return f"{paper_form_text(effect)} | {p_text(effect.p_holm)} | {verdict_text(effect.verdict, subject)}"


def cell_table(cell_rows: Sequence[CellRow]) -> list[str]:
    """One row per cell: both modes' errors, EA vs baseline (the mean of per-seed changes, and the paper's form with
    its Holm-corrected p-value and verdict), saturation, stops (under the effects note and :data:`STOPPED_NOTE`)."""
    lines = [effects_note(sum(1 for e in cell_rows if e.ea_vs_baseline.headline is not None),
                          "EA vs baseline, trk. total"), "", STOPPED_NOTE, "",
             "| preset | T [s] | perturbation | state | xdot source | stopped (baseline / EA) | "
             "trk. total [m] baseline / EA | EA vs baseline, trk. total [95 % CI] | EA effect, paper's form "
             "[95 % CI] | p (Holm) | verdict | trk. horizontal [m] | trk. vertical [m] | est. pos [m] | "
             "saturated steps [%] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for entry in cell_rows:
        lines.append(
            f"{_cell_head(entry.cell)} {_mode_stops(entry)} | {_both(entry, 'trk_pos_rmse_m')} | "
            f"{_ci(entry.ea_vs_baseline.effects['trk_pos_rmse_m'])} | {_corrected(entry.ea_vs_baseline.headline)} | "
            f"{_both(entry, 'trk_horizontal_rmse_m')} | "
            f"{_both(entry, 'trk_vertical_rmse_m')} | {_both(entry, 'est_pos_rmse_m')} | "
            f"{_both(entry, 'saturation_fraction', 100.0)} |")
    return lines


def _mode_stops(entry: CellRow) -> str:
    """'k of n / k of n': how many of a cell's baseline and EA flights stopped early."""
    baseline, ea = entry.modes["baseline"], entry.modes["ea"]
    return f"{stopped_text(baseline.stopped, baseline.runs)} / {stopped_text(ea.stopped, ea.runs)}"


def source_table(source_rows: Sequence[SourceRow]) -> list[str]:
    """One row per (cell, mode, source ≠ model): the paired improvement over model-based INDI per metric, and how
    many of the paired flights of the source and of model-based INDI stopped early (under :data:`STOPPED_NOTE`)."""
    lines = [effects_note(sum(1 for r in source_rows if r.vs_model.headline is not None),
                          f"Source vs model, {METRIC_TITLES[HEADLINE_METRIC]} (b = model, e = the source)"), "",
             STOPPED_NOTE, "",
             "| preset | T [s] | perturbation | state | xdot source | mode | paired seeds | stopped (source / model) | "
             + " | ".join(f"{METRIC_TITLES[m]} vs model [95 % CI]" for m in STUDY_METRICS)
             + f" | {METRIC_TITLES[HEADLINE_METRIC]} vs model, paper's form [95 % CI] | p (Holm) | verdict |",
             "|---|---|---|---|---|---|---|---|" + "---|" * (len(STUDY_METRICS) + 3)]
    for row in source_rows:
        lines.append(f"{_cell_head(row.cell)} {row.mode} | {row.vs_model.paired_n} | {_source_stops(row)} | "
                     + " | ".join(_ci(row.vs_model.effects[m]) for m in STUDY_METRICS)
                     + f" | {_corrected(row.vs_model.headline, 'source')} |")
    return lines


def _source_stops(row: SourceRow) -> str:
    """'k of n / k of n': the paired flights of a source row that stopped early, the source's and model's."""
    return (f"{stopped_text(row.stopped, row.vs_model.paired_n)} / "
            f"{stopped_text(row.model_stopped, row.vs_model.paired_n)}")


def stop_table(cell_rows: Sequence[CellRow]) -> list[str]:
    """Cells with flights that stopped early: how many, how long they flew, the first reason."""
    stopped = [(e, m) for e in cell_rows for m in MODES if e.modes[m].stopped]
    if not stopped:
        return ["No flight stopped early."]
    lines = [STOPPED_NOTE, "",
             "| preset | T [s] | perturbation | state | xdot source | mode | stopped | mean flown [s] | first reason |",
             "|---|---|---|---|---|---|---|---|---|"]
    for entry, mode in stopped:
        summary = entry.modes[mode]
        flown = math.nan if summary.flown_s_mean is None else summary.flown_s_mean
        lines.append(f"{_cell_head(entry.cell)} {mode} | {summary.stopped} of {summary.runs} | {flown:.2f} | "
                     f"{summary.stop_reason} |")
    return lines


# ------------------------------------------------------------------------------------ findings


def _stop_note(stopped: int, of: int, who: str) -> str:
    """'; k of n WHO flights stopped early' when any did, else ''."""
    return f"; {stopped} of {of} {who} flights stopped early" if stopped else ""


def source_statement(row: SourceRow, metric: Metric = HEADLINE_METRIC) -> str:
    """One finding: a source against model-based INDI in one cell and mode (parsed by the tests)."""
    effect, paired_n, source = row.vs_model.effects[metric], row.vs_model.paired_n, row.cell.source
    stops = _stop_note(row.stopped, paired_n, source) + _stop_note(row.model_stopped, paired_n, "model")
    return (f"* `{row.cell.key}`, {row.mode}: {source} vs model, {METRIC_TITLES[metric]}: "
            f"**{verdict(effect.low, effect.high)}**, {effect.pct:+.2f} % [{effect.low:+.2f}, {effect.high:+.2f}] "
            f"({paired_n} paired seeds; model {three_digits(effect.reference_mean)} m, "
            f"{source} {three_digits(effect.other_mean)} m{stops})"
            f"{_corrected_note(row.vs_model.headline, metric, 'source')}.")


def ea_statement(entry: CellRow, metric: Metric = HEADLINE_METRIC) -> str:
    """One finding: EA against baseline in one cell (parsed by the tests)."""
    effect = entry.ea_vs_baseline.effects[metric]
    baseline, ea = entry.modes["baseline"], entry.modes["ea"]
    stops = _stop_note(baseline.stopped, baseline.runs, "baseline") + _stop_note(ea.stopped, ea.runs, "EA")
    return (f"* `{entry.cell.key}`, {entry.cell.source}: **{EA_VERDICTS[verdict(effect.low, effect.high)]}**, "
            f"{METRIC_TITLES[metric]} {effect.pct:+.2f} % [{effect.low:+.2f}, {effect.high:+.2f}] "
            f"({entry.ea_vs_baseline.paired_n} paired seeds; baseline {three_digits(effect.reference_mean)} m, EA "
            f"{three_digits(effect.other_mean)} m{stops}){_corrected_note(entry.ea_vs_baseline.headline, metric)}.")


def _corrected_note(effect: PairedEffectEstimate | None, metric: Metric, subject: str = "EA") -> str:
    """'; paper's form … (Holm p …): verdict' after a finding of the headline metric (uncorrected t-interval first)."""
    if effect is None or metric != HEADLINE_METRIC:
        return ""
    return (f"; paper's form {paper_form_text(effect)} (Holm p {p_text(effect.p_holm)}): "
            f"**{verdict_text(effect.verdict, subject)}**")


def corrected_summary(effects: Sequence[PairedEffectEstimate | None], what: str, subject: str = "EA") -> str:
    """'After the Holm correction …: EA better in a, … of n' over one table's headline effects."""
    verdicts = [e.verdict for e in effects if e is not None]
    return (f"* **{what}, after the Holm correction across the {len(verdicts)} rows of its table and the "
            "equivalence test (TOST at ±2 %)**: "
            + ", ".join(f"{verdict_text(v, subject)} in {verdicts.count(v)}" for v in Verdict) + ".")


Compared = tuple[PairedEffect, str]
"""One comparison of a finding: its paired effect and how the finding names it ('`cell`, mode or source')."""


def _extreme(compared: Sequence[Compared], largest: bool) -> str:
    """'by +a % to +b % (largest: `cell`, mode)' over the comparisons of one verdict."""
    values = sorted(compared, key=lambda c: c[0].pct)
    if not values:
        return ""
    top = values[-1] if largest else values[0]
    low, high = values[0][0].pct, values[-1][0].pct
    return f" by {low:+.2f} % to {high:+.2f} % ({'largest' if largest else 'most'}: {top[1]})"


def _verdict_counts(compared: Sequence[Compared], words: tuple[str, str, str]) -> str:
    """'<better> n (by ..), <worse> m (by ..), <none> k[, undetermined in u]' of the comparisons' intervals."""
    split = {v: [c for c in compared if verdict(c[0].low, c[0].high) == v]
             for v in ("better", "worse", "no significant difference", "undetermined")}
    better, worse, none = words
    return (f"{better} {len(split['better'])}{_extreme(split['better'], True)}, {worse} "
            f"{len(split['worse'])}{_extreme(split['worse'], False)}, {none} "
            f"{len(split['no significant difference'])}"
            + (f", undetermined in {len(split['undetermined'])}" if split["undetermined"] else ""))


def source_summary(source_rows: Sequence[SourceRow], source: str, metric: Metric) -> str:
    """How often ``source`` beats model-based INDI on ``metric`` over every (cell, mode), and by how much."""
    rows = [r for r in source_rows if r.cell.source == source]
    return (f"* **{source} vs model, {METRIC_TITLES[metric]}**: over {len(rows)} (cell, mode) comparisons {source} "
            + _verdict_counts([(r.vs_model.effects[metric], r.where) for r in rows],
                              ("is better in", "worse in", "not significantly different in"))
            + ".")


def source_by_perturbation(source_rows: Sequence[SourceRow], metric: Metric = HEADLINE_METRIC) -> list[str]:
    """Per (source, perturbation, state source) over presets, periods and modes: how many comparisons with model
    are better, worse or not different, and the range of the significant changes."""
    lines = [STOPPED_NOTE, "",
             f"| xdot source | perturbation | state | comparisons | stopped (source / model) | better | worse | "
             f"no significant difference | significant changes of {METRIC_TITLES[metric]} vs model |",
             "|---|---|---|---|---|---|---|---|---|"]
    keys: list[tuple[str, str, str]] = []
    for row in source_rows:
        key = (row.cell.source, row.cell.perturbation.name, row.cell.state_source)
        if key not in keys:
            keys.append(key)
    for source, perturbation, state in keys:
        group = [r for r in source_rows
                 if (r.cell.source, r.cell.perturbation.name, r.cell.state_source) == (source, perturbation, state)]
        effects = [r.vs_model.effects[metric] for r in group]
        verdicts = [verdict(e.low, e.high) for e in effects]
        significant = sorted(e.pct for e, v in zip(effects, verdicts, strict=True) if v in ("better", "worse"))
        changes = f"{significant[0]:+.2f} % to {significant[-1]:+.2f} %" if significant else "—"
        flights = sum(r.vs_model.paired_n for r in group)
        stops = (f"{stopped_text(sum(r.stopped for r in group), flights)} / "
                 f"{stopped_text(sum(r.model_stopped for r in group), flights)}")
        lines.append(f"| {source} | {perturbation} | {state} | {len(group)} | {stops} | {verdicts.count('better')} | "
                     f"{verdicts.count('worse')} | {verdicts.count('no significant difference')} | {changes} |")
    return lines


def ea_summary(cell_rows: Sequence[CellRow], metric: Metric = HEADLINE_METRIC) -> str:
    """How often EA helps or hurts over every (cell, source)."""
    return (f"* **EA vs baseline, {METRIC_TITLES[metric]}**: over {len(cell_rows)} (cell, source) pairs EA "
            + _verdict_counts([(r.ea_vs_baseline.effects[metric], r.where) for r in cell_rows],
                              ("helps in", "hurts in", "makes no significant difference in"))
            + ".")


def disturbance_statements(cell_rows: Sequence[CellRow]) -> list[str]:
    """Each disturbed cell against the matched cell of the same preset, period, state source and source."""
    matched = {(e.cell.preset, e.cell.period_s, e.cell.state_source, e.cell.source): e for e in cell_rows
               if e.cell.perturbation.kind == "matched"}
    lines = []
    for entry in (e for e in cell_rows if e.cell.perturbation.kind == "disturbance"):
        cell = entry.cell
        reference = matched.get((cell.preset, cell.period_s, cell.state_source, cell.source))
        if reference is None:
            continue
        parts = []
        panels: tuple[Metric, Metric] = (HEADLINE_METRIC, "est_pos_rmse_m")
        for metric in panels:
            ours, theirs = entry.modes["baseline"].mean(metric), reference.modes["baseline"].mean(metric)
            parts.append(f"{METRIC_TITLES[metric]} {three_digits(ours)} m against {three_digits(theirs)} m matched "
                         f"({three_digits(ours / theirs if theirs else math.nan)} ×)")
        baseline = entry.modes["baseline"]
        stops = f"{baseline.stopped} of {baseline.runs} baseline flights stopped early" + (
            f" (first: {baseline.stop_reason})" if baseline.stopped else "")
        lines.append(f"* `{cell.key}`, {cell.source}, baseline: {'; '.join(parts)}; {stops}.")
    return lines


ESTIMATED_TARGETS = {"est_pos_rmse_m": 1.2, HEADLINE_METRIC: 1.5}
"""What issue 19 asked of the EKF with disturbance states, as multiples of the matched cell's RMSE: estimated
position ≤ 1.2× (every source), tracking ≤ 1.5× (observer- and sensor-based INDI)."""


def estimated_disturbance_summary(cell_rows: Sequence[CellRow]) -> list[str]:
    """The disturbance-state cells (``…_dstates``) against the matched cell of the same source and against the
    plain EKF's disturbed cell: flights completed, and the RMSE ratios against :data:`ESTIMATED_TARGETS`."""
    by_key = {(e.cell.preset, e.cell.period_s, e.cell.state_source, e.cell.source, e.cell.perturbation.name): e
              for e in cell_rows}
    lines = []
    for entry in (e for e in cell_rows if e.cell.perturbation.name.endswith(ESTIMATED_SUFFIX)):
        cell = entry.cell
        where = (cell.preset, cell.period_s, cell.state_source, cell.source)
        matched = by_key.get((*where, "matched"))
        plain = by_key.get((*where, cell.perturbation.name.removesuffix(ESTIMATED_SUFFIX)))
        if matched is None:
            continue
        flown = sum(m.runs for m in entry.modes.values())
        completed = flown - sum(m.stopped for m in entry.modes.values())
        parts = [f"{completed} of {flown} flights complete"
                 + (f" (plain EKF: {sum(m.runs - m.stopped for m in plain.modes.values())} of "
                    f"{sum(m.runs for m in plain.modes.values())})" if plain is not None else "")]
        for metric, target in ESTIMATED_TARGETS.items():
            if metric == HEADLINE_METRIC and cell.source == XdotSource.MODEL:
                continue
            ratios = [entry.modes[mode].mean(metric) / matched.modes[mode].mean(metric) for mode in MODES
                      if matched.modes[mode].mean(metric)]
            if ratios:
                worst = max(ratios)
                parts.append(f"{METRIC_TITLES[metric]} {three_digits(min(ratios))}–{three_digits(worst)}× the "
                             f"matched cell's over the modes (target ≤ {target:g}×: "
                             f"{'met' if worst <= target else 'missed'})")
        lines.append(f"* `{cell.key}`, {cell.source}: " + "; ".join(parts) + ".")
    return lines


def disturbance_reasoning(cells: Sequence[Cell]) -> list[str]:
    """Why the disturbances have the size they have, in the vehicle's own numbers."""
    lines = []
    vehicle = flight_config(MAIN_PRESET).vehicle
    for perturbation in sorted({c.perturbation for c in cells if c.perturbation.kind == "disturbance"
                                and not c.perturbation.name.endswith(ESTIMATED_SUFFIX)}, key=lambda p: p.name):
        values = dict(perturbation.overrides)
        force = np.asarray(values.get("sim.disturbance.force_n", (0.0, 0.0, 0.0)), dtype=float)
        torque = np.asarray(values.get("sim.disturbance.torque_nm", (0.0, 0.0, 0.0)), dtype=float)
        text = []
        if np.any(force):
            magnitude = float(np.linalg.norm(force))
            drag = vehicle.translational_drag
            axis = int(np.argmax(np.abs(force)))
            wind = math.sqrt(magnitude / drag[axis]) if drag[axis] > 0 else math.nan
            tilt = math.degrees(math.atan2(magnitude, vehicle.hover_thrust))
            text.append(f"{magnitude:g} N is {100 * magnitude / vehicle.hover_thrust:.1f} % of the weight m g = "
                        f"{vehicle.hover_thrust:.3g} N, the body's own drag at a relative airspeed of {wind:.1f} m/s "
                        f"(drag coefficient c_V = {drag[axis]:.4g} N s²/m²): a steady wind that the vehicle holds "
                        f"against by tilting {tilt:.1f}° (thrust {math.hypot(magnitude, vehicle.hover_thrust):.3g} N "
                        f"of the {vehicle.max_collective_thrust:.3g} N the rotors can give)")
        if np.any(torque):
            magnitude = float(np.linalg.norm(torque))
            per_rotor = np.abs(wrench_to_rotor_thrusts(np.array([0.0, *torque]), vehicle))
            authority = min(abs(high) for (_low, high), t in zip(input_limits(vehicle)[1:], torque, strict=True)
                            if t != 0)
            text.append(f"{magnitude:g} N m needs ±{float(np.max(per_rotor)):.3g} N per rotor "
                        f"({100 * float(np.max(per_rotor)) / (vehicle.hover_thrust / 4):.1f} % of a rotor's hover "
                        f"thrust) and is {100 * magnitude / authority:.1f} % of the torque range at hover on that axis "
                        f"(±{authority:.3g} N m); it equals a centre-of-mass offset of "
                        f"{1000 * magnitude / vehicle.hover_thrust:.2f} mm: a slightly unbalanced airframe or rotor")
        lines.append(f"* `{perturbation.name}` ({perturbation.description}, the whole flight): " + "; ".join(text)
                     + ".")
    return lines


def source_lines(cells: Sequence[Cell]) -> list[str]:
    """Which sources each preset flies, and why."""
    lines = []
    for preset in sorted({c.preset for c in cells}):
        flown = sorted({c.source for c in cells if c.preset == preset}, key=XDOT_SOURCES.index)
        imu = flight_config(preset).sensors.imu
        missing = [s for s in XDOT_SOURCES if s not in sources_for(preset)]
        why = (f"; {', '.join(missing)} is not flown: it needs the accelerometer and the gyro, and this preset has "
               f"sensors.imu.accel_enabled = {str(imu.accel_enabled).lower()}, gyro_enabled = "
               f"{str(imu.gyro_enabled).lower()} (it measures no specific force)") if missing else ""
        lines.append(f"* `{preset}`: xdot sources {', '.join(flown)}{why}.")
    return lines


def power_lines(cell_rows: Sequence[CellRow]) -> list[str]:
    """What the seeds can resolve: the smallest paired effect detected with 80 % power (one paired t-test)."""
    counts = sorted({e.ea_vs_baseline.paired_n for e in cell_rows if e.ea_vs_baseline.paired_n})
    if not counts:
        return []
    n = counts[0]
    return [f"Statistical power: with {n} paired seeds a two-sided paired t-test at α = 0.05 detects, with 80 % "
            f"power, a true mean improvement of {minimum_detectable_effect(n):.2f} standard deviations of the "
            "per-seed improvements; 'no significant difference' below means 'smaller than that, or absent'.", ""]


# ------------------------------------------------------------------------------------ the page


def write_page(command: str, page: Path, cells: Sequence[Cell], cell_rows: Sequence[CellRow],
               source_rows: Sequence[SourceRow], settings: Mapping[str, str | int], figures: Mapping[str, Path]
               ) -> Path:
    """The study's page at ``page``: stamp, what was flown and why, tables, figures, generated findings."""
    lines = ["# INDI study: where INDI's state derivative comes from, against model mismatch and disturbances", "",
             stamp(command), "", "## What was flown", ""]
    lines += [f"* {k}: {v}" for k, v in settings.items()]
    lines += ["", "xdot sources (`controller.xdot_source`): model = f(x̂, u_{k-1}) (then INDI equals NDI), observer = "
              "the backward difference of consecutive estimates, sensor = accelerometer and differentiated gyro "
              "through a Butterworth low-pass, the actuator state through the same filter.", ""]
    lines += source_lines(cells)
    lines += ["", "Perturbations (the controller's model is scaled, plant and estimator keep the true vehicle; "
              "a disturbance acts on the plant only):", ""]
    for perturbation in sorted({c.perturbation for c in cells}, key=lambda p: (p.kind, p.name)):
        lines.append(f"* `{perturbation.name}`: {perturbation.description}")
    lines += ["", "Why these disturbances: force and torque are separate cells so each effect is attributed to one "
              "cause. In the vehicle's numbers:", ""]
    lines += disturbance_reasoning(cells)
    lines += ["", "With `state_source estimate` the controller flies on the EKF's estimate, whose process model has "
              "no disturbance term; with `state_source truth` it flies on the ground truth (EA still takes Σ from "
              "the estimate). The disturbed cells are flown both ways, and the matched model with truth as their "
              "reference, so estimator and controller effects can be told apart. The cells named "
              f"`…{ESTIMATED_SUFFIX}` fly on the estimate of the EKF with disturbance states "
              "(`estimator.disturbance_states: true`), which estimates the wrench instead of absorbing it.", "",
              "Scores per flight (from its recording): trk = truth vs reference (total, world horizontal x–y, "
              "vertical z), est = truth vs estimate (position), saturated = fraction of control steps at a rotor "
              "limit. Intervals are seed-paired Student-t 95 %: EA vs baseline = 100 (baseline − EA) / baseline, "
              "source vs model = 100 (model − source) / model in the same cell and mode; positive = lower error. "
              "A flight that stops early (divergence) is scored over what it flew, stays in the means and is counted "
              "in the 'stopped' columns.",
              ""]
    lines += power_lines(cell_rows)
    lines += ["## Cells (mean ± std over the seeds; baseline / EA)", ""]
    lines += cell_table(cell_rows)
    lines += ["", "## Each xdot source against model-based INDI", ""]
    lines += source_table(source_rows)
    lines += ["", "## Flights that stopped early", ""]
    lines += stop_table(cell_rows)
    lines += ["", "## Figures", ""]
    lines += [f"![{name}]({path.relative_to(page.parent)})" for name, path in figures.items()]
    lines += ["", "## Findings (generated from the tables above)", "",
              "### Where sensor-based (and observer-based) INDI beats model-based INDI", ""]
    for source in (s for s in XDOT_SOURCES if s != XdotSource.MODEL):
        if any(r.cell.source == source for r in source_rows):
            lines += [source_summary(source_rows, source, metric) for metric in STUDY_METRICS]
    lines += [corrected_summary([r.vs_model.headline for r in source_rows],
                                f"Every source vs model, {METRIC_TITLES[HEADLINE_METRIC]} (the paper's form)",
                                "source")]
    lines += ["", "By perturbation (over presets, periods and modes; positive = lower error than model):", ""]
    lines += source_by_perturbation(source_rows)
    lines += ["", "Every comparison:", ""]
    lines += [source_statement(row) for row in source_rows]
    lines += ["", "### Does EA help or hurt?", "", ea_summary(cell_rows),
              corrected_summary([r.ea_vs_baseline.headline for r in cell_rows],
                                f"EA vs baseline, {METRIC_TITLES[HEADLINE_METRIC]} (the paper's form)"), ""]
    lines += [ea_statement(entry) for entry in cell_rows]
    disturbed = disturbance_statements(cell_rows)
    if disturbed:
        lines += ["", "### The disturbances against the matched model", "", *disturbed]
    estimated = estimated_disturbance_summary(cell_rows)
    if estimated:
        lines += ["", "### The EKF with disturbance states (`estimator.disturbance_states`)", "", *estimated]
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text("\n".join(lines) + "\n")
    return page


def flown_settings(cells: Sequence[Cell], rows: Sequence[RunRow], invocation: Mapping[str, str]) -> Settings:
    """'What was flown', from the rows (and the facts of the invocation that flew them,
    :func:`ea_analysis.rebuild.flight_provenance`)."""
    cycles = sorted({round(float(r["planned_duration_s"]) / float(r["value"]), 9) for r in rows})
    return {
        "cells": len(cells), "seeds": len({r["seed"] for r in rows}),
        "cycles per flight": ", ".join(f"{c:g}" for c in cycles) or "—",
        "modes": ", ".join(m for m in MODES if any(r["mode"] == m for r in rows)), "flights": len(rows),
        "simulated time [s]": f"{sum(float(r['planned_duration_s']) for r in rows):.0f}",
        "backend": "core (the ROS-free loop, bit-identical to the node graph, tested)",
        **flight_provenance(rows, invocation),
    }


def write_study_outputs(options: IndiPageOptions, command: str, rows: Sequence[RunRow],
                        invocation: Mapping[str, str]) -> Path:
    """Everything the study derives from its rows: cells.csv, vs_model.csv, summary.json under ``options.out``,
    the figures, the page and (with ``options.readme``) the README's block; the cells: those of ``options.cells``
    with flights among the rows."""
    groups = group_rows(rows)
    cells = tuple(c for c in options.cells if (c.label, c.preset, c.period_s) in groups)
    cell_rows, source_rows = aggregate(rows, cells)
    cell_columns, source_columns = [r.columns() for r in cell_rows], [r.columns() for r in source_rows]
    write_csv(cell_columns, options.out / "cells.csv")
    write_csv(source_columns, options.out / "vs_model.csv")
    figure_dir = options.page.parent / FIGURE_SUBDIR
    figures = {"RMSE vs model mismatch": mismatch_figure(rows, cells, figure_dir / "error_vs_mismatch.png"),
               "tracking RMSE vs mass mismatch per preset and period":
                   mass_figure(rows, cells, figure_dir / "mass_mismatch.png"),
               "disturbances": disturbance_figure(rows, cells, figure_dir / "disturbances.png")}
    settings = flown_settings(cells, rows, invocation)
    page = write_page(command, options.page, cells, cell_rows, source_rows, settings, figures)
    (options.out / "summary.json").write_text(json.dumps({"settings": settings, "cells": cell_columns,
                                                         "vs_model": source_columns}, indent=1, default=float))
    if options.readme is not None:
        link = os.path.relpath(options.page.resolve(), options.readme.resolve().parent)
        write_block(options.readme, options.page.stem,
                    indi_summary(link, "./scripts/study.py", rows, cell_rows, source_rows))
    return page


def rebuild_pages(options: IndiPageOptions, command: str, runs_csv: Path | None = None, say: Printer = print
                  ) -> int:
    """The page, its figures, cells.csv and vs_model.csv again from a committed ``runs.csv`` (default
    ``<options.out>/runs.csv``), flying nothing; the facts of the invocation that flew the runs from the
    ``summary.json`` beside it. The exit code: 0, or 2 when the CSV is missing."""
    loaded = load_rebuild_source("study", runs_csv or options.out / "runs.csv", options.readme, options.page, say)
    if loaded is None:
        return 2
    options.out.mkdir(parents=True, exist_ok=True)
    write_study_outputs(options, command, loaded.rows, loaded.invocation)
    say(f"rebuilt {options.page}, {options.out / 'cells.csv'}, {options.out / 'vs_model.csv'} from {loaded.csv} "
        f"({len(loaded.rows)} runs), flying nothing")
    return 0
