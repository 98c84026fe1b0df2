"""A sweep's tables, from its per-flight rows: Table t:err_1 per (preset, period), NEES per cell, awareness outcomes.

:func:`aggregate` turns the lemniscate rows of a sweep into one :class:`AggregateRow` per (label, preset,
period): mean ± std per mode (the flights that stopped early included, and counted), the seed-paired
relative improvement of EA over baseline with its Student-t interval and the smallest effect the seeds
detect with 80 % power, and, for the columns of Table t:err_1 (:data:`TABLE_METRICS`), EA's effect in the
paper's form 100 (b̄ − ē) / b̄ with its paired bootstrap interval, the equivalence test and the p-value
Holm-corrected across the cells of the preset's table (:mod:`ea_analysis.effects`).
:func:`nees_table` gives the estimator's consistency per (preset, reference, value,
mode), :func:`awareness_table` the outcome of the lateral steps per (preset, v_y, mode), with what each step
asks of the vehicle against what it can hold (:func:`maneuver_demand`). :class:`GraphCheck` is one flight
of the sweep's graph check (re-flown through the node graph by ``ea_experiments.sweep_runner``).

Each table row writes itself as the flat columns of its CSV (``aggregate.csv``, ``nees.csv``,
``awareness.csv``), in the column order those committed CSVs have. ROS-free, flies nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TypedDict

import numpy as np
from ea_controller.virtual_input import limit_thrust_vector
from ea_flight.flight_config import FlightConfig, flight_config
from ea_reference.reference import make_reference

from ea_analysis.effects import PairedEffectEstimate, paired_effect, with_holm
from ea_analysis.run_rows import (
    Metric,
    Overrides,
    RunRow,
    metric_value,
    nan_if_missing,
    row_flight_parameters,
    row_overrides,
)
from ea_analysis.statistics import (
    ModeSummary,
    mean_interval,
    minimum_detectable_effect,
    mode_summary,
    relative_improvement_interval,
    relative_improvements,
    stopped_count,
)

METRICS: tuple[Metric, ...] = ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_horizontal_rmse_m",
                               "trk_vertical_rmse_m", "trk_yaw_rmse_deg", "perceived_trk_pos_rmse_m")
"""The scores a sweep's aggregate rows average and compare (plus the saturated fraction, averaged only)."""
TABLE_METRICS: tuple[Metric, ...] = ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg")
"""The columns of Table t:err_1 (the paper's four RMSEs): the family of one preset's table, Holm-corrected together
(periods × these metrics)."""
MODES = ("baseline", "ea")


class GraphCheck(TypedDict):
    """One flight of the graph check: re-flown through the node graph, its score compared field by field with
    the core flight's (``graph_check.json``)."""

    name: str
    fields_compared: int
    differing: list[str]  # the score fields that differ (empty: identical)
    differences: dict[str, list[object]]  # per differing field: [core value, graph value]


# ------------------------------------------------------------------------------------ Table t:err_1


@dataclass(frozen=True)
class Improvement:
    """The seed-paired relative improvement of EA over baseline of one metric, 100 (b − e) / b in percent
    (positive = EA better), its Student-t 95 % interval and the smallest true improvement the seeds detect with
    80 % power given the observed spread of the per-seed improvements."""

    pct: float
    low: float
    high: float
    detectable_pct: float


