"""The INDI study (issue 13): where INDI's state derivative comes from, against model mismatch and disturbances.

Cells: each ``controller.xdot_source`` (model, observer, sensor) × {matched model, each model-mismatch
scale alone at ±20 % (``controller.model.{mass,inertia,drag,thrust_constant}_scale``), a constant
body-frame force and a constant body-frame torque (``sim.disturbance``)} on paper_text, one lemniscate
cycle of T = 20 s; the disturbances flown with the controller on the estimate and on the ground truth
(``controller.state_source``), since the estimator's process model knows no disturbance. Extra cells:
the matched model and the mass mismatch at T = 10 s, and on paper_code (T = 20 s and 10 s). The sensor
source needs the accelerometer and the gyro; a preset that measures no specific force (paper_code)
flies model and observer only. Every cell flies baseline and EA with the same seeds.

:func:`default_cells` lists the cells, :func:`plan_jobs` their flights (``ea_experiments.sweep.Job``, run
resumably by ``ea_experiments.sweep_runner``), :func:`aggregate` turns the score rows into one row per cell
(mean ± std per mode, early stops, the seed-paired EA-vs-baseline interval) and one row per (cell, mode,
source ≠ model) with the seed-paired interval of that source against model-based INDI in the same cell
(both through :func:`paired_comparison`, on ``ea_analysis.statistics``). :func:`write_page` draws the
figures and writes the page, stamped with the command and git revision; its findings are generated from
those rows, and every table counts, per cell, the flights that stopped early (they stay in the means).
:func:`run_study` is the whole study for ``scripts/study.py``; :func:`rebuild_pages` (``--pages-only``)
rebuilds the page, its figures, the aggregate CSVs and the README's block (:mod:`ea_analysis.prose`) from
a committed ``runs.csv``, flying nothing (:func:`write_study_outputs` is a function of the rows). ROS-free.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from ea_analysis.plotting import EXTRA_COLOURS
from ea_analysis.results_page import _fmt, _pm
from ea_analysis.statistics import (
    STOPPED_NOTE,
    mean_interval,
    minimum_detectable_effect,
    relative_improvement_interval,
    stopped_count,
    stopped_text,
)
from ea_bag.provenance import stamp
from ea_controller.config import Mode, XdotSource
from ea_model.timing import StateSource

from ea_experiments.sweep import Job, plan, write_csv
from ea_experiments.sweep_report import INVOCATION_SETTINGS, REBUILT_SETTING, rebuild_source
from ea_experiments.sweep_runner import DaskRunner, LocalRunner, Runner, default_workers, execute

XDOT_SOURCES = tuple(s.value for s in XdotSource)
MODES = tuple(m.value for m in Mode)
MISMATCH_PARAMETERS = ("mass", "inertia", "drag", "thrust_constant")
MISMATCH_SCALES = (0.8, 1.2)
MAIN_PRESET, MAIN_PERIOD_S = "paper_text", 20.0
EXTRA_SETTINGS = (("paper_text", 10.0), ("paper_code", 20.0), ("paper_code", 10.0))
"""(preset, period) of the extra cells: matched model and mass mismatch only."""
DISTURBANCE_FORCE_N = (0.5, 0.0, 0.0)
DISTURBANCE_TORQUE_NM = (0.01, 0.0, 0.0)
STUDY_METRICS = ("trk_pos_rmse_m", "trk_horizontal_rmse_m", "trk_vertical_rmse_m", "est_pos_rmse_m")
METRIC_TITLES = {"trk_pos_rmse_m": "trk. total", "trk_horizontal_rmse_m": "trk. horizontal",
                 "trk_vertical_rmse_m": "trk. vertical", "est_pos_rmse_m": "est. pos"}
HEADLINE_METRIC = "trk_pos_rmse_m"
SOURCE_COLOURS = dict(zip(XDOT_SOURCES, EXTRA_COLOURS, strict=False))
MODE_STYLES = {"baseline": "--", "ea": "-"}
ASSUMED_STEPS_PER_S = 17_000.0
"""Core flight speed of one worker process when no complete run of the study has been timed yet."""
OVERHEAD_PER_FLIGHT_S = 0.5
"""Per-flight cost beside the simulation (configuration, saving the record, scoring), measured ≈ 0.4 s."""
FIGURE_SUBDIR = Path("figures") / "indi"

Printer = Callable[[str], None]


# ------------------------------------------------------------------------------------ cells


@dataclass(frozen=True)
class Perturbation:
    """What differs from the nominal flight in a cell: nothing, one model scale, or a disturbance."""

    name: str  # directory-safe, e.g. 'matched', 'mass_x1.2', 'force_bx0.5N'
    kind: str  # matched | mismatch | disturbance
    overrides: tuple[tuple[str, Any], ...] = ()
    parameter: str = ""  # mismatch: the scaled parameter of the controller's model
    scale: float = 1.0  # mismatch: its factor
    description: str = "the controller's model equals the vehicle"


MATCHED = Perturbation("matched", "matched")


def mismatch(parameter: str, scale: float) -> Perturbation:
    """The controller's model with one parameter scaled (plant and estimator keep the true value)."""
    if parameter not in MISMATCH_PARAMETERS:
        raise ValueError(f"mismatch parameter {parameter!r} unknown; allowed: {', '.join(MISMATCH_PARAMETERS)}")
    return Perturbation(f"{parameter}_x{scale:g}", "mismatch", ((f"controller.model.{parameter}_scale", scale),),
                        parameter, scale, f"controller.model.{parameter}_scale = {scale:g}")


