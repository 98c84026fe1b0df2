"""docs/results.md: the paper's Table t:err_1 beside ours, consistency, figures, plain statements.

Everything on the page is computed from the sweep's rows; the header names the command and the
git revision. Nothing is hand-edited.

Inputs (what the sweep hands over, :mod:`ea_analysis.sweep_page`):

* ``aggregates``: the :class:`ea_analysis.sweep_tables.AggregateRow` of each (preset, period): speeds
  flown, each mode's mean ± std of every metric of :data:`METRICS` with its count of flights that stopped
  early (in the means), and the paired EA-vs-baseline improvement with the effect the seeds can detect;
* ``rows``: the per-flight :class:`ea_analysis.run_rows.RunRow` (for the NEES figure and the graph check);
* ``nees``: the :class:`ea_analysis.sweep_tables.NeesRow` of each (preset, reference, value, mode);
* :class:`SweepFigures`: the figures, and for the awareness maneuver the
  :class:`ea_analysis.sweep_tables.AwarenessRow` of each (preset, v_y, mode); its figures are drawn from
  the flights' records, {(preset, v_y, mode): FlightRecord} (``ea_flight.record``, e.g. from
  ``ea_analysis.recording.load_recording``); :func:`det_drop` of a record is the score's
  ``one_minus_det_sigma_max``.

No flight that diverged or stopped early is hidden in an average: every table counts them per cell
(``k of n``) under :data:`ea_analysis.statistics.STOPPED_NOTE`, which says the means include them.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from itertools import pairwise
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
from ea_bag.provenance import stamp
from ea_controller.diagnostics import D_DET_CORRELATION
from ea_flight.record import FlightRecord
from ea_model.reference_state import SETPOINT_VELOCITY
from ea_model.rotations import euler_zyx_from_quat_many, quat_to_rotmat_many
from ea_model.state import QUAT, VEL
from scipy import stats

from ea_analysis.consistency import ConsistencySummary
from ea_analysis.effect_text import effects_note, p_text, paper_form_text, pct, per_seed_text
from ea_analysis.effects import Verdict
from ea_analysis.metrics import one_minus_det
from ea_analysis.plotting import MODE_COLOURS
from ea_analysis.run_rows import Metric, RunRow, nan_if_missing
from ea_analysis.statistics import (
    STOPPED_NOTE,
    ModeSummary,
    mean_std_text,
    minimum_detectable_effect,
    stopped_text,
    three_digits,
)
from ea_analysis.sweep_tables import TABLE_METRICS, AggregateRow, AwarenessRow, GraphCheck, NeesRow

PAPER_TABLE = "table_tracking_rmse.csv"
"""The paper's Table t:err_1, shipped as package data of ea_model (``ea_model/data``)."""
METRICS: tuple[Metric, ...] = TABLE_METRICS
"""The score columns the page tabulates (keys of the sweep's rows and aggregates): Table t:err_1's four."""
COLUMN_TITLES: dict[Metric, tuple[str, float]] = {
    "est_pos_rmse_m": ("est. pos [mm]", 1000.0),
    "est_yaw_rmse_deg": ("est. yaw [°]", 1.0),
    "trk_pos_rmse_m": ("trk. pos [m]", 1.0),
    "trk_yaw_rmse_deg": ("trk. yaw [°]", 1.0),
    "trk_horizontal_rmse_m": ("trk. horizontal [m]", 1.0),
    "trk_vertical_rmse_m": ("trk. vertical [m]", 1.0),
    "perceived_trk_pos_rmse_m": ("perceived trk. pos [m]", 1.0),
}
PAPER_COLUMNS: dict[Metric, str] = {"est_pos_rmse_m": "est_pos_rmse_mm", "est_yaw_rmse_deg": "est_yaw_rmse_deg",
                 "trk_pos_rmse_m": "trk_pos_rmse_m", "trk_yaw_rmse_deg": "trk_yaw_rmse_deg",
                 "perceived_trk_pos_rmse_m": "trk_pos_rmse_m"}