@dataclass(frozen=True)
class AggregateRow:
    """One (label, preset, period) of a sweep's lemniscate flights: the speeds flown, each mode's
    :class:`ModeSummary` and, per metric, the paired :class:`Improvement` (none without paired seeds)."""

    label: str
    preset: str
    period_s: float
    cycles: float
    mean_speed_mps: float
    max_speed_mps: float
    modes: Mapping[str, ModeSummary]  # baseline, ea
    paired_n: int
    improvements: Mapping[Metric, Improvement]
    effects: Mapping[Metric, PairedEffectEstimate] = field(default_factory=dict)  # TABLE_METRICS, Holm per table

    def improvement(self, metric: Metric) -> Improvement | None:
        """The paired improvement of ``metric`` (None without paired seeds or when it is not compared)."""
        return self.improvements.get(metric)

    def effect(self, metric: Metric) -> PairedEffectEstimate | None:
        """EA's effect on ``metric`` in the paper's form with its Holm-corrected p-value and verdict (None without
        paired seeds or outside :data:`TABLE_METRICS`)."""
        return self.effects.get(metric)

    def columns(self) -> dict[str, str | int | float]:
        """The row of aggregate.csv (and of summary.json): the cell, both modes' columns, then the paired
        ``improvement_{metric}_pct/_low/_high`` and ``detectable_{metric}_pct``, then per metric of
        :data:`TABLE_METRICS` EA's effect in the paper's form ``effect_{metric}_paper_pct/_low/_high``, the TOST
        interval ``_tost_low_90/_tost_high_90``, ``_p`` and ``_p_holm`` and the ``_verdict``."""
        out: dict[str, str | int | float] = {
            "label": self.label, "preset": self.preset, "period_s": self.period_s, "cycles": self.cycles,
            "mean_speed_mps": self.mean_speed_mps, "max_speed_mps": self.max_speed_mps}
        for mode, summary in self.modes.items():
            out.update(summary.columns(mode))
        out["paired_n"] = self.paired_n
        for metric, improvement in self.improvements.items():
            out.update({f"improvement_{metric}_pct": improvement.pct, f"improvement_{metric}_low": improvement.low,
                        f"improvement_{metric}_high": improvement.high,
                        f"detectable_{metric}_pct": improvement.detectable_pct})
        for metric, effect in self.effects.items():
            out.update({f"effect_{metric}_paper_pct": effect.paper.mean, f"effect_{metric}_paper_low": effect.paper.low,
                        f"effect_{metric}_paper_high": effect.paper.high,
                        f"effect_{metric}_tost_low_90": effect.equivalence.low,
                        f"effect_{metric}_tost_high_90": effect.equivalence.high, f"effect_{metric}_p": effect.p_value,
                        f"effect_{metric}_p_holm": effect.p_holm, f"effect_{metric}_verdict": str(effect.verdict)})
        return out


def paired(baseline: Sequence[RunRow], ea: Sequence[RunRow]) -> list[tuple[RunRow, RunRow]]:
    """(baseline, EA) rows of the same seed (they share every random stream), in the baseline's order."""
    by_seed = {r["seed"]: r for r in ea}
    return [(b, by_seed[b["seed"]]) for b in baseline if b["seed"] in by_seed]


def improvement(baseline: Sequence[RunRow], ea: Sequence[RunRow], metric: Metric) -> Improvement:
    """The paired :class:`Improvement` of ``metric`` over the seed-paired flights ``baseline`` and ``ea``."""
    before, after = [metric_value(r, metric) for r in baseline], [metric_value(r, metric) for r in ea]
    ci = relative_improvement_interval(before, after)
    per_seed = relative_improvements(before, after)
    spread = float(np.std(per_seed, ddof=1)) if per_seed.size > 1 else math.nan
    return Improvement(ci.mean, ci.low, ci.high, minimum_detectable_effect(ci.n) * spread)


def aggregate(rows: Sequence[RunRow], metrics: Sequence[Metric] = METRICS) -> list[AggregateRow]:
    """One :class:`AggregateRow` per (label, preset, period) of the lemniscate flights, sorted by label, preset
    and falling period; with paired seeds, EA's effect on each of :data:`TABLE_METRICS` in the paper's form, its
    p-value Holm-corrected across the (period, metric) cells of the same (label, preset): one table of the page."""
    out = []
    lemniscate = [r for r in rows if r["reference"] == "lemniscate"]
    for label, preset, period in sorted({(r.get("label", ""), r["preset"], r["value"]) for r in lemniscate},
                                        key=lambda key: (key[0], key[1], -key[2])):
        group = [r for r in lemniscate if (r.get("label", ""), r["preset"], r["value"]) == (label, preset, period)]
        by_mode = {m: sorted((r for r in group if r["mode"] == m), key=lambda r: r["seed"]) for m in MODES}
        pairs = paired(by_mode["baseline"], by_mode["ea"])
        improvements = {metric: improvement([b for b, _ in pairs], [e for _, e in pairs], metric)
                        for metric in metrics} if pairs else {}
        out.append(AggregateRow(
            label, preset, period,
            cycles=float(np.mean([r["planned_duration_s"] / period for r in group])),
            mean_speed_mps=float(np.mean([r["mean_speed_mps"] for r in group])),
            max_speed_mps=float(np.mean([r["max_speed_mps"] for r in group])),
            modes={mode: mode_summary(runs, (*metrics, "saturation_fraction")) for mode, runs in by_mode.items()},
            paired_n=len(pairs), improvements=improvements))
    return with_table_effects(out, rows)