def _axes_name(vector: Sequence[float], unit: str) -> str:
    """'bx0.5N' for (0.5, 0, 0): the non-zero body axes with their values."""
    return "_".join(f"b{axis}{value:g}{unit}" for axis, value in zip("xyz", vector, strict=True) if value != 0.0)


def disturbance(force_n: Sequence[float] = (0.0, 0.0, 0.0), torque_nm: Sequence[float] = (0.0, 0.0, 0.0)
                ) -> Perturbation:
    """A constant body-frame force and/or torque on the plant for the whole flight (the controller's model and
    the estimator do not know it)."""
    force, torque = tuple(float(v) for v in force_n), tuple(float(v) for v in torque_nm)
    parts, overrides, text = [], [], []
    if any(force):
        parts.append("force_" + _axes_name(force, "N"))
        overrides.append(("sim.disturbance.force_n", force))
        text.append(f"sim.disturbance.force_n = {list(force)} N")
    if any(torque):
        parts.append("torque_" + _axes_name(torque, "Nm"))
        overrides.append(("sim.disturbance.torque_nm", torque))
        text.append(f"sim.disturbance.torque_nm = {list(torque)} N m")
    if not parts:
        raise ValueError("disturbance: force_n and torque_nm are both zero; give a non-zero force or torque")
    return Perturbation("_".join(parts), "disturbance", tuple(overrides), description=", ".join(text))


@dataclass(frozen=True)
class Cell:
    """One configuration of the study, flown in both modes with every seed."""

    preset: str
    period_s: float
    source: str  # controller.xdot_source
    perturbation: Perturbation = MATCHED
    state_source: str = StateSource.ESTIMATE.value

    @property
    def label(self) -> str:
        """The cell's part of its jobs' names (and run directories)."""
        return f"{self.source}/{self.perturbation.name}/{self.state_source}"

    @property
    def key(self) -> str:
        """The cell without its source: what the sources are compared within."""
        return f"{self.preset} T={self.period_s:g} {self.perturbation.name} {self.state_source}"

    @property
    def overrides(self) -> dict[str, Any]:
        """The parameters that make the preset this cell's flight (mode and seed aside)."""
        return {"controller.xdot_source": self.source, "controller.state_source": self.state_source,
                **dict(self.perturbation.overrides)}

    def columns(self) -> dict[str, Any]:
        """The cell's own columns of a table row."""
        return {"preset": self.preset, "period_s": self.period_s, "perturbation": self.perturbation.name,
                "kind": self.perturbation.kind, "parameter": self.perturbation.parameter,
                "scale": self.perturbation.scale, "state_source": self.state_source, "source": self.source,
                "cell": self.key, "label": self.label}


@cache
def sources_for(preset: str) -> tuple[str, ...]:
    """The xdot sources a preset can fly: sensor needs the accelerometer and the gyro."""
    from ea_flight.flight_config import flight_config

    imu = flight_config(preset).sensors.imu
    return tuple(s for s in XDOT_SOURCES if s != XdotSource.SENSOR or (imu.accel_enabled and imu.gyro_enabled))


def default_cells() -> tuple[Cell, ...]:
    """Every cell of the study (see the module docstring)."""
    main: list[Perturbation] = [MATCHED]
    main += [mismatch(p, s) for p in MISMATCH_PARAMETERS for s in MISMATCH_SCALES]
    forced = [disturbance(force_n=DISTURBANCE_FORCE_N), disturbance(torque_nm=DISTURBANCE_TORQUE_NM)]
    estimate, truth = StateSource.ESTIMATE.value, StateSource.TRUTH.value
    cells = [Cell(MAIN_PRESET, MAIN_PERIOD_S, source, p, estimate)
             for source in sources_for(MAIN_PRESET) for p in [*main, *forced]]
    cells += [Cell(MAIN_PRESET, MAIN_PERIOD_S, source, p, truth)
              for source in sources_for(MAIN_PRESET) for p in [MATCHED, *forced]]
    extra = [MATCHED, *(mismatch("mass", s) for s in MISMATCH_SCALES)]
    cells += [Cell(preset, period, source, p, estimate)
              for preset, period in EXTRA_SETTINGS for source in sources_for(preset) for p in extra]
    return tuple(cells)


def plan_jobs(cells: Sequence[Cell], seeds: Sequence[int], cycles: float = 1.0) -> list[Job]:
    """Every flight of the cells (both modes, every seed, ``cycles`` lemniscate cycles), longest first."""
    jobs = [job for cell in cells
            for job in plan([cell.preset], [cell.period_s], MODES, seeds, cycles, overrides=cell.overrides,
                            label=cell.label)]
    return sorted(jobs, key=lambda j: (-j.duration_s, j.name))


# ------------------------------------------------------------------------------------ aggregation


