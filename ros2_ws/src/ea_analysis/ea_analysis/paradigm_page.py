"""The paradigms study's page (``docs/paradigms.md``), its table CSV and figure, from the flights' rows (ROS-free).

One table per flight setting (T = 20, 15, 10 s one cycle; T = 10 s ten cycles): per (filter, law, awareness)
the baseline and EA scores, EA's effect on the tracking error in both forms with their intervals, the
Holm-adjusted p-value across the table's cells and the verdict (``ea_analysis.effects``). Then the two
questions the issue asks, answered from the same rows: is EA's effect the same across filters (the
filtering-agnostic claim: the difference of effects between kinds, paired over seeds), and which combination
helps anywhere (lower bound > 0) and where each hurts. ``--pages-only`` rebuilds all of it from ``runs.csv``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from ea_bag.provenance import stamp

from ea_analysis.effects import (
    EQUIVALENCE_MARGIN_PCT,
    RESAMPLES,
    PairedEffectEstimate,
    difference_of_effects,
    paired_effect,
    with_holm,
)
from ea_analysis.paradigm_cells import KINDS, PRESET, ParadigmCell, default_cells
from ea_analysis.prose import interval, num
from ea_analysis.rebuild import Printer, Settings, flight_provenance, load_rebuild_source
from ea_analysis.run_rows import Metric, RunRow, metric_value, write_csv
from ea_analysis.statistics import STOPPED_NOTE, stopped_count, stopped_text
from ea_analysis.sweep_tables import GraphCheck

HEADLINE: Metric = "trk_pos_rmse_m"
FIGURE = "figures/paradigms/ea_effect.png"


@dataclass(frozen=True)
class PageOptions:
    """Where the study's outputs go and which cells it has."""

    out: Path
    page: Path
    cells: tuple[ParadigmCell, ...] = field(default_factory=default_cells)


@dataclass(frozen=True)
class CellResult:
    """One cell's paired flights (same seeds, sorted) and EA's effect on the tracking error."""

    cell: ParadigmCell
    baseline: list[RunRow]
    ea: list[RunRow]
    effect: PairedEffectEstimate

    def values(self, metric: Metric, mode: str) -> list[float]:
        """The metric over the cell's flights of ``mode``, in seed order."""
        return [metric_value(r, metric) for r in (self.baseline if mode == "baseline" else self.ea)]

    def mean(self, metric: Metric, mode: str) -> float:
        """The metric's mean over the mode's flights (NaN without flights)."""
        values = [v for v in self.values(metric, mode) if math.isfinite(v)]
        return sum(values) / len(values) if values else math.nan

    def columns(self) -> dict[str, str | int | float]:
        """The cell as a row of cells.csv."""
        c, e = self.cell, self.effect
        out: dict[str, str | int | float] = {
            "kind": c.kind, "law": c.law, "awareness": c.awareness, "period_s": c.period_s, "cycles": c.cycles,
            "pairs": len(self.ea)}
        metrics: tuple[Metric, ...] = (HEADLINE, "est_pos_rmse_m", "nees_twist_nees_mean", "saturation_fraction")
        for metric in metrics:
            for mode in ("baseline", "ea"):
                out[f"{mode}_{metric}_mean"] = self.mean(metric, mode)
        out |= {"baseline_stopped": stopped_count(self.baseline), "ea_stopped": stopped_count(self.ea),
                "effect_paper_pct": e.paper.mean, "effect_paper_low": e.paper.low, "effect_paper_high": e.paper.high,
                "effect_per_seed_pct": e.per_seed.mean, "effect_per_seed_low": e.per_seed.low,
                "effect_per_seed_high": e.per_seed.high, "p_value": e.p_value, "p_holm": e.p_holm,
                "tost_low_90": e.equivalence.low, "tost_high_90": e.equivalence.high, "verdict": str(e.verdict)}
        return out