def paper_table() -> dict[tuple[float, str], dict[str, float]]:
    """{(period, controller): row} of the paper's Table t:err_1 (copied CSV)."""
    text = resources.files("ea_model").joinpath("data", PAPER_TABLE).read_text()
    rows = [line for line in text.splitlines() if not line.startswith("#")]
    out = {}
    for row in csv.DictReader(rows):
        out[(float(row["period_s"]), row["controller"])] = {k: float(v) for k, v in row.items() if k != "controller"}
    return out


def det_drop(record: FlightRecord) -> float:
    """1 − min det Σ̄ over a flight (NaN entries, e.g. before a valid Σ, ignored): the awareness dip."""
    return float(1.0 - np.nanmin(record.diagnostics[:, D_DET_CORRELATION]))


@dataclass(frozen=True)
class SweepFigures:
    """The figures of a results page (paths under the page's directory) and the awareness maneuver's rows.

    ``rmse``: RMSE against speed; ``nees``: every run's NEES (None: not drawn); ``awareness``: the awareness
    figures, one per preset; ``awareness_note``: a line under them (why they were kept rather than drawn);
    ``awareness_rows``: the outcome of the lateral steps (none when the sweep flew none).
    """

    rmse: Path
    nees: Path | None = None
    awareness: Sequence[Path] = ()
    awareness_note: str = ""
    awareness_rows: Sequence[AwarenessRow] = field(default_factory=list)


def _stops(summary: ModeSummary) -> str:
    """'k of n': how many of one mode's flights in an aggregate row stopped early."""
    return stopped_text(summary.stopped, summary.runs)


def _both_stops(entry: AggregateRow) -> str:
    """'k of n / k of n': baseline's and EA's stopped flights in an aggregate row."""
    return f"{_stops(entry.modes['baseline'])} / {_stops(entry.modes['ea'])}"