def _group_rows(rows: Sequence[Mapping[str, Any]]) -> dict[tuple[str, str, float], list[Mapping[str, Any]]]:
    """Rows by (label, preset, period)."""
    out: dict[tuple[str, str, float], list[Mapping[str, Any]]] = {}
    for row in rows:
        out.setdefault((row["label"], row["preset"], float(row["value"])), []).append(row)
    return out


def _metric(row: Mapping[str, Any], metric: str) -> float:
    """A score value as float (NaN for a missing one)."""
    value = row.get(metric)
    return math.nan if value is None else float(value)


def mode_columns(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per mode: flights, early stops (count, first reason), mean flown duration, mean and std of each metric."""
    out: dict[str, Any] = {}
    for mode in MODES:
        group = [r for r in runs if r["mode"] == mode]
        stopped = [r for r in group if r.get("stopped")]
        out.update({f"{mode}_n": len(group), f"{mode}_stopped": stopped_count(group),
                    f"{mode}_stop_reason": stopped[0]["stopped"] if stopped else "",
                    f"{mode}_flown_s_mean": float(np.mean([r["duration_s"] for r in group])) if group else math.nan})
        for metric in (*STUDY_METRICS, "saturation_fraction"):
            values = [_metric(r, metric) for r in group]
            out[f"{mode}_{metric}_mean"] = float(np.mean(values)) if values else math.nan
            out[f"{mode}_{metric}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else math.nan
    return out


def paired_comparison(reference: Sequence[Mapping[str, Any]], other: Sequence[Mapping[str, Any]], prefix: str
                      ) -> dict[str, Any]:
    """Seed-paired relative improvement of ``other`` over ``reference`` runs, 100 (ref − other) / ref per seed
    (positive = ``other`` has the lower error), with its Student-t 95 % interval, for each metric:
    ``{prefix}_{metric}_pct/_low/_high``; also ``paired_n`` and both means over the paired seeds
    (``{prefix}_{metric}_reference_mean``, ``{prefix}_{metric}_other_mean``). Flights with the same seed
    share every random stream, whatever the mode or xdot source."""
    theirs = {r["seed"]: r for r in reference}
    ours = {r["seed"]: r for r in other}
    seeds = sorted(set(theirs) & set(ours))
    out: dict[str, Any] = {"paired_n": len(seeds)}
    for metric in STUDY_METRICS:
        before = [_metric(theirs[s], metric) for s in seeds]
        after = [_metric(ours[s], metric) for s in seeds]
        ci = relative_improvement_interval(before, after)
        out.update({f"{prefix}_{metric}_pct": ci.mean, f"{prefix}_{metric}_low": ci.low,
                    f"{prefix}_{metric}_high": ci.high,
                    f"{prefix}_{metric}_reference_mean": float(np.mean(before)) if seeds else math.nan,
                    f"{prefix}_{metric}_other_mean": float(np.mean(after)) if seeds else math.nan})
    return out


def aggregate(rows: Sequence[Mapping[str, Any]], cells: Sequence[Cell]
              ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(cell rows, source rows) from the score rows of the study's flights.

    Cell rows: one per cell with flights: the cell's columns, :func:`mode_columns` of its runs and the
    paired EA-vs-baseline ``improvement_{metric}_pct/_low/_high`` (:func:`paired_comparison`, positive =
    EA lower error). Source rows: one per (cell with source ≠ model, mode): the seed-paired
    ``vs_model_{metric}_pct/_low/_high`` (positive = the source has the lower error than model-based INDI
    in the same cell and mode), both means, and how many of the paired flights of each stopped early.
    """
    groups = _group_rows(rows)
    cell_rows, source_rows = [], []
    by_key = {(c.key, c.source): c for c in cells}
    for cell in cells:
        runs = groups.get((cell.label, cell.preset, cell.period_s), [])
        if not runs:
            continue
        by_mode = {mode: [r for r in runs if r["mode"] == mode] for mode in MODES}
        cell_rows.append({**cell.columns(), **mode_columns(runs),
                          **paired_comparison(by_mode[Mode.BASELINE], by_mode[Mode.EA], "improvement")})
        reference = by_key.get((cell.key, XdotSource.MODEL.value))
        if cell.source == XdotSource.MODEL or reference is None:
            continue
        model_runs = groups.get((reference.label, reference.preset, reference.period_s), [])
        for mode in MODES:
            model_mode = [r for r in model_runs if r["mode"] == mode]
            comparison = paired_comparison(model_mode, by_mode[mode], "vs_model")
            if not comparison["paired_n"]:
                continue
            seeds = {r["seed"] for r in model_mode} & {r["seed"] for r in by_mode[mode]}
            source_rows.append({**cell.columns(), "mode": mode, **comparison,
                                "stopped": sum(1 for r in by_mode[mode] if r["seed"] in seeds and r.get("stopped")),
                                "model_stopped": sum(1 for r in model_mode if r["seed"] in seeds and r.get("stopped"))})
    return cell_rows, source_rows


def verdict(low: float, high: float) -> str:
    """'better' when the interval of the improvement lies above zero, 'worse' below, else no difference."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "undetermined"
    return "better" if low > 0 else "worse" if high < 0 else "no significant difference"


EA_VERDICTS = {"better": "EA helps", "worse": "EA hurts", "no significant difference": "EA makes no significant "
               "difference", "undetermined": "EA's effect is undetermined"}


# ------------------------------------------------------------------------------------ estimates


def expected_wall_s(jobs: Sequence[Job], workers: int, steps_per_s: float = ASSUMED_STEPS_PER_S) -> float:
    """Wall time of flying ``jobs`` on ``workers`` processes at ``steps_per_s`` each (dt from each preset)."""
    steps = sum(job.duration_s / _dt(job.preset) for job in jobs)
    return (steps / steps_per_s + OVERHEAD_PER_FLIGHT_S * len(jobs)) / max(1, workers)


@cache
def _dt(preset: str) -> float:
    """The physics step of a preset [s]."""
    from ea_flight.flight_config import flight_config

    return flight_config(preset).settings.dt


def completed(jobs: Sequence[Job], out: Path) -> list[dict[str, Any]]:
    """Score rows of the jobs already complete under ``out`` (score.json for the planned duration)."""
    rows = []
    for job in jobs:
        path = out / "runs" / job.name / "score.json"
        if path.is_file():
            row = json.loads(path.read_text())
            if math.isclose(row.get("planned_duration_s", -1.0), job.duration_s, rel_tol=1e-9, abs_tol=1e-6):
                rows.append(row)
    return rows


def measured_steps_per_s(rows: Sequence[Mapping[str, Any]]) -> float | None:
    """Simulated steps per wall second of one worker over timed runs (None without any)."""
    timed = [r for r in rows if r.get("wall_s")]
    wall = sum(float(r["wall_s"]) for r in timed)
    if not timed or wall <= 0:
        return None
    return sum(float(r["duration_s"]) / _dt(r["preset"]) for r in timed) / wall


# ------------------------------------------------------------------------------------ figures


def _interval(runs: Sequence[Mapping[str, Any]], metric: str) -> tuple[float, float]:
    """(mean, half width of its Student-t 95 % interval) over runs (half width 0 for one run)."""
    ci = mean_interval([_metric(r, metric) for r in runs])
    return ci.mean, (ci.high - ci.low) / 2.0


def _runs_of(groups: Mapping[tuple[str, str, float], Sequence[Mapping[str, Any]]], cell: Cell, mode: str
             ) -> list[Mapping[str, Any]]:
    return [r for r in groups.get((cell.label, cell.preset, cell.period_s), []) if r["mode"] == mode]


def _scale_sweep(cells: Sequence[Cell], preset: str, period: float, parameter: str, source: str) -> list[Cell]:
    """The matched cell and the cells mismatching ``parameter`` (state estimate), ordered by scale."""
    chosen = [c for c in cells if c.preset == preset and c.period_s == period and c.source == source
              and c.state_source == StateSource.ESTIMATE and (c.perturbation.kind == "matched" or
                                                             c.perturbation.parameter == parameter)]
    return sorted(chosen, key=lambda c: c.perturbation.scale)


def _scale_lines(ax: Any, groups: Mapping[tuple[str, str, float], Sequence[Mapping[str, Any]]],
                 cells: Sequence[Cell], preset: str, period: float, parameter: str, metric: str) -> None:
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


def mismatch_figure(rows: Sequence[Mapping[str, Any]], cells: Sequence[Cell], path: Path) -> Path:
    """paper_text T = 20 s: each error (rows) against each model scale (columns), every source and mode."""
    groups = _group_rows(rows)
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


def mass_figure(rows: Sequence[Mapping[str, Any]], cells: Sequence[Cell], path: Path) -> Path:
    """Tracking RMSE against the mass scale for each (preset, period) flown with a mass mismatch."""
    groups = _group_rows(rows)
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


def disturbance_figure(rows: Sequence[Mapping[str, Any]], cells: Sequence[Cell], path: Path) -> Path:
    """Bars of tracking and estimation RMSE for the matched and disturbed cells of paper_text T = 20 s."""
    groups = _group_rows(rows)
    chosen = [c for c in cells if c.preset == MAIN_PRESET and c.period_s == MAIN_PERIOD_S
              and c.perturbation.kind in ("matched", "disturbance")]
    settings = sorted({(c.perturbation.name, c.state_source) for c in chosen}, key=lambda s: (s[1], s[0] != "matched",
                                                                                               s[0]))
    bars = [(source, mode) for source in XDOT_SOURCES for mode in MODES]
    width = 0.8 / len(bars)
    fig, axes = plt.subplots(2, 1, figsize=(11, 7.5), dpi=100, sharex=True)
    for ax, metric in zip(axes, (HEADLINE_METRIC, "est_pos_rmse_m"), strict=True):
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


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write, close."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------ page


def _ci(entry: Mapping[str, Any], prefix: str) -> str:
    """'+m % [lo, hi]' of the interval ``prefix``_pct/_low/_high in a row; — when missing."""
    mean = entry.get(f"{prefix}_pct", math.nan)
    if mean is None or not math.isfinite(mean):
        return "—"
    return f"{mean:+.2f} % [{entry[f'{prefix}_low']:+.2f}, {entry[f'{prefix}_high']:+.2f}]"


def _both(entry: Mapping[str, Any], metric: str, scale: float = 1.0) -> str:
    """'baseline mean ± std / EA mean ± std' of a metric in a cell row."""
    return f"{_pm(entry, 'baseline', metric, scale)} / {_pm(entry, 'ea', metric, scale)}"


def _cell_head(entry: Mapping[str, Any]) -> str:
    """The first five columns of a table row: preset, T, perturbation, state source, xdot source."""
    return (f"| {entry['preset']} | {entry['period_s']:g} | {entry['perturbation']} | {entry['state_source']} | "
            f"{entry['source']} |")


def cell_table(cell_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One row per cell: both modes' errors, EA vs baseline, saturation, stops (under :data:`STOPPED_NOTE`)."""
    lines = [STOPPED_NOTE, "",
             "| preset | T [s] | perturbation | state | xdot source | stopped (baseline / EA) | "
             "trk. total [m] baseline / EA | EA vs baseline, trk. total [95 % CI] | trk. horizontal [m] | "
             "trk. vertical [m] | est. pos [m] | saturated steps [%] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for entry in cell_rows:
        lines.append(
            f"{_cell_head(entry)} {_mode_stops(entry)} | {_both(entry, 'trk_pos_rmse_m')} | "
            f"{_ci(entry, 'improvement_trk_pos_rmse_m')} | {_both(entry, 'trk_horizontal_rmse_m')} | "
            f"{_both(entry, 'trk_vertical_rmse_m')} | {_both(entry, 'est_pos_rmse_m')} | "
            f"{_both(entry, 'saturation_fraction', 100.0)} |")
    return lines


def _mode_stops(entry: Mapping[str, Any]) -> str:
    """'k of n / k of n': how many of a cell's baseline and EA flights stopped early."""
    return (f"{stopped_text(entry['baseline_stopped'], entry['baseline_n'])} / "
            f"{stopped_text(entry['ea_stopped'], entry['ea_n'])}")


def source_table(source_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """One row per (cell, mode, source ≠ model): the paired improvement over model-based INDI per metric, and how
    many of the paired flights of the source and of model-based INDI stopped early (under :data:`STOPPED_NOTE`)."""
    lines = [STOPPED_NOTE, "",
             "| preset | T [s] | perturbation | state | xdot source | mode | paired seeds | stopped (source / model) | "
             + " | ".join(f"{METRIC_TITLES[m]} vs model [95 % CI]" for m in STUDY_METRICS) + " |",
             "|---|---|---|---|---|---|---|---|" + "---|" * len(STUDY_METRICS)]
    for row in source_rows:
        lines.append(f"{_cell_head(row)} {row['mode']} | {row['paired_n']} | {_source_stops(row)} | "
                     + " | ".join(_ci(row, f"vs_model_{m}") for m in STUDY_METRICS) + " |")
    return lines


def _source_stops(row: Mapping[str, Any]) -> str:
    """'k of n / k of n': the paired flights of a source row that stopped early, the source's and model's."""
    return (f"{stopped_text(row['stopped'], row['paired_n'])} / "
            f"{stopped_text(row['model_stopped'], row['paired_n'])}")


def stop_table(cell_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Cells with flights that stopped early: how many, how long they flew, the first reason."""
    stopped = [(e, m) for e in cell_rows for m in MODES if e[f"{m}_stopped"]]
    if not stopped:
        return ["No flight stopped early."]
    lines = [STOPPED_NOTE, "",
             "| preset | T [s] | perturbation | state | xdot source | mode | stopped | mean flown [s] | first reason |",
             "|---|---|---|---|---|---|---|---|---|"]
    for entry, mode in stopped:
        lines.append(f"{_cell_head(entry)} {mode} | {entry[f'{mode}_stopped']} of {entry[f'{mode}_n']} | "
                     f"{entry[f'{mode}_flown_s_mean']:.2f} | {entry[f'{mode}_stop_reason']} |")
    return lines


def _stop_note(stopped: int, of: int, who: str) -> str:
    """'; k of n WHO flights stopped early' when any did, else ''."""
    return f"; {stopped} of {of} {who} flights stopped early" if stopped else ""


def source_statement(row: Mapping[str, Any], metric: str = HEADLINE_METRIC) -> str:
    """One finding: a source against model-based INDI in one cell and mode (parsed by the tests)."""
    low, high = row[f"vs_model_{metric}_low"], row[f"vs_model_{metric}_high"]
    stops = (_stop_note(row["stopped"], row["paired_n"], row["source"])
             + _stop_note(row["model_stopped"], row["paired_n"], "model"))
    return (f"* `{row['cell']}`, {row['mode']}: {row['source']} vs model, {METRIC_TITLES[metric]}: "
            f"**{verdict(low, high)}**, {row[f'vs_model_{metric}_pct']:+.2f} % [{low:+.2f}, {high:+.2f}] "
            f"({row['paired_n']} paired seeds; model {_fmt(row[f'vs_model_{metric}_reference_mean'])} m, "
            f"{row['source']} {_fmt(row[f'vs_model_{metric}_other_mean'])} m{stops}).")


def ea_statement(entry: Mapping[str, Any], metric: str = HEADLINE_METRIC) -> str:
    """One finding: EA against baseline in one cell (parsed by the tests)."""
    low, high = entry.get(f"improvement_{metric}_low", math.nan), entry.get(f"improvement_{metric}_high", math.nan)
    mean = entry.get(f"improvement_{metric}_pct", math.nan)
    stops = (_stop_note(entry["baseline_stopped"], entry["baseline_n"], "baseline")
             + _stop_note(entry["ea_stopped"], entry["ea_n"], "EA"))
    return (f"* `{entry['cell']}`, {entry['source']}: **{EA_VERDICTS[verdict(low, high)]}**, "
            f"{METRIC_TITLES[metric]} {mean:+.2f} % [{low:+.2f}, {high:+.2f}] ({entry['paired_n']} paired seeds; "
            f"baseline {_fmt(entry[f'improvement_{metric}_reference_mean'])} m, EA "
            f"{_fmt(entry[f'improvement_{metric}_other_mean'])} m{stops}).")


def _extreme(rows: Sequence[Mapping[str, Any]], prefix: str, largest: bool) -> str:
    """'by +a % to +b % (largest: `cell`, mode)' over the rows of one verdict."""
    values = sorted(rows, key=lambda r: r[f"{prefix}_pct"])
    if not values:
        return ""
    top = values[-1] if largest else values[0]
    low, high = values[0][f"{prefix}_pct"], values[-1][f"{prefix}_pct"]
    where = f"`{top['cell']}`" + (f", {top['mode']}" if "mode" in top else f", {top['source']}")
    return f" by {low:+.2f} % to {high:+.2f} % ({'largest' if largest else 'most'}: {where})"


def _verdict_counts(rows: Sequence[Mapping[str, Any]], prefix: str, words: tuple[str, str, str]) -> str:
    """'<better> n (by ..), <worse> m (by ..), <none> k[, undetermined in u]' of the rows' ``prefix`` intervals."""
    split = {v: [r for r in rows if verdict(r.get(f"{prefix}_low", math.nan), r.get(f"{prefix}_high", math.nan)) == v]
             for v in ("better", "worse", "no significant difference", "undetermined")}
    better, worse, none = words
    return (f"{better} {len(split['better'])}{_extreme(split['better'], prefix, True)}, {worse} "
            f"{len(split['worse'])}{_extreme(split['worse'], prefix, False)}, {none} "
            f"{len(split['no significant difference'])}"
            + (f", undetermined in {len(split['undetermined'])}" if split["undetermined"] else ""))


def source_summary(source_rows: Sequence[Mapping[str, Any]], source: str, metric: str) -> str:
    """How often ``source`` beats model-based INDI on ``metric`` over every (cell, mode), and by how much."""
    rows = [r for r in source_rows if r["source"] == source]
    return (f"* **{source} vs model, {METRIC_TITLES[metric]}**: over {len(rows)} (cell, mode) comparisons {source} "
            + _verdict_counts(rows, f"vs_model_{metric}",
                              ("is better in", "worse in", "not significantly different in"))
            + ".")


def source_by_perturbation(source_rows: Sequence[Mapping[str, Any]], metric: str = HEADLINE_METRIC) -> list[str]:
    """Per (source, perturbation, state source) over presets, periods and modes: how many comparisons with model
    are better, worse or not different, and the range of the significant changes."""
    prefix = f"vs_model_{metric}"
    lines = [STOPPED_NOTE, "",
             f"| xdot source | perturbation | state | comparisons | stopped (source / model) | better | worse | "
             f"no significant difference | significant changes of {METRIC_TITLES[metric]} vs model |",
             "|---|---|---|---|---|---|---|---|---|"]
    keys: list[tuple[str, str, str]] = []
    for row in source_rows:
        key = (row["source"], row["perturbation"], row["state_source"])
        if key not in keys:
            keys.append(key)
    for source, perturbation, state in keys:
        group = [r for r in source_rows if (r["source"], r["perturbation"], r["state_source"]) ==
                 (source, perturbation, state)]
        verdicts = [verdict(r[f"{prefix}_low"], r[f"{prefix}_high"]) for r in group]
        significant = sorted(r[f"{prefix}_pct"] for r, v in zip(group, verdicts, strict=True)
                             if v in ("better", "worse"))
        changes = f"{significant[0]:+.2f} % to {significant[-1]:+.2f} %" if significant else "—"
        flights = sum(int(r["paired_n"]) for r in group)
        stops = (f"{stopped_text(sum(int(r['stopped']) for r in group), flights)} / "
                 f"{stopped_text(sum(int(r['model_stopped']) for r in group), flights)}")
        lines.append(f"| {source} | {perturbation} | {state} | {len(group)} | {stops} | {verdicts.count('better')} | "
                     f"{verdicts.count('worse')} | {verdicts.count('no significant difference')} | {changes} |")
    return lines


def ea_summary(cell_rows: Sequence[Mapping[str, Any]], metric: str = HEADLINE_METRIC) -> str:
    """How often EA helps or hurts over every (cell, source)."""
    return (f"* **EA vs baseline, {METRIC_TITLES[metric]}**: over {len(cell_rows)} (cell, source) pairs EA "
            + _verdict_counts(cell_rows, f"improvement_{metric}", ("helps in", "hurts in",
                                                                   "makes no significant difference in"))
            + ".")


def disturbance_statements(cell_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Each disturbed cell against the matched cell of the same preset, period, state source and source."""
    matched = {(e["preset"], e["period_s"], e["state_source"], e["source"]): e for e in cell_rows
               if e["kind"] == "matched"}
    lines = []
    for entry in (e for e in cell_rows if e["kind"] == "disturbance"):
        reference = matched.get((entry["preset"], entry["period_s"], entry["state_source"], entry["source"]))
        if reference is None:
            continue
        parts = []
        for metric in (HEADLINE_METRIC, "est_pos_rmse_m"):
            ours, theirs = entry["baseline_" + metric + "_mean"], reference["baseline_" + metric + "_mean"]
            parts.append(f"{METRIC_TITLES[metric]} {_fmt(ours)} m against {_fmt(theirs)} m matched "
                         f"({_fmt(ours / theirs if theirs else math.nan)} ×)")
        stops = f"{entry['baseline_stopped']} of {entry['baseline_n']} baseline flights stopped early" + (
            f" (first: {entry['baseline_stop_reason']})" if entry["baseline_stopped"] else "")
        lines.append(f"* `{entry['cell']}`, {entry['source']}, baseline: {'; '.join(parts)}; {stops}.")
    return lines


def disturbance_reasoning(cells: Sequence[Cell]) -> list[str]:
    """Why the disturbances have the size they have, in the vehicle's own numbers."""
    from ea_analysis.plotting import input_limits
    from ea_flight.flight_config import flight_config
    from ea_model.mixer import wrench_to_rotor_thrusts

    lines = []
    vehicle = flight_config(MAIN_PRESET).vehicle
    for perturbation in sorted({c.perturbation for c in cells if c.perturbation.kind == "disturbance"},
                               key=lambda p: p.name):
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
    from ea_flight.flight_config import flight_config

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


def power_lines(cell_rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """What the seeds can resolve: the smallest paired effect detected with 80 % power (one paired t-test)."""
    counts = sorted({int(e["paired_n"]) for e in cell_rows if e.get("paired_n")})
    if not counts:
        return []
    n = counts[0]
    return [f"Statistical power: with {n} paired seeds a two-sided paired t-test at α = 0.05 detects, with 80 % "
            f"power, a true mean improvement of {minimum_detectable_effect(n):.2f} standard deviations of the "
            "per-seed improvements; 'no significant difference' below means 'smaller than that, or absent'.", ""]


def write_page(command: str, page: Path, cells: Sequence[Cell], cell_rows: Sequence[Mapping[str, Any]],
               source_rows: Sequence[Mapping[str, Any]], settings: Mapping[str, Any], figures: Mapping[str, Path]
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
              "reference, so estimator and controller effects can be told apart.", "",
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
        if any(r["source"] == source for r in source_rows):
            lines += [source_summary(source_rows, source, metric) for metric in STUDY_METRICS]
    lines += ["", "By perturbation (over presets, periods and modes; positive = lower error than model):", ""]
    lines += source_by_perturbation(source_rows)
    lines += ["", "Every comparison:", ""]
    lines += [source_statement(row) for row in source_rows]
    lines += ["", "### Does EA help or hurt?", "", ea_summary(cell_rows), ""]
    lines += [ea_statement(entry) for entry in cell_rows]
    disturbed = disturbance_statements(cell_rows)
    if disturbed:
        lines += ["", "### The disturbances against the matched model", "", *disturbed]
    page.parent.mkdir(parents=True, exist_ok=True)
    page.write_text("\n".join(lines) + "\n")
    return page


# ------------------------------------------------------------------------------------ the whole study


@dataclass(frozen=True)
class StudyOptions:
    """What to fly and where (the flags of scripts/study.py)."""

    out: Path
    page: Path
    seeds: int = 20
    cycles: float = 1.0
    cells: tuple[Cell, ...] = field(default_factory=default_cells)
    workers: int = field(default_factory=default_workers)
    scheduler: str | None = None
    rescore: bool = False
    dry_run: bool = False
    readme: Path | None = None  # the README whose generated block of this page to rewrite (None: leave it)

    def jobs(self) -> list[Job]:
        """Every flight of the study."""
        return plan_jobs(self.cells, list(range(self.seeds)), self.cycles)


def runner_for(options: StudyOptions) -> Runner:
    """The Dask cluster at ``options.scheduler``, else local worker processes."""
    return DaskRunner(options.scheduler) if options.scheduler else LocalRunner(options.workers)


def run_study(options: StudyOptions, command: str, say: Printer = print) -> int:
    """Fly (or resume) every flight, aggregate, write CSVs, figures and the page; the exit code."""
    if options.seeds < 2:
        raise ValueError(f"seeds = {options.seeds}: paired intervals need at least 2 seeds")
    jobs = options.jobs()
    where = f"Dask scheduler {options.scheduler}" if options.scheduler else f"{options.workers} local worker(s)"
    done = completed(jobs, options.out)
    measured = measured_steps_per_s(done)
    rate = measured or ASSUMED_STEPS_PER_S
    done_names = {r["name"] for r in done}
    todo = [j for j in jobs if j.name not in done_names]
    eta = expected_wall_s(todo, 1 if options.scheduler else options.workers, rate)
    say(f"study: {len(options.cells)} cells, {len(jobs)} flights ({len(done)} already complete), "
        f"{sum(j.duration_s for j in jobs):.0f} s simulated, {where}; ETA {eta:.0f} s ({eta / 60:.1f} min) at "
        f"{rate:.0f} steps/s per worker ({'measured on the complete runs' if measured else 'assumed'}) + "
        f"{OVERHEAD_PER_FLIGHT_S:g} s per flight" + (", one worker's worth (cluster size unknown)"
                                                    if options.scheduler else ""))
    if options.dry_run:
        return 0
    if options.readme is not None:
        from ea_analysis.prose import check_block

        check_block(options.readme, options.page.stem)
    start = time.monotonic()

    def progress(count: int, total: int, eta_s: float, job: Job) -> None:
        remaining = f"{eta_s:.0f} s" if math.isfinite(eta_s) else "?"
        say(f"{count}/{total} flights, {time.monotonic() - start:.0f} s elapsed, {remaining} to go: {job.name}")

    rows = execute(jobs, options.out, runner_for(options), "core", options.rescore, progress)
    rows.sort(key=lambda r: r["name"])
    wall_s = time.monotonic() - start
    write_csv(rows, options.out / "runs.csv")
    invocation = {"runner": where, "wall time of this invocation [s]": f"{wall_s:.0f} (resumed runs cost nothing)"}
    write_study_outputs(options, command, rows, invocation)
    say(f"wrote {options.page}, {options.out / 'cells.csv'}, {options.out / 'vs_model.csv'} in {wall_s:.0f} s")
    return 0


def flown_settings(cells: Sequence[Cell], rows: Sequence[Mapping[str, Any]], invocation: Mapping[str, str]
                   ) -> dict[str, Any]:
    """'What was flown', from the rows (and the facts of the invocation that flew them, :data:`INVOCATION_SETTINGS`;
    :data:`ea_experiments.sweep_report.REBUILT_SETTING` when the page is rebuilt from a CSV)."""
    cycles = sorted({round(float(r["planned_duration_s"]) / float(r["value"]), 9) for r in rows})
    return {
        "cells": len(cells), "seeds": len({r["seed"] for r in rows}),
        "cycles per flight": ", ".join(f"{c:g}" for c in cycles) or "—",
        "modes": ", ".join(m for m in MODES if any(r["mode"] == m for r in rows)), "flights": len(rows),
        "simulated time [s]": f"{sum(float(r['planned_duration_s']) for r in rows):.0f}",
        "backend": "core (the ROS-free loop, bit-identical to the node graph, tested)",
        **{key: invocation.get(key, "not recorded") for key in INVOCATION_SETTINGS},
        "flights flown at git revision(s)": ", ".join(sorted({str(r.get("git_revision", "unrecorded"))
                                                              for r in rows})),
        **({REBUILT_SETTING: invocation[REBUILT_SETTING]} if REBUILT_SETTING in invocation else {}),
    }


def write_study_outputs(options: StudyOptions, command: str, rows: Sequence[Mapping[str, Any]],
                        invocation: Mapping[str, str]) -> Path:
    """Everything the study derives from its rows: cells.csv, vs_model.csv, summary.json under ``options.out``,
    the figures and the page (the cells: those of ``options.cells`` with flights among the rows)."""
    groups = _group_rows(rows)
    cells = tuple(c for c in options.cells if (c.label, c.preset, c.period_s) in groups)
    cell_rows, source_rows = aggregate(rows, cells)
    write_csv(cell_rows, options.out / "cells.csv")
    write_csv(source_rows, options.out / "vs_model.csv")
    figure_dir = options.page.parent / FIGURE_SUBDIR
    figures = {"RMSE vs model mismatch": mismatch_figure(rows, cells, figure_dir / "error_vs_mismatch.png"),
               "tracking RMSE vs mass mismatch per preset and period":
                   mass_figure(rows, cells, figure_dir / "mass_mismatch.png"),
               "disturbances": disturbance_figure(rows, cells, figure_dir / "disturbances.png")}
    settings = flown_settings(cells, rows, invocation)
    page = write_page(command, options.page, cells, cell_rows, source_rows, settings, figures)
    (options.out / "summary.json").write_text(json.dumps({"settings": settings, "cells": cell_rows,
                                                         "vs_model": source_rows}, indent=1, default=float))
    if options.readme is not None:
        from ea_analysis.prose import indi_summary, write_block

        link = os.path.relpath(options.page.resolve(), options.readme.resolve().parent)
        write_block(options.readme, options.page.stem,
                    indi_summary(link, "./scripts/study.py", rows, cell_rows, source_rows))
    return page


def rebuild_pages(options: StudyOptions, command: str, runs_csv: Path | None = None, say: Printer = print) -> int:
    """The page, its figures, cells.csv and vs_model.csv again from a committed ``runs.csv`` (default
    ``<options.out>/runs.csv``), flying nothing; the facts of the invocation that flew the runs
    (:data:`INVOCATION_SETTINGS`) from the ``summary.json`` beside it."""
    loaded = rebuild_source("study", runs_csv or options.out / "runs.csv", options.readme, options.page, say)
    if loaded is None:
        return 2
    source, rows, invocation = loaded
    options.out.mkdir(parents=True, exist_ok=True)
    write_study_outputs(options, command, rows, invocation)
    say(f"rebuilt {options.page}, {options.out / 'cells.csv'}, {options.out / 'vs_model.csv'} from {source} "
        f"({len(rows)} runs), flying nothing")
    return 0