def with_table_effects(entries: Sequence[AggregateRow], rows: Sequence[RunRow]) -> list[AggregateRow]:
    """``entries`` with EA's effect on each of :data:`TABLE_METRICS` (paper's form, bootstrap, TOST), the p-values
    Holm-corrected per (label, preset) across its periods and metrics (the cells of one table)."""
    lemniscate = [r for r in rows if r["reference"] == "lemniscate"]
    raw: dict[tuple[int, Metric], PairedEffectEstimate] = {}
    for index, entry in enumerate(entries):
        group = [r for r in lemniscate if (r.get("label", ""), r["preset"], r["value"]) ==
                 (entry.label, entry.preset, entry.period_s)]
        by_mode = {m: sorted((r for r in group if r["mode"] == m), key=lambda r: r["seed"]) for m in MODES}
        pairs = paired(by_mode["baseline"], by_mode["ea"])
        if not pairs:
            continue
        for metric in TABLE_METRICS:
            raw[(index, metric)] = paired_effect([metric_value(b, metric) for b, _ in pairs],
                                                 [metric_value(e, metric) for _, e in pairs])
    corrected: dict[tuple[int, Metric], PairedEffectEstimate] = {}
    for table in sorted({(e.label, e.preset) for e in entries}):
        keys = [k for k in raw if (entries[k[0]].label, entries[k[0]].preset) == table]
        corrected.update(zip(keys, with_holm([raw[k] for k in keys]), strict=True))
    return [replace(entry, effects={metric: corrected[(index, metric)] for metric in TABLE_METRICS
                                    if (index, metric) in corrected}) for index, entry in enumerate(entries)]


# ------------------------------------------------------------------------------------ consistency


class NeesRow(TypedDict):
    """Estimator consistency of one (preset, reference, value, mode): the mean over the runs of each run's
    averaged marginal NEES of pose and twist (expected 6 each) and their fractions of steps in the 95 % band;
    the runs that stopped early are in the means and counted (one row of nees.csv)."""

    preset: str
    reference: str
    value: float
    mode: str
    runs: int
    stopped: int
    pose_nees: float
    twist_nees: float
    pose_in_band: float
    twist_in_band: float


def nees_table(rows: Sequence[RunRow]) -> list[NeesRow]:
    """One :class:`NeesRow` per (preset, reference, value, mode) with a NEES score, sorted."""
    out = []
    keys = sorted({(r["preset"], r["reference"], r["value"], r["mode"]) for r in rows
                   if r.get("nees_pose_nees_mean") is not None})
    for preset, reference, value, mode in keys:
        group = [r for r in rows if (r["preset"], r["reference"], r["value"], r["mode"]) == (preset, reference, value,
                                                                                             mode)]
        pose = mean_interval([nan_if_missing(r.get("nees_pose_nees_mean")) for r in group])
        twist = mean_interval([nan_if_missing(r.get("nees_twist_nees_mean")) for r in group])
        out.append(NeesRow(preset=preset, reference=reference, value=value, mode=mode, runs=len(group),
                           stopped=stopped_count(group), pose_nees=pose.mean, twist_nees=twist.mean,
                           pose_in_band=float(np.mean([nan_if_missing(r.get("nees_pose_in_band")) for r in group])),
                           twist_in_band=float(np.mean([nan_if_missing(r.get("nees_twist_in_band")) for r in group]))))
    return out