def results(rows: Sequence[RunRow], cells: Sequence[ParadigmCell]) -> list[CellResult]:
    """The cells that have flights, paired by seed, with the Holm correction applied per flight setting."""
    by_label: dict[tuple[str, float], dict[int, RunRow]] = {}
    for row in rows:
        by_label.setdefault((row["label"], float(row["value"])), {})[int(row["seed"])] = row
    found: list[tuple[ParadigmCell, list[RunRow], list[RunRow]]] = []
    for cell in cells:
        base = by_label.get((cell.baseline_label, cell.period_s), {})
        ea = by_label.get((cell.label, cell.period_s), {})
        seeds = sorted(set(base) & set(ea))
        if seeds:
            found.append((cell, [base[s] for s in seeds], [ea[s] for s in seeds]))
    out: list[CellResult] = []
    for setting in dict.fromkeys(c.setting for c, _, _ in found):
        group = [(c, b, e) for c, b, e in found if c.setting == setting]
        effects = with_holm([paired_effect([metric_value(r, HEADLINE) for r in b],
                                           [metric_value(r, HEADLINE) for r in e]) for _, b, e in group])
        out += [CellResult(c, b, e, effect) for (c, b, e), effect in zip(group, effects, strict=True)]
    return out


# ------------------------------------------------------------------------------------ the page


def _mm(value: float) -> str:
    return "—" if not math.isfinite(value) else num(1000.0 * value)


def _p(value: float) -> str:
    if not math.isfinite(value):
        return "—"
    return "< 0.001" if value < 1e-3 else f"{value:.3f}"


def setting_title(cell: ParadigmCell) -> str:
    """'T = 10 s, 10 cycles' / 'T = 20 s, one cycle'."""
    cycles = "one cycle" if cell.cycles == 1.0 else f"{cell.cycles:g} cycles"
    return f"T = {cell.period_s:g} s, {cycles}"


