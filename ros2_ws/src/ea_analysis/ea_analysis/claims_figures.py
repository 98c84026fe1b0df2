"""The figures of docs/claims.md (matplotlib, Agg): the paper's empty figures redrawn from our flights, and the
claims' numbers where people would rather look than read (ROS-free).

Two kinds: :func:`record_figures` draws from the flight records of the claims' flights (trajectories, states,
error norms, inputs, inertial norms, load factor, tube) and is only called where the records are (the command
that flies them); :func:`csv_figures` draws from the committed CSVs alone (separation, EA's effect, awareness,
dead reckoning between fixes) and is redrawn by every rebuild. Colours: baseline brown, EA green (the paper's),
reference black dashed, estimate orange.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from ea_flight.record import FlightRecord
from ea_model.reference_state import SETPOINT_POSITION
from ea_model.state import POS, RATE
from matplotlib.figure import Figure

from ea_analysis.claims_record import SKIP_S, tube_of
from ea_analysis.claims_signals import error_signals, level_turn_load_factor, load_series
from ea_analysis.claims_verdicts import (
    MAIN_PRESET,
    MODES,
    SEPARATION_BAND,
    ClaimsData,
    Row,
    lemniscates,
    number,
    paper_improvement,
    select,
    separation_cells,
    text,
)
from ea_analysis.metrics import euler_state12, setpoint_state12
from ea_analysis.plotting import MODE_COLOURS, input_limits
from ea_analysis.scoring import flight_configuration
from ea_analysis.statistics import mean_interval

PRESETS = ("paper_text", "paper_code", "paper_code_literal")
SUB_PERIODS = (30.0, 20.0, 15.0, 10.0)
ESTIMATE_COLOUR = "#ff7f0e"
TRUTH_COLOUR = "#1f77b4"
RATE_COLOURS = {10.0: "#1f77b4", 5.0: "#2ca02c", 2.0: "#ff7f0e", 1.0: "#d62728"}
RECORD_FIGURES = ("lemni_1.png", "states_1.png", "lemni_sub.png", "comp_est.png", "comp_ctrl.png", "inertial.png",
                  "load.png", "tube.png")
"""The figures drawn from records (kept as drawn when a rebuild has no records)."""
CSV_FIGURES = ("separation.png", "rmse_effect.png", "awareness.png", "update_ratio.png")
"""The figures drawn from the committed CSVs (redrawn by every rebuild)."""


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _name(preset: str, period: float, mode: str, seed: int = 0) -> str:
    """The run name of a plain lemniscate flight (``ea_experiments.sweep.Job.name``)."""
    return f"{preset}/lemniscate/T{period:g}/{mode}/seed{seed}"


# ------------------------------------------------------------------------------------ from records


def lemni_1_figure(records: Mapping[str, FlightRecord], path: Path) -> Path | None:
    """fig:lemni_1: truth, estimate and reference at T = 46.3 s, baseline, seed 0, one row per preset (x–y and
    x–z)."""
    chosen = [(p, records[_name(p, 46.3, "baseline")]) for p in PRESETS if _name(p, 46.3, "baseline") in records]
    if not chosen:
        return None
    fig, axes = plt.subplots(len(chosen), 2, figsize=(10, 3.4 * len(chosen)), dpi=100, squeeze=False)
    for row, (preset, record) in enumerate(chosen):
        truth, estimate, reference = record.x_true[:, POS], record.x_hat[:, POS], record.setpoint[:, SETPOINT_POSITION]
        for col, (a, b) in enumerate(((0, 1), (0, 2))):
            ax = axes[row, col]
            ax.plot(reference[:, a], reference[:, b], "k--", linewidth=1, label="reference")
            ax.plot(truth[:, a], truth[:, b], color=TRUTH_COLOUR, linewidth=1, label="truth")
            ax.plot(estimate[:, a], estimate[:, b], color=ESTIMATE_COLOUR, linewidth=0.6, alpha=0.8,
                    label="estimate")
            ax.set_xlabel("x [m]")
            ax.set_ylabel("yz"[col] + " [m]")
            ax.set_title(f"{preset}, T = 46.3 s, baseline" + (f" (stopped: {record.stopped_reason[:40]}…)"
                                                              if record.stopped_reason else ""), fontsize=8)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)


def states_1_figure(records: Mapping[str, FlightRecord], path: Path) -> Path | None:
    """fig:states_1: the 12 states (ξ, v^B, Θ, ω^B) of paper_text at T = 46.3 s, baseline: truth, estimate,
    reference."""
    name = _name(MAIN_PRESET, 46.3, "baseline")
    if name not in records:
        return None
    record = records[name]
    truth, estimate, reference = (euler_state12(record.x_true), euler_state12(record.x_hat),
                                  setpoint_state12(record.setpoint))
    labels = ("x [m]", "y [m]", "z [m]", "v_x^B [m/s]", "v_y^B [m/s]", "v_z^B [m/s]", "φ [°]", "θ [°]", "ψ [°]",
              "ω_x [rad/s]", "ω_y [rad/s]", "ω_z [rad/s]")
    fig, axes = plt.subplots(4, 3, figsize=(12, 9), dpi=100, sharex=True)
    for i, ax in enumerate(axes.T.flat):
        scale = math.degrees(1.0) if 6 <= i < 9 else 1.0
        ax.plot(record.time, reference[:, i] * scale, "k--", linewidth=0.8)
        ax.plot(record.time, truth[:, i] * scale, color=TRUTH_COLOUR, linewidth=0.8)
        ax.plot(record.time, estimate[:, i] * scale, color=ESTIMATE_COLOUR, linewidth=0.5, alpha=0.7)
        ax.set_ylabel(labels[i], fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{MAIN_PRESET}, T = 46.3 s, baseline, seed 0: truth (blue), estimate (orange), reference (dashed)",
                 fontsize=10)
    return _save(fig, path)


def lemni_sub_figure(records: Mapping[str, FlightRecord], path: Path) -> Path | None:
    """fig:lemni_sub: reference, baseline and EA (truth, x–y) at T = 30, 20, 15, 10 s, one row per preset."""
    presets = [p for p in PRESETS if all(_name(p, t, m) in records for t in SUB_PERIODS for m in MODES)]
    if not presets:
        return None
    fig, axes = plt.subplots(len(presets), len(SUB_PERIODS), figsize=(14, 3.3 * len(presets)), dpi=100,
                             squeeze=False)
    for row, preset in enumerate(presets):
        for col, period in enumerate(SUB_PERIODS):
            ax = axes[row, col]
            reference = records[_name(preset, period, "baseline")].setpoint[:, SETPOINT_POSITION]
            ax.plot(reference[:, 0], reference[:, 1], "k--", linewidth=1)
            for mode in MODES:
                truth = records[_name(preset, period, mode)].x_true[:, POS]
                ax.plot(truth[:, 0], truth[:, 1], color=MODE_COLOURS[mode], linewidth=0.9, label=mode)
            ax.set_title(f"{preset}, T = {period:g} s", fontsize=8)
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("reference (dashed), baseline (brown), EA (green): true x–y, seed 0", fontsize=10)
    return _save(fig, path)


def comp_est_figure(records: Mapping[str, FlightRecord], path: Path) -> Path | None:
    """fig:comp_est_0/1/2: ‖x̃_ξ‖ (left) and ‖ε̂_ξ‖, ‖ε_ξ‖ (right) over time, paper_text at T = 46.3, 30, 10 s."""
    periods = [t for t in (46.3, 30.0, 10.0) if all(_name(MAIN_PRESET, t, m) in records for m in MODES)]
    if not periods:
        return None
    fig, axes = plt.subplots(len(periods), 2, figsize=(12, 3.2 * len(periods)), dpi=100, squeeze=False)
    for row, period in enumerate(periods):
        for mode in MODES:
            record = records[_name(MAIN_PRESET, period, mode)]
            signals = error_signals(record)
            colour = MODE_COLOURS[mode]
            axes[row, 0].plot(record.time, np.linalg.norm(signals.est_pos, axis=1), color=colour, linewidth=0.7,
                              label=mode)
            axes[row, 1].plot(record.time, np.linalg.norm(signals.perceived_pos, axis=1), color=colour,
                              linewidth=0.7, label=f"{mode} ‖ε̂‖")
            axes[row, 1].plot(record.time, np.linalg.norm(signals.trk_pos, axis=1), color=colour, linewidth=0.7,
                              linestyle=":", label=f"{mode} ‖ε‖ (true)")
        axes[row, 0].set_ylabel(f"T = {period:g} s\n‖x̃_ξ‖ [m]")
        axes[row, 1].set_ylabel("‖ε̂_ξ‖, ‖ε_ξ‖ [m]")
        for ax in axes[row]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[0, 1].legend(fontsize=7, ncol=2)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{MAIN_PRESET}, seed 0: estimation error (left), perceived and true tracking error (right)",
                 fontsize=10)
    return _save(fig, path)


def comp_ctrl_figure(records: Mapping[str, FlightRecord], path: Path) -> Path | None:
    """fig:comp_ctrl_1/2: the four commanded inputs with their limits, paper_text at T = 30 s and 10 s."""
    periods = [t for t in (30.0, 10.0) if all(_name(MAIN_PRESET, t, m) in records for m in MODES)]
    if not periods:
        return None
    config, _, _ = flight_configuration(records[_name(MAIN_PRESET, periods[0], "baseline")])
    limits = input_limits(config.vehicle)
    labels = ("u_z [N]", "τ_x [N m]", "τ_y [N m]", "τ_z [N m]")
    fig, axes = plt.subplots(4, len(periods), figsize=(6 * len(periods), 9), dpi=100, squeeze=False, sharex="col")
    for col, period in enumerate(periods):
        for mode in MODES:
            record = records[_name(MAIN_PRESET, period, mode)]
            for i in range(4):
                axes[i, col].plot(record.time, record.u_cmd[:, i], color=MODE_COLOURS[mode], linewidth=0.6,
                                  label=mode)
        for i in range(4):
            for level in limits[i]:
                axes[i, col].axhline(level, color="0.4", linestyle="--", linewidth=0.8)
            axes[i, col].set_ylabel(labels[i])
            axes[i, col].grid(alpha=0.3)
        axes[0, col].set_title(f"{MAIN_PRESET}, T = {period:g} s, seed 0 (limits dashed)", fontsize=9)
        axes[-1, col].set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7)
    return _save(fig, path)


def _speed_records(records: Mapping[str, FlightRecord], rows: Sequence[Row]) -> list[tuple[float, FlightRecord]]:
    """(mean speed, record) of the flights at the fig:inertial speeds, slowest first."""
    chosen = [(number(r, "mean_speed_mps"), records[text(r, "name")]) for r in rows
              if text(r, "label").startswith("speed") and text(r, "name") in records]
    return sorted(chosen, key=lambda c: c[0])


def inertial_figure(records: Mapping[str, FlightRecord], rows: Sequence[Row], path: Path) -> Path | None:
    """fig:inertial: the specific-force norm (top) and body-rate norm (bottom) at the mean speeds 2, 5, 8 m/s."""
    chosen = _speed_records(records, rows)
    if not chosen:
        return None
    colours = ("#1f77b4", "#2ca02c", "#d62728")
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), dpi=100, sharex=True)
    for (speed, record), colour in zip(chosen, colours, strict=False):
        config, _, _ = flight_configuration(record)
        _, load = load_series(record, config.vehicle)
        keep = np.all(np.isfinite(record.u_act), axis=1)
        label = f"{speed:.1f} m/s" + (" (stopped)" if record.stopped_reason else "")
        axes[0].plot(record.time[keep], load * config.vehicle.gravity, color=colour, linewidth=0.8, label=label)
        axes[1].plot(record.time, np.linalg.norm(record.x_true[:, RATE], axis=1), color=colour, linewidth=0.8)
    axes[0].set_ylabel("‖f‖ = ‖n̄‖ g [m/s²]")
    axes[1].set_ylabel("‖ω^B‖ [rad/s]")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{MAIN_PRESET}, baseline, seed 0, one lemniscate cycle at each mean speed (true state)", fontsize=10)
    return _save(fig, path)


def load_figure(records: Mapping[str, FlightRecord], rows: Sequence[Row], path: Path) -> Path | None:
    """fig:load: ‖n̄‖ against the reference's centripetal acceleration for the paper_text baseline flights of seed
    0, the level-turn closed form and the paper's envelope (1.5 commercial, 2.3 tactical)."""
    names = [text(r, "name") for r in rows if text(r, "preset") == MAIN_PRESET and text(r, "mode") == "baseline"
             and text(r, "reference") == "lemniscate" and number(r, "seed") == 0.0
             and (text(r, "label") == "" or text(r, "label").startswith("speed")) and text(r, "name") in records]
    if not names:
        return None
    fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
    peak = 0.0
    for name in sorted(names, key=lambda n: -len(records[n])):
        record = records[name]
        config, _, _ = flight_configuration(record)
        centripetal, load = load_series(record, config.vehicle)
        ax.plot(centripetal[::20], load[::20], ".", markersize=1.5, alpha=0.5, label=name.split("/lemniscate/")[-1]
                .split("/")[0] + (" (stopped)" if record.stopped_reason else ""))
        peak = max(peak, float(np.max(centripetal)))
    grid = np.linspace(0.0, max(peak, 1.0), 100)
    ax.plot(grid, level_turn_load_factor(grid, 9.81), "k-", linewidth=1.2, label="√(1 + (a_c/g)²)")
    ax.axhspan(0.0, 1.5, color="#2ca02c", alpha=0.08, linewidth=0)
    ax.axhspan(1.5, 2.3, color="#ffd700", alpha=0.12, linewidth=0)
    ax.axhline(1.5, color="#2ca02c", linestyle="--", linewidth=0.8)
    ax.axhline(2.3, color="#b8860b", linestyle="--", linewidth=0.8)
    ax.set_xlabel("centripetal acceleration of the reference a_c [m/s²]")
    ax.set_ylabel("load factor ‖n̄‖ [g]")
    ax.set_title(f"{MAIN_PRESET}, baseline, seed 0 (every 20th step; envelope: ≲ 1.5 commercial, ≲ 2.3 tactical)",
                 fontsize=9)
    ax.legend(fontsize=7, markerscale=6)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def tube_figure(records: Mapping[str, FlightRecord], path: Path) -> Path | None:
    """fig:stab / fig:phase: ‖ε̂‖, ‖x̃‖ (the tube's inner boundary) and γ (its outer one) over time, paper_text
    T = 10 s, seed 0, baseline and EA."""
    chosen = [(m, records[_name(MAIN_PRESET, 10.0, m)]) for m in MODES if _name(MAIN_PRESET, 10.0, m) in records]
    if not chosen:
        return None
    fig, axes = plt.subplots(len(chosen), 1, figsize=(11, 3.4 * len(chosen)), dpi=100, squeeze=False, sharex=True)
    for ax, (mode, record) in zip(axes[:, 0], chosen, strict=True):
        config, _, _ = flight_configuration(record)
        found = tube_of(record, config)
        if found is None:
            continue
        numbers, series = found
        ax.fill_between(series.time, series.est, np.maximum(series.est, series.gamma), color="#ffd700", alpha=0.2,
                        linewidth=0, label="the tube ‖x̃‖ ≤ ‖ε̂‖ ≤ γ")
        ax.plot(series.time, series.est, color="#b8860b", linewidth=0.8, label="‖x̃‖ (inner boundary)")
        ax.plot(series.time, series.gamma, color="#2ca02c", linewidth=0.8, label="γ (outer, fitted μ, d)")
        ax.plot(series.time, series.perceived, color="#d62728", linewidth=0.8, label="‖ε̂‖ (perceived)")
        ax.set_yscale("log")
        ax.set_ylabel("[m, m/s]")
        ax.set_title(f"{MAIN_PRESET}, T = 10 s, {mode}, seed 0: inside the tube {100 * numbers['inside_tube']:.0f} % "
                     f"of the steps, ‖x̃‖ ≤ ‖ε̂‖ {100 * numbers['inner_bound_holds']:.0f} % (after {SKIP_S:g} s)",
                     fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("t [s]")
    return _save(fig, path)


def record_figures(records: Mapping[str, FlightRecord], rows: Sequence[Row], figure_dir: Path) -> dict[str, Path]:
    """Every figure drawn from records (:data:`RECORD_FIGURES`) that the records allow: {file name: path}."""
    drawn = {
        "lemni_1.png": lemni_1_figure(records, figure_dir / "lemni_1.png"),
        "states_1.png": states_1_figure(records, figure_dir / "states_1.png"),
        "lemni_sub.png": lemni_sub_figure(records, figure_dir / "lemni_sub.png"),
        "comp_est.png": comp_est_figure(records, figure_dir / "comp_est.png"),
        "comp_ctrl.png": comp_ctrl_figure(records, figure_dir / "comp_ctrl.png"),
        "inertial.png": inertial_figure(records, rows, figure_dir / "inertial.png"),
        "load.png": load_figure(records, rows, figure_dir / "load.png"),
        "tube.png": tube_figure(records, figure_dir / "tube.png"),
    }
    return {name: path for name, path in drawn.items() if path is not None}


# ------------------------------------------------------------------------------------ from the CSVs


def separation_figure(data: ClaimsData, path: Path) -> Path:
    """The separation ratio against the mean speed (committed sweep) and against the fix rate (claims' flights),
    mean and 95 % interval, with the band [0.9, 1.1]."""
    periods, rates = separation_cells(data)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5), dpi=100)
    styles = {"paper_text": "-", "paper_code": "--", "paper_code_literal": ":"}
    speeds = {f"`{a.preset}` T = {a.period_s:g} s": a.mean_speed_mps for a in data.sweep_aggregates}
    for preset in PRESETS:
        for mode in MODES:
            cells = sorted((c for c in periods if c.where.startswith(f"`{preset}`") and c.mode == mode),
                           key=lambda c: speeds.get(c.where, 0.0))
            if not cells:
                continue
            x = [speeds.get(c.where, math.nan) for c in cells]
            axes[0].errorbar(x, [c.ratio.mean for c in cells], yerr=[[c.ratio.mean - c.ratio.low for c in cells],
                                                                     [c.ratio.high - c.ratio.mean for c in cells]],
                             color=MODE_COLOURS[mode], linestyle=styles[preset], marker="o", markersize=3, capsize=3,
                             label=f"{preset} {mode}")
    for mode in MODES:
        cells = [c for c in rates if c.mode == mode and c.runs]
        x = [float(c.where.split("fixes at ")[1].split(" Hz")[0]) for c in cells]
        axes[1].errorbar(x, [c.ratio.mean for c in cells], yerr=[[c.ratio.mean - c.ratio.low for c in cells],
                                                                 [c.ratio.high - c.ratio.mean for c in cells]],
                         color=MODE_COLOURS[mode], marker="o", capsize=3, label=f"paper_text T = 10 s {mode}")
    for ax in axes:
        ax.axhspan(*SEPARATION_BAND, color="0.85", alpha=0.5, linewidth=0, label="[0.9, 1.1]")
        ax.axhline(1.0, color="0.3", linewidth=0.8)
        ax.set_ylabel("‖ε‖² / (‖ε̂‖² + ‖x̃‖²)")
        ax.grid(alpha=0.3)
    axes[0].set_xlabel("mean speed flown [m/s] (T = 46.3 → 10 s)")
    axes[1].set_xlabel("position-fix rate [Hz]")
    axes[1].set_xscale("log")
    axes[0].legend(fontsize=6, ncol=2)
    axes[1].legend(fontsize=7)
    fig.suptitle("separation test: 1 = the true error is the perceived error plus an uncorrelated estimation error "
                 "(mean, 95 % CI)", fontsize=10)
    return _save(fig, path)