# ------------------------------------------------------------------------------------ the awareness maneuver


class ManeuverDemand(TypedDict):
    """What a reference asks of the vehicle against what it can give (:func:`maneuver_demand`)."""

    peak_demand_mps2: float
    available_mps2: float


def maneuver_demand(config: FlightConfig, duration_s: float, dt: float = 1e-3) -> ManeuverDemand:
    """What a reference asks of the vehicle against what it can give, for reading the awareness flights.

    ``peak_demand_mps2``: the largest horizontal acceleration of the reference over the flight.
    ``available_mps2``: the horizontal acceleration the vehicle can hold at constant altitude: with the
    flatness law, what its thrust cap (``controller.flatness.max_thrust_fraction``) leaves beside m g;
    with the public code's LQR (no cap), the rotors' full thrust.
    """
    vehicle = config.vehicle
    reference = make_reference(config.reference, vehicle)
    times = np.arange(round(duration_s / dt) + 1) * dt
    acceleration = reference.sample(times, vehicle).acceleration
    peak = float(np.max(np.hypot(acceleration[:, 0], acceleration[:, 1])))
    fraction = (config.controller.flatness.max_thrust_fraction
                if config.controller.virtual_input == "flatness" else 1.0)
    budget = fraction * vehicle.max_collective_thrust
    sideways = limit_thrust_vector(np.array([1e9, 0.0, vehicle.hover_thrust]), budget)
    return ManeuverDemand(peak_demand_mps2=peak, available_mps2=float(sideways[0]) / vehicle.mass)


class AwarenessRow(TypedDict):
    """The lateral steps of one (preset, v_y, mode): means over the seeds of the flown duration and of the det Σ̄
    dip (1 − min det Σ̄ = the score's ``one_minus_det_sigma_max``; the flights that stopped early included), how
    many stopped and the first one's reason, and the step's demand against what the vehicle can hold (one row
    of awareness.csv)."""

    preset: str
    value: float
    mode: str
    runs: int
    duration_s: float
    stopped: int
    stop_reason: str
    peak_demand_mps2: float
    available_mps2: float
    det_drop: float
    det_drop_std: float


def _det_drop(row: RunRow) -> float:
    """1 − min det Σ̄ of a flight (NaN when it was not scored)."""
    return nan_if_missing(row.get("one_minus_det_sigma_max"))


def awareness_table(steps: Sequence[RunRow]) -> list[AwarenessRow]:
    """One :class:`AwarenessRow` per (preset, v_y, mode) of the lateral-step rows ``steps``, sorted; the demand
    of each step from the flight's configuration, rebuilt from its preset and parameters."""
    demands: dict[tuple[str, float, float, Overrides], ManeuverDemand] = {}
    for row in steps:
        key = (row["preset"], row["value"], row["planned_duration_s"], row_overrides(row))
        if key not in demands:
            demands[key] = maneuver_demand(flight_config(row["preset"], row_flight_parameters(row)),
                                           float(row["planned_duration_s"]))
    out = []
    for preset, value, mode in sorted({(r["preset"], r["value"], r["mode"]) for r in steps}):
        group = [r for r in steps if (r["preset"], r["value"], r["mode"]) == (preset, value, mode)]
        stopped = [r for r in group if r.get("stopped")]
        first = group[0]
        demand = demands[(first["preset"], first["value"], first["planned_duration_s"], row_overrides(first))]
        drops = [_det_drop(r) for r in group]
        out.append(AwarenessRow(
            preset=preset, value=value, mode=mode, runs=len(group),
            duration_s=float(np.mean([r["duration_s"] for r in group])), stopped=len(stopped),
            stop_reason=str(stopped[0]["stopped"]) if stopped else "",
            peak_demand_mps2=demand["peak_demand_mps2"], available_mps2=demand["available_mps2"],
            det_drop=float(np.mean(drops)), det_drop_std=float(np.std(drops, ddof=1)) if len(group) > 1 else 0.0))
    return out