def setting_table(entries: Sequence[CellResult]) -> list[str]:
    """The table of one flight setting."""
    lines = [f"### {setting_title(entries[0].cell)} ({len(entries)} cells; Holm across them)", "",
             "| filter · law · awareness | pairs | trk RMSE baseline / EA [mm] | EA effect, paper's form [95 % CI] "
             "| mean of per-seed changes [95 % CI] | p (Holm) | verdict | est RMSE baseline / EA [mm] "
             "| twist NEES baseline / EA | saturated baseline / EA | stopped baseline / EA |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in entries:
        e = r.effect
        lines.append(
            f"| {r.cell.title} | {len(r.ea)} | {_mm(r.mean(HEADLINE, 'baseline'))} / {_mm(r.mean(HEADLINE, 'ea'))} "
            f"| {interval(e.paper.mean, e.paper.low, e.paper.high)} "
            f"| {interval(e.per_seed.mean, e.per_seed.low, e.per_seed.high)} | {_p(e.p_holm)} | {e.verdict} "
            f"| {_mm(r.mean('est_pos_rmse_m', 'baseline'))} / {_mm(r.mean('est_pos_rmse_m', 'ea'))} "
            f"| {num(r.mean('nees_twist_nees_mean', 'baseline'))} / {num(r.mean('nees_twist_nees_mean', 'ea'))} "
            f"| {num(100 * r.mean('saturation_fraction', 'baseline'), 2)} % / "
            f"{num(100 * r.mean('saturation_fraction', 'ea'), 2)} % "
            f"| {stopped_text(stopped_count(r.baseline), len(r.baseline))} / "
            f"{stopped_text(stopped_count(r.ea), len(r.ea))} |")
    return lines


def agnostic_lines(entries: Sequence[CellResult]) -> list[str]:
    """Is EA's effect the same with every filter? effect(kind) − effect(ekf) per law, awareness and setting: the
    95 % interval (does it exclude 0?) and, as an equivalence test, the 90 % interval inside ±2 points."""
    lines = ["| setting | law · awareness | filter | effect − effect with ekf [95 % CI] "
             "| differs (95 % CI excludes 0)? "
             f"| equivalent (90 % CI inside ±{EQUIVALENCE_MARGIN_PCT:g} points)? |",
             "|---|---|---|---|---|---|"]
    index = {(r.cell.setting, r.cell.law, r.cell.awareness, r.cell.kind): r for r in entries}
    same = differ = equivalent = 0
    for r in entries:
        if r.cell.kind == "ekf":
            continue
        reference = index.get((r.cell.setting, r.cell.law, r.cell.awareness, "ekf"))
        if reference is None:
            continue
        seeds = sorted({int(x["seed"]) for x in reference.ea} & {int(x["seed"]) for x in r.ea})

        def pick(rows: Sequence[RunRow], wanted: list[int] = seeds) -> list[float]:
            by_seed = {int(x["seed"]): metric_value(x, HEADLINE) for x in rows}
            return [by_seed[s] for s in wanted]

        samples = (pick(reference.baseline), pick(reference.ea), pick(r.baseline), pick(r.ea))
        diff = difference_of_effects(*samples)
        narrow = difference_of_effects(*samples, confidence=0.90)
        holds = diff.low <= 0.0 <= diff.high
        within = narrow.low > -EQUIVALENCE_MARGIN_PCT and narrow.high < EQUIVALENCE_MARGIN_PCT
        same, differ, equivalent = same + holds, differ + (not holds), equivalent + within
        lines.append(f"| {setting_title(r.cell)} | {r.cell.law} · {r.cell.awareness} | {r.cell.kind} | "
                     f"{interval(diff.mean, diff.low, diff.high)} | {'no (0 inside)' if holds else 'yes'} | "
                     f"{'yes' if within else 'NO'} |")
    lines += ["", f"Of {same + differ} comparisons, EA's effect with another filter differs from its effect with "
              f"the EKF (95 % interval excludes 0) in {differ} and is indistinguishable in {same}; it is "
              f"equivalent within ±{EQUIVALENCE_MARGIN_PCT:g} points (90 % interval) in {equivalent} and not "
              f"shown equivalent in {same + differ - equivalent}. A difference can be significant and negligible "
              "at once: paired flights differ only in the filter, so tiny differences are resolved."]
    return lines


def _mean_of(rows: Sequence[RunRow], key: str) -> float:
    values = [float(v) for r in rows if isinstance(v := r.get(key), int | float) and math.isfinite(float(v))]
    return sum(values) / len(values) if values else math.nan


def filter_lines(entries: Sequence[CellResult]) -> list[str]:
    """What each filter gives EA to work with (baseline flights, INDI, each setting): the correlations of Σ̄ the
    additive term reads, the estimate's accuracy, and how far the tracking differs from the EKF's, seed by seed."""
    lines = ["| setting | filter | mean ρ_vv | mean ρ_vω | mean 1 − det Σ̄ | est RMSE [mm] | trk RMSE [mm] | "
             "largest per-seed trk difference to ekf |", "|---|---|---|---|---|---|---|---|"]
    by_key = {(r.cell.setting, r.cell.kind): r for r in entries if r.cell.law == "indi"}
    for (setting, kind), r in by_key.items():
        reference = by_key.get((setting, "ekf"))
        largest = math.nan
        if reference is not None:
            ekf = {int(x["seed"]): metric_value(x, HEADLINE) for x in reference.baseline}
            ratios = [abs(metric_value(x, HEADLINE) / ekf[int(x["seed"])] - 1.0) for x in r.baseline
                      if int(x["seed"]) in ekf]
            largest = max(ratios) if ratios else math.nan
        lines.append(f"| {setting_title(r.cell)} | {kind} | {num(_mean_of(r.baseline, 'sigma_rho_vv_mean'))} | "
                     f"{num(_mean_of(r.baseline, 'sigma_rho_vw_mean'))} | "
                     f"{num(_mean_of(r.baseline, 'one_minus_det_sigma_mean'))} | "
                     f"{_mm(r.mean('est_pos_rmse_m', 'baseline'))} | {_mm(r.mean(HEADLINE, 'baseline'))} | "
                     + ("—" if not math.isfinite(largest) else f"{num(100 * largest, 2)} %") + " |")
    return lines


def _finding(entry: CellResult) -> str:
    effect = entry.effect.paper
    return (f"  * {setting_title(entry.cell)}, {entry.cell.title}: {interval(effect.mean, effect.low, effect.high)} "
            f"(Holm p {_p(entry.effect.p_holm)})")


def findings(entries: Sequence[CellResult]) -> list[str]:
    """Which combination helps anywhere (lower bound > 0), and where each hurts (upper bound < 0)."""
    helps = [r for r in entries if r.effect.paper.low > 0.0]
    hurts = [r for r in entries if r.effect.paper.high < 0.0]
    lines = [f"* EA helps (paper's form, 95 % lower bound > 0) in {len(helps)} of {len(entries)} cells"
             + (":" if helps else ".")]
    lines += [_finding(r) for r in helps]
    lines.append(f"* EA hurts (95 % upper bound < 0) in {len(hurts)} of {len(entries)} cells"
                 + (":" if hurts else "."))
    lines += [_finding(r) for r in hurts]
    counts: dict[str, int] = {}
    for r in entries:
        counts[str(r.effect.verdict)] = counts.get(str(r.effect.verdict), 0) + 1
    lines.append("* Verdicts after Holm and TOST: " + ", ".join(f"{k}: {v}" for k, v in sorted(counts.items())))
    return lines


def effect_figure(entries: Sequence[CellResult], path: Path) -> Path:
    """EA's effect (paper's form, 95 % CI) per cell, one panel per setting."""
    settings = list(dict.fromkeys(r.cell.setting for r in entries))
    fig, axes = plt.subplots(len(settings), 1, figsize=(9, 2.6 * len(settings)), squeeze=False)
    colours = {"ekf": "tab:blue", "ukf": "tab:orange", "iekf": "tab:green"}
    for ax, setting in zip(axes[:, 0], settings, strict=True):
        group = [r for r in entries if r.cell.setting == setting]
        for i, r in enumerate(group):
            e = r.effect.paper
            ax.errorbar([i], [e.mean], yerr=[[e.mean - e.low], [e.high - e.mean]], fmt="o", capsize=3,
                        color=colours.get(r.cell.kind, "k"))
        ax.axhline(0.0, color="k", lw=0.8)
        ax.axhspan(-EQUIVALENCE_MARGIN_PCT, EQUIVALENCE_MARGIN_PCT, color="0.9", zorder=0)
        ax.set_xticks(range(len(group)), [f"{r.cell.kind}\n{r.cell.law}\n{r.cell.awareness}" for r in group],
                      fontsize=7)
        ax.set_ylabel("EA effect [%]")
        ax.set_title(f"{setting_title(group[0].cell)}: 100 (b̄ − ē) / b̄ on trk RMSE, 95 % paired bootstrap "
                     f"(grey: ±{EQUIVALENCE_MARGIN_PCT:g} % equivalence margin)", fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


SIGMA_TO_ZERO = [
    "What each awareness does as the uncertainty vanishes (Σ → c Σ, c → 0, correlation structure fixed): "
    "**additive** Δ(η) = (I − Σ̄) ẋ̂ depends on the correlation matrix Σ̄ only, which c does not change, so the "
    "term does *not* vanish with the uncertainty (the INDI study's truth-fed cells, where EA doubles the error, "
    "show it); **parametric** scales the translational gains by s(η) = max(s_min, 1 / (1 + η / η_ref)) with "
    "η = sqrt(tr Σ_vv / 3), which tends to 1 (the nominal law) as c → 0. Both are tested "
    "(ea_controller/test/test_awareness_kinds.py).",
]


def flown_settings(entries: Sequence[CellResult], rows: Sequence[RunRow], invocation: Mapping[str, str]
                   ) -> Settings:
    """'What was flown', from the rows and the invocation that flew them."""
    return {"preset": PRESET, "cells": len(entries), "seeds": len({r["seed"] for r in rows}), "flights": len(rows),
            "filters": ", ".join(k for k in KINDS if any(e.cell.kind == k for e in entries)),
            "simulated time [s]": f"{sum(float(r['planned_duration_s']) for r in rows):.0f}",
            "backend": "core (the ROS-free loop; a sample re-flown through the node graph, below)",
            **flight_provenance(rows, invocation)}


def write_page(command: str, page: Path, entries: Sequence[CellResult], settings: Mapping[str, str | int],
               checks: Sequence[GraphCheck], figure: Path) -> Path:
    """The page at ``page``."""
    lines = ["# Paradigms: any filter, two control laws, two kinds of awareness", "", stamp(command), "",
             "## What was flown", ""]
    lines += [f"* {k}: {v}" for k, v in settings.items()]
    lines += ["", "Filters (`estimator.kind`): ekf = the error-state EKF (the command-driven process model); ukf = "
              "the scaled unscented filter on the same error coordinates and models; iekf = the right-invariant EKF "
              "on SE₂(3) with the IMU as its input (its body rates are the gyro's, so Σ's velocity–rate block is "
              "near zero). Laws (`controller.law`): indi = the paper's INDI; geometric = Lee, Leok & McClamroch "
              "2010 on SE(3). Awareness (`controller.awareness`, turned on by mode ea): additive = Δ(η) added to "
              "INDI's increment (eq:EA_act) or to the geometric law's force and moment feed-forward; parametric = "
              "K(η), the translational gains backed off by the uncertainty.", "", *SIGMA_TO_ZERO, "",
              "Statistics: each EA flight is paired with the baseline flight of the same filter, law, period and "
              "seed. EA's effect on the tracking RMSE is given in the paper's form, 100 (b̄ − ē) / b̄ with a "
              f"paired BCa bootstrap 95 % interval ({RESAMPLES} resamples), and as the mean of per-seed changes "
              "100 (b − e) / b with a Student-t interval; positive = EA has the lower error. The p-values (paired "
              "t-test of b − e) are Holm-corrected across the cells of each table; 'no difference' only when the "
              f"90 % bootstrap interval lies inside ±{EQUIVALENCE_MARGIN_PCT:g} % (TOST), otherwise a "
              "non-significant cell is 'inconclusive'.", "", STOPPED_NOTE, ""]
    lines += ["## Graph check", ""]
    if checks:
        lines += [f"* `{c['name']}`: {c['fields_compared']} score fields compared, "
                  + ("identical" if not c["differing"] else f"DIFFERENT in {', '.join(c['differing'])}")
                  for c in checks]
    else:
        lines.append("* none in this invocation")
    lines += ["", "## EA's effect per cell", ""]
    for setting in dict.fromkeys(r.cell.setting for r in entries):
        lines += [*setting_table([r for r in entries if r.cell.setting == setting]), ""]
    lines += [f"![EA's effect per cell]({figure.relative_to(page.parent)})", "",
              "## What each filter gives EA to work with (baseline flights, INDI)", ""]
    lines += filter_lines(entries)
    lines += ["", "## Is EA's effect the same across filters? (the filtering-agnostic claim)", ""]
    lines += agnostic_lines(entries)
    lines += ["", "## Where EA helps and where it hurts (generated)", ""]
    lines += findings(entries)
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text("\n".join(lines) + "\n")
    return page


def write_outputs(options: PageOptions, command: str, rows: Sequence[RunRow], checks: Sequence[GraphCheck],
                  invocation: Mapping[str, str]) -> Path:
    """cells.csv and summary.json under ``options.out``, the figure and the page."""
    entries = results(rows, options.cells)
    columns = [e.columns() for e in entries]
    write_csv(columns, options.out / "cells.csv")
    figure = effect_figure(entries, options.page.parent / FIGURE)
    settings = flown_settings(entries, rows, invocation)
    (options.out / "summary.json").write_text(json.dumps({"settings": settings, "cells": columns,
                                                         "graph_check": list(checks)}, indent=1, default=float))
    return write_page(command, options.page, entries, settings, checks, figure)


def rebuild_page(options: PageOptions, command: str, say: Printer = print, runs_csv: Path | None = None) -> int:
    """The page, figure, cells.csv and summary.json again from ``runs_csv`` (default ``<out>/runs.csv``; the graph
    check from the summary.json beside it), flying nothing; exit code (2: no CSV)."""
    source = runs_csv or options.out / "runs.csv"
    loaded = load_rebuild_source("paradigms study", source, None, options.page, say)
    if loaded is None:
        return 2
    options.out.mkdir(parents=True, exist_ok=True)
    summary = source.parent / "summary.json"
    checks: list[GraphCheck] = json.loads(summary.read_text()).get("graph_check", []) if summary.is_file() else []
    write_outputs(options, command, loaded.rows, checks, loaded.invocation)
    say(f"rebuilt {options.page} and {options.out / 'cells.csv'} from {loaded.csv} ({len(loaded.rows)} runs)")
    return 0