def rmse_vs_speed_figure(aggregates: Sequence[AggregateRow], path: Path) -> Path:
    """Four RMSE columns vs mean speed flown, both modes with 95 % CI bars, one line style per preset."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), dpi=100)
    styles = {"paper_text": "-", "paper_code": "--"}
    for ax, metric in zip(axes.flat, METRICS, strict=True):
        title, scale = COLUMN_TITLES[metric]
        for preset in sorted({a.preset for a in aggregates}):
            group = sorted((a for a in aggregates if a.preset == preset), key=lambda a: a.mean_speed_mps)
            speed = [a.mean_speed_mps for a in group]
            for mode in ("baseline", "ea"):
                mean = np.array([a.modes[mode].mean(metric) for a in group]) * scale
                std = np.array([a.modes[mode].std(metric) for a in group]) * scale
                n = np.array([a.modes[mode].runs for a in group])
                half = np.where(n > 1, stats.t.ppf(0.975, np.maximum(n - 1, 1)) * std / np.sqrt(n), 0.0)
                ax.errorbar(speed, mean, yerr=np.nan_to_num(half), color=MODE_COLOURS[mode],
                            linestyle=styles.get(preset, ":"), marker="o", markersize=3, capsize=3,
                            label=f"{preset} {mode}")
        ax.set_xlabel("mean speed flown [m/s]")
        ax.set_ylabel(title)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def nees_per_run_figure(rows: Sequence[RunRow], path: Path) -> Path:
    """Every run's averaged pose and twist NEES (6 dof each), grouped by preset, reference and mode.

    The dashed lines are the per-step 95 % χ² band; a consistent filter's run averages sit near 6.
    """
    runs = sorted((r for r in rows if "nees_pose_nees_mean" in r),
                  key=lambda r: (r["preset"], r["reference"], -float(r["value"]), r["mode"], r["seed"]))
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), dpi=100, sharex=True)
    low, high = ConsistencySummary.band()
    pose = [nan_if_missing(r.get("nees_pose_nees_mean")) for r in runs]
    twist = [nan_if_missing(r.get("nees_twist_nees_mean")) for r in runs]
    for ax, values, title in ((axes[0], pose, "pose NEES"), (axes[1], twist, "twist NEES")):
        for i, (row, value) in enumerate(zip(runs, values, strict=True)):
            ax.plot(i, value, "o", markersize=3, color=MODE_COLOURS[row["mode"]])
        for level in (low, 6.0, high):
            ax.axhline(level, color="0.4", linestyle="--" if level != 6.0 else "-", linewidth=0.8)
        ax.set_yscale("log")
        ax.set_ylabel(f"run-averaged {title}")
        ax.grid(alpha=0.3, which="both")
    keys = [(r["preset"], r["reference"], float(r["value"])) for r in runs]
    starts = [i for i, key in enumerate(keys) if i == 0 or key != keys[i - 1]]
    ends = [*starts[1:], len(runs)]
    short = {"lemniscate": "T", "lateral_step": "v_y"}
    for ax in axes:
        for start in starts[1:]:
            ax.axvline(start - 0.5, color="0.8", linewidth=0.6)
        ax.yaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.yaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    axes[1].set_xticks([0.5 * (a + b - 1) for a, b in zip(starts, ends, strict=True)],
                       [f"{keys[a][0]} {short.get(keys[a][1], keys[a][1])} {keys[a][2]:g}" for a in starts],
                       fontsize=6, rotation=60, ha="right")
    axes[0].set_title("estimator consistency per run (baseline brown, EA green; expected 6, per-step 95 % band dashed)",
                      fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def awareness_statements(rows: Sequence[AwarenessRow]) -> list[str]:
    """Plain findings of the lateral-step flights, derived from the outcome rows."""
    lines = []
    for preset in sorted({r["preset"] for r in rows}):
        group = sorted((r for r in rows if r["preset"] == preset), key=lambda r: (r["value"], r["mode"]))
        for row in group:
            outcome = (f"{stopped_text(row['stopped'], row['runs'])} flights stopped (first: {row['stop_reason']})"
                       if row["stopped"] else f"all {row['runs']} flights completed")
            feasible = row["peak_demand_mps2"] <= row["available_mps2"]
            lines.append(
                f"* {preset}, v_y = {row['value']:g} m/s, {row['mode']}: the step asks up to "
                f"{row['peak_demand_mps2']:.1f} m/s² sideways, the vehicle can hold {row['available_mps2']:.1f} "
                f"m/s² at constant altitude ({'feasible' if feasible else 'infeasible: the flight saturates'}); "
                f"min det Σ̄ = {1.0 - row['det_drop']:.3f}; {outcome}.")
        completed = [r for r in group if not r["stopped"]]
        for mode in ("baseline", "ea"):
            drops = [(r["value"], r["det_drop"]) for r in completed if r["mode"] == mode]
            if len(drops) > 1:
                ordered = all(a[1] <= b[1] for a, b in pairwise(drops))
                lines.append(f"* {preset}, {mode}: the det Σ̄ dip {'grows' if ordered else 'does not grow'} "
                             "monotonically with the commanded velocity (the paper: it spikes in proportion to v_y).")
    return lines


def awareness_figures(records: Mapping[tuple[str, float, str], FlightRecord], out_dir: Path) -> list[Path]:
    """Per preset: lateral velocity and roll (fig:EA_aware_1) and 1 − det Σ̄ (fig:EA_2) over time.

    1 − det Σ̄ is 0 when Σ̄ = I (no correlation) and grows with the correlations; log scale, since
    the dip spans orders of magnitude between presets and velocities.

    ``records``: {(preset, commanded v_y, mode): FlightRecord}. The commanded v_y is the setpoint's
    world velocity; the flown one is R(q) v^B of the true state.
    """
    paths = []
    colours = {2.0: "#1f77b4", 5.0: "#2ca02c", 8.0: "#d62728"}
    for preset in sorted({k[0] for k in records}):
        fig, axes = plt.subplots(3, 1, figsize=(10, 7.5), dpi=100, sharex=True)
        for (p, velocity, mode), record in sorted(records.items()):
            if p != preset:
                continue
            style = "--" if mode == "baseline" else "-"
            colour = colours.get(velocity, "0.3")
            quaternions = np.ascontiguousarray(record.x_true[:, QUAT])
            vy = np.einsum("nij,nj->ni", quat_to_rotmat_many(quaternions), record.x_true[:, VEL])[:, 1]
            roll = np.degrees(euler_zyx_from_quat_many(quaternions)[:, 0])
            axes[0].plot(record.time, vy, color=colour, linestyle=style, linewidth=1, label=f"{velocity:g} m/s {mode}")
            if mode == "baseline" or (p, velocity, "baseline") not in records:  # the command, once per velocity
                commanded = record.setpoint[:, SETPOINT_VELOCITY][:, 1]
                axes[0].plot(record.time, commanded, color=colour, linestyle=":", linewidth=0.8)
            axes[1].plot(record.time, roll, color=colour, linestyle=style, linewidth=1)
            axes[2].semilogy(record.time, one_minus_det(record.diagnostics[:, D_DET_CORRELATION]), color=colour,
                             linestyle=style, linewidth=1)
        for ax in axes:
            ax.axvspan(2.0, 4.0, color="#d62728", alpha=0.08, linewidth=0)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("v_y^I [m/s]")
        axes[1].set_ylabel("roll φ [°]")
        axes[2].set_ylabel("1 − det Σ̄")
        axes[2].set_xlabel("t [s]")
        axes[0].legend(fontsize=7, ncol=3)
        fig.suptitle(f"awareness maneuver ({preset}): baseline dashed, EA solid, reference dotted")
        fig.tight_layout()
        path = out_dir / f"awareness_{preset}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def paper_improvement(period_s: float, metric: Metric) -> float | None:
    """The paper's own EA improvement of Table t:err_1 at ``period_s`` in percent, 100 (b − e) / b of its two
    single-run figures (its yellow row); None for a period or column it does not have."""
    paper = paper_table()
    if (period_s, "baseline") not in paper or (period_s, "ea") not in paper or metric not in PAPER_COLUMNS:
        return None
    b, e = paper[(period_s, "baseline")][PAPER_COLUMNS[metric]], paper[(period_s, "ea")][PAPER_COLUMNS[metric]]
    return 100.0 * (b - e) / b


def statements(aggregates: Sequence[AggregateRow]) -> list[str]:
    """Plain findings derived from the numbers: the verdict of each cell after the Holm correction across its
    preset's table and the equivalence test, EA's effect in the paper's form beside the mean of per-seed changes,
    and whether the paper's own improvement lies inside our paper's-form interval."""
    lines = []
    for entry in aggregates:
        metric: Metric
        for metric in ("trk_pos_rmse_m", "est_pos_rmse_m"):
            effect = entry.effect(metric)
            if effect is None or not math.isfinite(effect.paper.mean):
                continue
            reported = paper_improvement(entry.period_s, metric)
            claim = ""
            if reported is not None:
                inside = effect.paper.low <= reported <= effect.paper.high
                claim = (f"; the paper reports {reported:+.1f} %, "
                         + ("inside our interval: consistent" if inside else "outside our interval: not reproduced"))
            baseline, ea = entry.modes["baseline"], entry.modes["ea"]
            stops = (f"; {_stops(baseline)} baseline and {_stops(ea)} EA flights stopped early "
                     "(in the means)" if baseline.stopped or ea.stopped else "")
            lines.append(f"* {entry.preset}, T = {entry.period_s:g} s ({entry.mean_speed_mps:.2f} m/s mean), "
                         f"{COLUMN_TITLES[metric][0]}: **{effect.verdict}** (Holm p {p_text(effect.p_holm)}) — "
                         f"EA effect, paper's form {paper_form_text(effect)}; mean of per-seed changes "
                         f"{per_seed_text(effect)} ({entry.paired_n} paired seeds){claim}{stops}.")
    return lines


def verdict_counts(aggregates: Sequence[AggregateRow], metric: Metric = "trk_pos_rmse_m") -> str:
    """'EA better in a, worse in b, no difference (±2 %) in c, inconclusive in d of n cells' of one metric, after
    the Holm correction and the equivalence test."""
    verdicts = [e.verdict for a in aggregates if (e := a.effect(metric)) is not None]
    return ", ".join(f"{verdict} in {verdicts.count(verdict)}" for verdict in Verdict) + f" of {len(verdicts)} cells"


VERDICT_METRICS: tuple[tuple[Metric, str, float, str], ...] = (
    ("est_pos_rmse_m", "est_pos_rmse_mm", 1000.0, "est. pos [mm]"),
    ("trk_pos_rmse_m", "trk_pos_rmse_m", 1.0, "trk. pos, true [m]"),
    ("perceived_trk_pos_rmse_m", "trk_pos_rmse_m", 1.0, "trk. pos, x̂ − x_ref (the code's metric) [m]"),
)


def verdict_lines(aggregates: Sequence[AggregateRow], preset: str) -> list[str]:
    """Generated verdict for one preset: per period and metric, is the paper's figure inside our 95 % interval;
    then which of the table's claims (magnitudes, trend with period, EA improvement) the numbers reproduce."""
    paper = paper_table()
    entries = sorted((a for a in aggregates if a.preset == preset and a.label == ""), key=lambda a: -a.period_s)
    entries = [a for a in entries if (a.period_s, "baseline") in paper]
    if not entries:
        return []
    lines = [STOPPED_NOTE, "",
             "| T [s] | column | mode | ours: mean [95 % CI] | stopped | paper | paper inside our CI? |",
             "|---|---|---|---|---|---|---|"]
    inside_count = {m: 0 for m, *_ in VERDICT_METRICS}
    total = 0
    for entry in entries:
        for metric, column, scale, title in VERDICT_METRICS:
            for mode in ("baseline", "ea"):
                interval = entry.modes[mode].mean_interval(metric)
                mean, low, high = interval.mean, interval.low, interval.high
                reported = paper[(entry.period_s, mode)][column] / (scale if column.endswith("_mm") else 1.0)
                inside = low <= reported <= high
                inside_count[metric] += inside
                total += metric == "trk_pos_rmse_m"
                lines.append(f"| {entry.period_s:g} | {title} | {mode} | {three_digits(mean, scale)} "
                             f"[{three_digits(low, scale)}, {three_digits(high, scale)}] | "
                             f"{_stops(entry.modes[mode])} | {three_digits(reported, scale)} | "
                             f"{'yes' if inside else 'no'} |")
    lines.append("")
    periods = [e.period_s for e in entries]
    summary = []
    for metric, column, scale, title in VERDICT_METRICS:
        ours = [e.modes["baseline"].mean(metric) for e in entries]
        theirs = [paper[(e.period_s, "baseline")][column] for e in entries]
        ours_up = all(b >= a for a, b in pairwise(ours))
        theirs_up = all(b >= a for a, b in pairwise(theirs))
        ours_trend = ("grows" if ours_up else "falls" if all(b <= a for a, b in pairwise(ours)) else "is not monotonic")
        theirs_trend = "grows" if theirs_up else "falls" if all(b <= a for a, b in pairwise(theirs)) else "varies"
        ratio = [o * (scale if column.endswith("_mm") else 1.0) / t for o, t in zip(ours, theirs, strict=True)
                 if t and math.isfinite(o)]
        count = inside_count[metric]
        magnitude = (f"ours is {min(ratio):.3g}–{max(ratio):.3g} × the paper's (baseline)" if ratio
                     else "no cell has a finite figure of ours to compare")
        summary.append(
            f"* **{title}**: the paper's figure lies inside our 95 % interval in {count} of {2 * len(entries)} "
            f"cells; {magnitude}. From T = {periods[0]:g} s "
            f"to {periods[-1]:g} s (faster) the paper's baseline {theirs_trend} and ours {ours_trend}: the trend "
            + ("is reproduced." if ours_trend == theirs_trend else "is not reproduced."))
    for metric, _column, _scale, title in VERDICT_METRICS[1:2] + VERDICT_METRICS[0:1]:
        cells = []
        for entry in entries:
            effect = entry.effect(metric)
            low, high = (math.nan, math.nan) if effect is None else (effect.paper.low, effect.paper.high)
            paper_effect = paper_improvement(entry.period_s, metric)
            cells.append(paper_effect is not None and low <= paper_effect <= high)
        summary.append(f"* **EA improvement, {title}**: the paper's improvement lies inside our paired 95 % "
                       f"interval of EA's effect in the paper's form (bootstrap) in {sum(cells)} of {len(cells)} "
                       "periods.")
    return lines + summary