def rmse_effect_figure(data: ClaimsData, path: Path) -> Path:
    """EA's effect on the true tracking RMSE in the paper's form (bootstrap 95 %) against the mean speed, per preset,
    beside the paper's own improvement of Table t:err_1."""
    fig, ax = plt.subplots(figsize=(9, 5), dpi=100)
    markers = {"paper_text": "o", "paper_code": "s", "paper_code_literal": "^"}
    for preset in PRESETS:
        entries = sorted((a for a in data.sweep_aggregates if a.preset == preset and a.effect("trk_pos_rmse_m")),
                         key=lambda a: a.mean_speed_mps)
        effects = [a.effect("trk_pos_rmse_m") for a in entries]
        x = [a.mean_speed_mps for a in entries]
        y = [e.paper.mean for e in effects if e is not None]
        low = [e.paper.mean - e.paper.low for e in effects if e is not None]
        high = [e.paper.high - e.paper.mean for e in effects if e is not None]
        ax.errorbar(x, y, yerr=[low, high], marker=markers[preset], capsize=3, label=f"ours, {preset}")
    entries = sorted((a for a in data.sweep_aggregates if a.preset == MAIN_PRESET), key=lambda a: a.mean_speed_mps)
    paper = [(a.mean_speed_mps, paper_improvement(a.period_s, "trk_pos_rmse_m")) for a in entries]
    ax.plot([p[0] for p in paper if p[1] is not None], [p[1] for p in paper if p[1] is not None], "k*--",
            markersize=10, label="the paper (Table t:err_1, at our paper_text speeds)")
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    ax.set_xlabel("mean speed flown [m/s] (T = 46.3 → 10 s)")
    ax.set_ylabel("EA's effect on the tracking RMSE, 100 (b̄ − ē) / b̄ [%]")
    ax.set_title("positive = EA better; our paired bootstrap 95 % intervals over 20 seeds", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def awareness_figure(data: ClaimsData, path: Path) -> Path:
    """1 − det Σ̄ against speed: hover (claims' flights), the committed lemniscates (mean over the flight) and the
    lateral steps (largest dip), mean and 95 % interval, per preset (log scale)."""
    fig, ax = plt.subplots(figsize=(9, 5), dpi=100)
    markers = {"paper_text": "o", "paper_code": "s", "paper_code_literal": "^"}
    colours = {"paper_text": "#1f77b4", "paper_code": "#ff7f0e", "paper_code_literal": "#9467bd"}
    styles = {"baseline": "--", "ea": "-"}
    for preset in PRESETS:
        for mode in MODES:
            points = []
            hover = [r for r in data.flights if text(r, "label") == "hover" and text(r, "preset") == preset
                     and text(r, "mode") == mode]
            if hover:
                points.append((0.0, mean_interval([number(r, "one_minus_det_max") for r in hover])))
            for entry in (a for a in data.sweep_aggregates if a.preset == preset):
                group = lemniscates(data.sweep, preset, entry.period_s, mode)
                points.append((entry.mean_speed_mps,
                               mean_interval([number(r, "one_minus_det_sigma_mean") for r in group])))
            points.sort(key=lambda p: p[0])
            if points:
                ax.errorbar([p[0] for p in points], [max(p[1].mean, 1e-12) for p in points],
                            yerr=[[p[1].mean - max(p[1].low, 1e-12) for p in points],
                                  [p[1].high - p[1].mean for p in points]], color=colours[preset],
                            marker=markers[preset], linestyle=styles[mode], capsize=2, markersize=4,
                            label=f"{preset} {mode}: hover, lemniscates (mean)")
            steps = sorted({number(r, "value") for r in data.sweep if text(r, "reference") == "lateral_step"})
            dips = [(v, mean_interval([number(r, "one_minus_det_sigma_max") for r in
                                       select(data.sweep, preset=preset, reference="lateral_step", value=v,
                                              mode=mode)])) for v in steps]
            dips = [d for d in dips if d[1].n]
            if dips:
                ax.plot([d[0] for d in dips], [max(d[1].mean, 1e-12) for d in dips], color=colours[preset],
                        marker=markers[preset], linestyle=":", markersize=7 if mode == "baseline" else 4,
                        fillstyle="none" if mode == "baseline" else "full",
                        label=f"{preset} {mode}: lateral steps (max)")
    ax.set_yscale("log")
    ax.set_xlabel("speed [m/s] (hover 0; lemniscate mean speed; lateral step v_y)")
    ax.set_ylabel("1 − det Σ̄  (0 at Σ̄ = I)")
    ax.set_title("awareness: det Σ̄ ≤ 1, = 1 only at Σ̄ = I, so no correlation means 1 − det Σ̄ → 0 "
                 "(baseline dashed / open, EA solid / filled)", fontsize=9)
    ax.legend(fontsize=6, ncol=2)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def update_ratio_figure(data: ClaimsData, path: Path) -> Path:
    """fig:update_ratio: RMS ‖x̃_ξ‖, the filter's predicted std and the textbook growth against the time since the
    last fix (top), and |u_ψ| (bottom), per fix rate, baseline, averaged over the seeds' bins."""
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), dpi=100, sharex=True)
    rates = sorted({number(r, "rate_hz") for r in data.bins}, reverse=True)
    for rate in rates:
        bins = [b for b in data.bins if number(b, "rate_hz") == rate and text(b, "mode") == "baseline"
                and number(b, "period_s") == 10.0 and text(b, "preset") == MAIN_PRESET]
        if not bins:
            continue
        taus = sorted({number(b, "tau_s") for b in bins})
        colour = RATE_COLOURS.get(rate, "0.3")

        def curve(key: str, chosen: Sequence[Row] = bins, at: Sequence[float] = taus) -> list[float]:
            return [float(np.mean([number(b, key) for b in chosen if number(b, "tau_s") == t])) for t in at]

        axes[0].plot(taus, curve("est_rms_m"), color=colour, marker="o", markersize=3, label=f"{rate:g} Hz: RMS ‖x̃_ξ‖")
        axes[0].plot(taus, curve("predicted_std_m"), color=colour, linestyle="--", linewidth=1,
                     label=f"{rate:g} Hz: filter √tr P_ξ")
        axes[0].plot(taus, curve("textbook_std_m"), color=colour, linestyle=":", linewidth=1,
                     label=f"{rate:g} Hz: textbook √(P_ξ(0) + P_v(0) τ² + q τ³/3)")
        axes[1].plot(taus, curve("yaw_input_mean_nm"), color=colour, marker="o", markersize=3, label=f"{rate:g} Hz")
    axes[0].set_ylabel("position error / std [m]")
    axes[1].set_ylabel("mean |u_ψ| = |τ_z| [N m]")
    axes[1].set_xlabel("time since the last position fix τ [s]")
    axes[0].set_xscale("log")
    axes[0].legend(fontsize=6, ncol=2)
    axes[1].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{MAIN_PRESET}, T = 10 s, baseline, bins of the fix interval averaged over the seeds", fontsize=10)
    return _save(fig, path)


def csv_figures(data: ClaimsData, figure_dir: Path) -> dict[str, Path]:
    """Every figure drawn from the committed CSVs (:data:`CSV_FIGURES`): {file name: path}."""
    out = {"separation.png": separation_figure(data, figure_dir / "separation.png"),
           "rmse_effect.png": rmse_effect_figure(data, figure_dir / "rmse_effect.png"),
           "awareness.png": awareness_figure(data, figure_dir / "awareness.png")}
    if data.bins:
        out["update_ratio.png"] = update_ratio_figure(data, figure_dir / "update_ratio.png")
    return out