def graph_check_lines(checks: Sequence[GraphCheck], rows: Sequence[RunRow] = ()) -> list[str]:
    """The graph check: flights re-flown through the node graph, and whether every score field was identical
    (``rows``: the sweep's score rows, for whether each core flight stopped early; the graph flight's own
    ``stopped`` is one of the fields compared)."""
    if not checks:
        return []
    by_name = {r["name"]: r for r in rows}
    lines = ["## Graph check", "",
             "The sweep flies the ROS-free loop (bit-identical to the node graph, tested). These flights were flown "
             "again through the real node graph (five processes, lockstep, recorded to an MCAP bag) and scored from "
             "the bag; every score field except those only one kind of recording has (path, message counts, "
             "parameter events, real-time lateness) was compared:", "", STOPPED_NOTE, "",
             "| flight | stopped | fields compared | result |", "|---|---|---|---|"]
    for check in checks:
        result = "identical" if not check["differing"] else "differs in " + ", ".join(check["differing"])
        core = by_name.get(check["name"])
        stopped = "—" if core is None else stopped_text(int(bool(core.get("stopped"))), 1)
        lines.append(f"| {check['name']} | {stopped} | {check['fields_compared']} | {result} |")
    return [*lines, ""]


def write_page(command: str, out: Path, aggregates: Sequence[AggregateRow], nees: Sequence[NeesRow],
               settings: Mapping[str, str | int], figures: SweepFigures, *,
               title: str = "Time-domain results: baseline INDI vs EA-INDI",
               checks: Sequence[GraphCheck] = (), rows: Sequence[RunRow] = (),
               runs_csv: str = "results/runs.csv") -> Path:
    """Render the results page at ``out``.

    ``settings``: the 'What was flown' lines; ``figures``: see :class:`SweepFigures` (figure paths must lie
    under ``out.parent``). ``checks``: the sweep's graph check. ``runs_csv``: where the page says the per-run
    numbers are.
    """
    paper = paper_table()
    lines = [f"# {title}", "", stamp(command), "", "## What was flown", ""]
    lines += [f"* {k}: {v}" for k, v in settings.items()]
    lines += ["", "Each flight is scored from its recording (est = truth vs estimate, trk = truth vs reference, "
              "perceived = estimate vs reference; horizontal = world x–y, vertical = z). EA and baseline flights with "
              "the same seed share every random stream, so improvements are seed-paired (positive = EA better): EA's "
              "effect in the paper's form 100 (b̄ − ē) / b̄ with a paired bootstrap 95 % interval beside the mean of "
              "per-seed changes 100 (b − e) / b with a Student-t 95 % interval; p-values Holm-corrected across each "
              "table's cells; 'no difference' only after an equivalence test (TOST at ±2 %).", ""]
    lines += graph_check_lines(checks, rows)
    pairs = sorted({a.paired_n for a in aggregates if a.paired_n})
    if pairs:
        n = pairs[0]
        lines += [f"Statistical power: with {n} paired seeds a two-sided paired t-test at α = 0.05 detects, with "
                  f"80 % power, a true mean improvement of {minimum_detectable_effect(n):.2f} standard deviations "
                  "of the per-seed improvements (Cohen's d; 10 seeds: "
                  f"{minimum_detectable_effect(10):.2f}, 30 seeds: {minimum_detectable_effect(30):.2f}). The "
                  "column 'detectable' converts this to percent with the spread observed in each row: a smaller "
                  "true effect would usually be missed, so 'no significant difference' there means 'smaller "
                  "than that, or absent', not 'absent'.", ""]
    for preset in sorted({a.preset for a in aggregates}):
        entries = [a for a in aggregates if a.preset == preset]
        cells = sum(1 for a in entries for m in METRICS if a.effect(m) is not None)
        lines += [f"## Table t:err_1, preset `{preset}`", "", effects_note(cells), "", STOPPED_NOTE, "",
                  "| T [s] | mean / max speed flown [m/s] | column | baseline (mean ± std) | EA (mean ± std) | "
                  "stopped (baseline / EA) | EA effect, paper's form [95 % CI] | mean of per-seed changes [95 % CI] | "
                  "p (Holm) | verdict | detectable (80 % power) | paper baseline | paper EA | paper's effect | "
                  "paper label [m/s] |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for entry in entries:
            for metric in METRICS:
                title, scale = COLUMN_TITLES[metric]
                pb = paper.get((entry.period_s, "baseline"), {})
                pe = paper.get((entry.period_s, "ea"), {})
                improvement, effect = entry.improvement(metric), entry.effect(metric)
                detectable = math.nan if improvement is None else improvement.detectable_pct
                power = f"±{detectable:.2g} %" if math.isfinite(detectable) else "—"
                reported = paper_improvement(entry.period_s, metric)
                lines.append(
                    f"| {entry.period_s:g} | {entry.mean_speed_mps:.2f} / {entry.max_speed_mps:.2f} | "
                    f"{title} | "
                    f"{mean_std_text(entry.modes['baseline'], metric, scale)} | "
                    f"{mean_std_text(entry.modes['ea'], metric, scale)} | "
                    f"{_both_stops(entry)} | {paper_form_text(effect)} | {per_seed_text(effect)} | "
                    f"{p_text(math.nan if effect is None else effect.p_holm)} | "
                    f"{'—' if effect is None else effect.verdict} | {power} | "
                    f"{three_digits(pb.get(PAPER_COLUMNS[metric]))} | {three_digits(pe.get(PAPER_COLUMNS[metric]))} | "
                    f"{'—' if reported is None else pct(reported) + ' %'} | "
                    f"{three_digits(pb.get('velocity_mps'))} |")
            lines.append(
                f"| {entry.period_s:g} | | saturated steps | "
                f"{three_digits(entry.modes['baseline'].mean('saturation_fraction'), 100)} % | "
                f"{three_digits(entry.modes['ea'].mean('saturation_fraction'), 100)} % | "
                f"{_both_stops(entry)} | | | | | | | | | |")
        lines += ["", f"Verdicts, trk. pos [m]: {verdict_counts(entries)}.", ""]
    lines += ["Paper numbers: Table t:err_1 (`ea_model/data/table_tracking_rmse.csv`). The paper's velocity labels "
              "do not follow from its geometry and periods (see README); the speeds above are those flown.", "",
              f"![RMSE vs speed]({figures.rmse.relative_to(out.parent)})", "",
              "## Estimator consistency (marginal NEES per run, expected 6; per-step 95 % band [1.24, 14.45])", "",
              STOPPED_NOTE, "",
              "| preset | reference | T or v_y | mode | runs | stopped | pose NEES | twist NEES | pose steps in band | "
              "twist steps in band |", "|---|---|---|---|---|---|---|---|---|---|"]
    for row in nees:
        lines.append(f"| {row['preset']} | {row['reference']} | {row['value']:g} | {row['mode']} | {row['runs']} | "
                     f"{stopped_text(row['stopped'], row['runs'])} | "
                     f"{row['pose_nees']:.2f} | {row['twist_nees']:.2f} | {100 * row['pose_in_band']:.0f} % | "
                     f"{100 * row['twist_in_band']:.0f} % |")
    if figures.nees:
        lines += ["", f"Every run's averages (one dot per run; `{runs_csv}` holds the numbers):", "",
                  f"![NEES per run]({figures.nees.relative_to(out.parent)})"]
    split = [a for a in aggregates if "trk_horizontal_rmse_m" in a.modes["baseline"].metrics]
    if split:
        lines += ["", "## Tracking error split (true, world frame) and the perceived error", "", STOPPED_NOTE, "",
                  "| preset | T [s] | mode | stopped | horizontal [m] | vertical [m] | perceived x̂ − x_ref [m] |",
                  "|---|---|---|---|---|---|---|"]
        for entry in split:
            for mode in ("baseline", "ea"):
                summary = entry.modes[mode]
                lines.append(f"| {entry.preset} | {entry.period_s:g} | {mode} | {_stops(summary)} | "
                             f"{mean_std_text(summary, 'trk_horizontal_rmse_m')} | "
                             f"{mean_std_text(summary, 'trk_vertical_rmse_m')} | "
                             f"{mean_std_text(summary, 'perceived_trk_pos_rmse_m')} |")
    lines += ["", "## What reproduces and what does not (generated from the numbers above)", "",
              "Each verdict is that of the cell's table (Holm across the table's cells, TOST at ±2 % before 'no "
              "difference'); the paper's improvement is compared with our interval of EA's effect in the paper's "
              "form.", ""]
    lines += statements(aggregates)
    for preset in sorted({a.preset for a in aggregates}):
        verdict = verdict_lines(aggregates, preset)
        if verdict:
            lines += ["", f"### Verdict against Table t:err_1, preset `{preset}`", "", *verdict]
    lines += ["", "Known differences from the paper's setting: the public code measures the whole state almost "
              "noise-free (preset `paper_code`) while the text states 10 Hz fixes with σ ≈ 1.5 m (preset "
              "`paper_text`); the public code's LQR yaw loop is unstable at 1 kHz with the 5 ms actuator lag "
              "and limit-cycles in saturation (see the saturated-steps rows).", ""]
    if figures.awareness or figures.awareness_rows:
        lines += ["## Awareness maneuver (fig:EA_aware_1, fig:EA_2)", "",
                  "Hover, lateral velocity step v_ref,y ∈ {2, 5, 8} m/s for 2 s from t = 2 s (edges smoothed "
                  "over `reference.step_rise_s`), then hover.", ""]
        lines += [f"![awareness]({p.relative_to(out.parent)})" for p in figures.awareness]
        if figures.awareness_note:
            lines += ["", figures.awareness_note]
        lines += ["", STOPPED_NOTE, "",
                  "| preset | v_y [m/s] | mode | stopped | flown [s] | peak demanded / holdable lateral accel. "
                  "[m/s²] | max det Σ̄ drop (1 − min det Σ̄) | first stop |",
                  "|---|---|---|---|---|---|---|---|"]
        outcomes = sorted(figures.awareness_rows, key=lambda r: (r["preset"], r["value"], r["mode"]))
        for outcome in outcomes:
            lines.append(f"| {outcome['preset']} | {outcome['value']:g} | {outcome['mode']} | "
                         f"{stopped_text(outcome['stopped'], outcome['runs'])} | {outcome['duration_s']:.2f} | "
                         f"{outcome['peak_demand_mps2']:.1f} / {outcome['available_mps2']:.1f} | "
                         f"{outcome['det_drop']:.3f} | {outcome['stop_reason'] or '—'} |")
        lines += ["", "What this shows (generated from the rows above):", ""]
        lines += awareness_statements(outcomes)
        lines.append("")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return out
