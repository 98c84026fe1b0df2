"""docs/frequency.md: the frozen-time frequency study (:mod:`ea_analysis.frequency`) beside the paper's Table t:err_2.

:func:`write_frequency_page` runs the study over presets × laws × speeds, draws the root-locus and
MIMO Bode figures and writes the Markdown page, stamped with the exact command and the git revision
(:mod:`ea_bag.provenance`). Every number on the page is computed here; nothing is hand-edited.
"""

from __future__ import annotations

import csv
import math
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TypedDict

import matplotlib

matplotlib.use("Agg")
import matplotlib.cm
import matplotlib.colors
import matplotlib.pyplot as plt
import numpy as np
from ea_bag.provenance import stamp
from ea_flight.flight_config import flight_config

from ea_analysis import frequency as fr

PAPER_TABLE = "table_frequency_metrics.csv"
"""The paper's Table t:err_2, shipped as package data of ea_model (``ea_model/data``)."""
COLUMNS = ("dc_gain_db", "cutoff_rad_s", "time_constant_s", "gain_crossover_rad_s", "phase_margin_deg",
           "phase_crossover_rad_s", "gain_margin_db")
HEAD = ("DC [dB]", "ω_c [rad/s]", "τ [s]", "ω_gc [rad/s]", "PM [°]", "ω_pc [rad/s]", "GM [dB]")
DEFAULT_PRESETS = ("paper_text", "paper_code")
DEFAULT_LAWS = ("lqr", "flatness")
PAGE_NAME = "frequency.md"
FIGURE_SUBDIR = Path("figures") / "frequency"
BODE_POINTS = 800
STATE_NAMES = ("ξx", "ξy", "ξz", "vx", "vy", "vz", "θx", "θy", "θz", "ωx", "ωy", "ωz", "u_T", "u_τx", "u_τy", "u_τz")

Key = tuple[str, str, float]  # (preset, law, speed)


class ChannelMetricsRow(TypedDict):
    """One row of the page's metric tables (and of ``scripts/freq.py --json``): one loop channel of one
    (preset, law) at one of the paper's velocities, with its frequency-domain metrics (:data:`COLUMNS`) in
    both modes."""

    preset: str
    law: str
    velocity: float
    channel: str
    baseline: dict[str, float]
    ea: dict[str, float]


@dataclass
class FrequencyPage:
    """What :func:`write_frequency_page` produced."""

    page: Path
    figures: list[Path]
    table: list[ChannelMetricsRow]  # one row per (preset, law, paper velocity, channel)
    results: dict[Key, fr.PointResult] = field(repr=False)
    elapsed_s: float


def default_velocities() -> list[float]:
    """15 speeds evenly over [2, 16] m/s plus the paper's four (2, 6.67, 11.3, 16)."""
    return sorted(set(np.round(np.linspace(2.0, 16.0, 15), 6)) | set(fr.PAPER_VELOCITIES))


def paper_table() -> dict[tuple[float, str], dict[str, float]]:
    """{(forward velocity, controller): {column: value}} of the paper's Table t:err_2."""
    text = resources.files("ea_model").joinpath("data", PAPER_TABLE).read_text()
    rows = {}
    for row in csv.DictReader(line for line in text.splitlines() if not line.startswith("#")):
        rows[(float(row["forward_velocity_mps"]), row["controller"])] = {c: float(row[c]) for c in COLUMNS}
    return rows


def fmt(x: float | None) -> str:
    """Three significant digits (one decimal from 100 on); – for missing/NaN, ∞ for infinite."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.1f}"


def rel(a: float, b: float) -> str:
    """Relative change of a against b in percent, signed; – when undefined."""
    if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return "–"
    return f"{100.0 * (a - b) / abs(b):+.2f} %"


def run_study(presets: Sequence[str], laws: Sequence[str], velocities: Sequence[float],
              turn_rate: float) -> dict[Key, fr.PointResult]:
    """:func:`ea_analysis.frequency.analyze_point` for every (preset, law, speed), in that order."""
    results = {}
    for preset in presets:
        flight = flight_config(preset)
        omega = fr.default_omega(fr.control_period(flight.settings.dt, flight.controller))
        for law in laws:
            for v in velocities:
                results[(preset, law, v)] = fr.analyze_point(flight, law, v, turn_rate, omega)
    return results


def operating_point_lines(results: Mapping[Key, fr.PointResult]) -> list[str]:
    """The 'Operating points' table (paper velocities only)."""
    lines = ["## Operating points", "",
             "| preset | law | V [m/s] | bank [°] | pitch [°] | trim residual | CL fixed-point residual | "
             "CL offset ‖δξ‖ [m] | saturated | max|offdiag Σ̄| | max|λ(A_cl)| baseline | EA |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for (preset, law, v), r in results.items():
        if v not in fr.PAPER_VELOCITIES:
            continue
        lines.append(f"| {preset} | {law} | {v:g} | {r.bank_deg:.2f} | {r.pitch_deg:.2f} | {r.trim_residual:.1e} | "
                     f"{r.equilibrium_residual:.1e} | {np.linalg.norm(r.equilibrium_offset[0:3]):.3f} | "
                     f"{r.saturated} | {r.max_offdiag_correlation:.3f} | "
                     f"{np.max(np.abs(r.systems['baseline'].poles)):.5f} | "
                     f"{np.max(np.abs(r.systems['ea'].poles)):.5f} |")
    lines.append("")
    return lines


def metric_table_lines(results: Mapping[Key, fr.PointResult], preset: str, law: str,
                       paper: Mapping[tuple[float, str], Mapping[str, float]],
                       table: list[ChannelMetricsRow]) -> list[str]:
    """One 'Table' section: paper rows and ours per channel at the paper's velocities; appends to ``table``."""
    lines = [f"## Table: preset `{preset}`, law `{law}`", "",
             "Rows per velocity: paper baseline / paper EA, then ours per channel (baseline, EA, "
             "relative change EA vs baseline).", "",
             "| V | source | channel | " + " | ".join(HEAD) + " |", "|---" * (3 + len(HEAD)) + "|"]
    for v in fr.PAPER_VELOCITIES:
        if (preset, law, v) not in results:
            continue
        for mode in ("baseline", "ea"):
            pr = paper.get((v, mode))
            if pr:
                lines.append(f"| {v:g} | paper {mode} | (lumped) | " + " | ".join(fmt(pr[c]) for c in COLUMNS) + " |")
        r = results[(preset, law, v)]
        for ch in fr.CHANNELS:
            b = r.metrics["baseline"][ch].as_dict()
            e = r.metrics["ea"][ch].as_dict()
            label = fr.CHANNEL_LABELS[ch]
            lines.append(f"| {v:g} | ours baseline | {label} | " + " | ".join(fmt(b[c]) for c in COLUMNS) + " |")
            lines.append(f"| {v:g} | ours EA | {label} | " + " | ".join(fmt(e[c]) for c in COLUMNS) + " |")
            lines.append(f"| {v:g} | EA vs baseline | {label} | " + " | ".join(rel(e[c], b[c]) for c in COLUMNS) + " |")
            table.append(ChannelMetricsRow(preset=preset, law=law, velocity=v, channel=ch, baseline=b, ea=e))
    lines.append("")
    return lines


def root_locus_figure(results: Mapping[Key, fr.PointResult], preset: str, law: str, velocities: Sequence[float],
                      path: Path) -> Path:
    """Continuous-equivalent CL poles s = ln z / dt of every speed, baseline □ and EA ×, two zoom levels."""
    cmap = plt.get_cmap("coolwarm")
    norm = matplotlib.colors.Normalize(min(velocities), max(velocities))
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, lim in zip(axes, ((-40.0, 5.0, 40.0), (-400.0, 60.0, 1000.0)), strict=True):
        for v in velocities:
            r = results[(preset, law, v)]
            for mode, marker in (("baseline", "s"), ("ea", "x")):
                s = r.systems[mode].continuous_poles
                ax.scatter(s.real, s.imag, marker=marker, color=cmap(norm(v)), s=22,
                           facecolors="none" if marker == "s" else None)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlim(lim[0], lim[1])
        ax.set_ylim(-lim[2], lim[2])
        ax.set_xlabel("Re s [1/s]")
        ax.set_ylabel("Im s [rad/s]")
        ax.grid(alpha=0.3)
    axes[0].set_title("low/medium frequency (s = ln z / dt)")
    axes[1].set_title("wide view")
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap=cmap), ax=axes, label="V [m/s]")
    fig.suptitle(f"CL poles, {preset}, {law}: baseline □, EA ×")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def bode_figure(results: Mapping[Key, fr.PointResult], preset: str, law: str, velocities: Sequence[float],
                path: Path) -> Path:
    """σ_max and principal phase of T_i at the paper's velocities (baseline dashed, EA solid)."""
    cmap = plt.get_cmap("coolwarm")
    norm = matplotlib.colors.Normalize(min(velocities), max(velocities))
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for v in fr.PAPER_VELOCITIES:
        if (preset, law, v) not in results:
            continue
        r = results[(preset, law, v)]
        omega = fr.default_omega(r.systems["baseline"].dt, BODE_POINTS)
        for mode, style in (("baseline", "--"), ("ea", "-")):
            smax, phase = fr.mimo_bode(r.systems[mode], omega)
            a1.semilogx(omega, 20 * np.log10(smax), style, color=cmap(norm(v)), label=f"{v:g} m/s {mode}")
            a2.semilogx(omega, phase, style, color=cmap(norm(v)))
    a1.set_ylabel("σ_max(T_i) [dB]")
    a2.set_ylabel("principal phase [°]")
    a2.set_xlabel("ω [rad/s]")
    a1.legend(fontsize=7, ncol=2)
    a1.grid(alpha=0.3)
    a2.grid(alpha=0.3)
    fig.suptitle(f"Input complementary sensitivity, {preset}, {law} (baseline dashed, EA solid)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def findings(results: Mapping[Key, fr.PointResult], presets: Iterable[str], laws: Sequence[str]) -> list[str]:
    """Plain statements derived from the numbers: stability, Σ̄ couplings, pole shifts, the 16 m/s changes."""
    out = []
    for preset in presets:
        for law in laws:
            rs = [results[k] for k in results if k[0] == preset and k[1] == law]
            unstable = [r.speed for r in rs if np.max(np.abs(r.systems["baseline"].poles)) > 1.0 + 1e-9]
            marginal = [r.speed for r in rs if abs(np.max(np.abs(r.systems["baseline"].poles)) - 1.0) <= 1e-9]
            offd = max(r.max_offdiag_correlation for r in rs)
            d_pole = max(np.max(np.abs(np.sort_complex(r.systems["ea"].poles)
                                       - np.sort_complex(r.systems["baseline"].poles))) for r in rs)
            r16 = next((r for r in rs if r.speed == 16.0), None)
            out.append(f"* `{preset}` / `{law}`: baseline CL "
                       + (f"**unstable** (|λ| > 1) at V = {', '.join(f'{v:g}' for v in unstable)} m/s"
                          if unstable else ("marginal (|λ| = 1) at some V" if marginal else "Schur stable at every V"))
                       + f"; largest |off-diagonal Σ̄| over the sweep {offd:.3g}; largest pole shift EA vs "
                       f"baseline (sorted, discrete z) {d_pole:.2e}.")
            if unstable:
                r0 = next(r for r in rs if r.speed == unstable[-1])
                ev, vec = np.linalg.eig(r0.systems["baseline"].a_cl)
                k = int(np.argmax(np.abs(ev)))
                top = np.argsort(-np.abs(vec[:, k]))[:2]
                s_pole = np.log(complex(ev[k])) / r0.systems["baseline"].dt
                out.append(f"  Most unstable pole at {r0.speed:g} m/s: s = {s_pole.real:.1f} ± {abs(s_pole.imag):.1f}j "
                           f"1/s, eigenvector dominated by {', '.join(STATE_NAMES[i] for i in top)}.")
            if r16 is not None:
                b = r16.metrics["baseline"]
                e = r16.metrics["ea"]
                out.append("  At 16 m/s, EA vs baseline: " + "; ".join(
                    f"{fr.CHANNEL_LABELS[c]} ω_c {rel(e[c].cutoff_rad_s, b[c].cutoff_rad_s)}, "
                    f"PM {rel(e[c].phase_margin_deg, b[c].phase_margin_deg)}, "
                    f"GM {rel(e[c].gain_margin_db, b[c].gain_margin_db)}" for c in fr.CHANNELS) + ".")
    out += ["* Paper: DC gains of ≈ 28–30 dB. Ours: the channel complementary sensitivities T_jj have DC gain "
            "≈ 0 dB (tracking loops with integrating plants), so the paper's DC column cannot be a "
            "complementary sensitivity of this loop; its definition is not recoverable from the text.",
            "* Paper: EA improves bandwidth by up to 39.7 % and gain margin by up to 55 % at 16 m/s. Ours: "
            "see the relative-change rows; the EA effect here comes only through Σ̄ ≠ I in u_k = u_{k-1} + "
            "ĝ†(ν − Σ̄ ẋ̂). Where Σ̄ is nearly diagonal (paper_code: all states measured at 1 kHz) EA and "
            "baseline coincide to many digits; where Σ̄ has large off-diagonal entries (paper_text at speed, "
            "velocity estimated via drag and 10 Hz position) EA changes the loops, and not uniformly for the "
            "better: compare the numbers, not the paper's narrative.",
            "* The paper reports one row per velocity; we report per dominant channel, because the paper "
            "does not say which channel (or which MIMO reduction) its row is."]
    return out


def write_frequency_page(out_dir: Path | str, command: str, *, presets: Sequence[str] = DEFAULT_PRESETS,
                         laws: Sequence[str] = DEFAULT_LAWS, velocities: Sequence[float] | None = None,
                         turn_rate: float = fr.DEFAULT_TURN_RATE) -> FrequencyPage:
    """Run the study and write ``out_dir``/frequency.md with its figures under ``out_dir``/figures/frequency.

    ``command`` is the exact command line that asked for the page (it is printed in the stamp).
    ``velocities`` None: :func:`default_velocities`. Returns the page, the figures, the table rows
    (as ``scripts/freq.py --json`` prints them) and the run time.
    """
    start = time.time()
    out = Path(out_dir)
    figdir = out / FIGURE_SUBDIR
    figdir.mkdir(parents=True, exist_ok=True)
    speeds = default_velocities() if velocities is None else sorted({float(v) for v in velocities})
    with warnings.catch_warnings():  # python-control warns about frd extrapolation and discrete margins
        warnings.simplefilter("ignore")
        results = run_study(presets, laws, speeds, turn_rate)
        paper = paper_table()
        lines = ["# Frozen-time frequency-domain analysis (paper Table t:err_2)", "", stamp(command),
                 "Every number below is computed by `ea_analysis/frequency.py`.", ""]
        lines += [METHOD.format(turn_rate=turn_rate, vmin=min(speeds), vmax=max(speeds), n=len(speeds)), ""]
        lines += operating_point_lines(results)
        table: list[ChannelMetricsRow] = []
        for preset in presets:
            for law in laws:
                lines += metric_table_lines(results, preset, law, paper, table)
        figures = []
        for preset in presets:
            for law in laws:
                figures.append(root_locus_figure(results, preset, law, speeds,
                                                 figdir / f"root_locus_{preset}_{law}.png"))
                figures.append(bode_figure(results, preset, law, speeds, figdir / f"bode_{preset}_{law}.png"))
                locus = (FIGURE_SUBDIR / f"root_locus_{preset}_{law}.png").as_posix()
                bode = (FIGURE_SUBDIR / f"bode_{preset}_{law}.png").as_posix()
                lines += [f"![root locus {preset} {law}]({locus})", "", f"![bode {preset} {law}]({bode})", ""]
        lines += ["## What matches the paper and what does not", "", *findings(results, presets, laws), ""]
    elapsed = time.time() - start
    lines += [f"Run time of the analysis: {elapsed:.1f} s.", ""]
    page = out / PAGE_NAME
    page.write_text("\n".join(lines))
    return FrequencyPage(page=page, figures=figures, table=table, results=results, elapsed_s=elapsed)


METHOD = """## Method (what exactly is computed)

* **Trim** (`plant_trim`): level coordinated turn at speed V = |ξ̇| (the paper's v_x, {n} points in
  [{vmin:g}, {vmax:g}] m/s) and fixed turn rate **Ω = {turn_rate:g} rad/s** (`--turn-rate`), heading along
  the velocity. Unknowns (φ, θ, u_z, τ) solve v̇^B = 0, ω̇^B = 0 of `ea_model.dynamics` (drag, rotor
  damping and gyroscopic ω × Jω included), ω^B = Rᵀ(0, 0, Ω). Fixed Ω is the default because it
  isolates the speed effect: bank (tan φ ≈ VΩ/g) and the Coriolis/drag couplings grow with V, the
  gyroscopic terms stay fixed, and at 0.3 rad/s the 16 m/s turn (≈ 26° bank) stays inside the rotor
  limits (column "saturated"). Position and yaw grow linearly; in **turn coordinates** (position error
  rotated by Rz(Ωt)ᵀ, right attitude error, body velocity/rate errors, actuator-lag deviation:
  16 states) the closed loop is time invariant.
* **Closed-loop operating point**: the reference handed to the controller is the trim trajectory. The
  closed loop's steady turn is the fixed point of the nonlinear one-step map (`closed_loop_step`:
  ν, INDI, `saturate_wrench`, RK4 `propagate` with lag). LQR: the plant trim itself. Flatness: offset
  (its desired attitude ignores drag, so position feedback carries it; ‖δξ‖ column).
* **Linearization** (`linearize_closed_loop`), **discrete at the controller's dt** (INDI is sampled):
  plant F, G (analytic `error_state_jacobians`, plus −[Ωe_z]× on the position rows) with the lag
  u̇_act = (u_cmd − u_act)/τ, exact ZOH discretization (matrix exponential); controller
  u_k = u_{{k−1}} + ĝ†(ν − S ẋ̂) with S = I (baseline) or S = Σ̄ (EA), ẋ̂ linearized by the
  acceleration rows of F, G; ν: LQR −K diag(I, I, W(φ, θ), I) ε (analytic Euler Jacobian) or the
  flatness law by central differences. **Perfect state feedback x̂ = x** (frozen time): EA enters
  only through the gate Σ̄. The model agrees with central finite differences of the nonlinear map
  to ~1e-7 relative (test).
* **Σ̄**: DARE of the linearized EKF at the operating point (`control.dare` on the dual), Φ = exp(F dt),
  Q = diag(estimator.process_noise_std²) per step, R per step from the preset's sensors; a sensor
  sampled every n steps with std σ is replaced by a per-step measurement with variance nσ² (same
  information rate; e.g. the 10 Hz, 1.5 m position fix → 15 m per step). Σ = (v^B, ω^B) block of the
  posterior covariance (the controller runs after fusion), Σ̄ its correlation matrix.
* **Loops and outputs**: loop broken at the plant input (commanded wrench u_cmd = (T, τx, τy, τz),
  between `saturate_wrench` and the actuator lag) one channel at a time, the other three closed:
  L_j = −C_j (zI − A_j)⁻¹ B_j. Channel names follow the paper (heave T→z, roll τx→φ, pitch τy→θ,
  yaw τz→ψ), but with full state feedback the loop at input j contains every feedback path to that
  input. Gain/phase crossovers and margins: `control.stability_margins` of L_j's frequency response
  on ω ≥ 1 rad/s (below that, the slow position loop and the turn-frame modes at ±jΩ produce notch
  crossings; a negative GM means a gain *reduction* margin of a conditionally stable loop). DC gain
  (at 1e-3 rad/s) and −3 dB cutoff ω_c (3 dB below that DC value), τ = 1/ω_c: of
  T_jj, the (j, j) entry of the input complementary sensitivity T_i = (I + L)⁻¹L (eq:sensitivity with
  Γ the plant and K the controller, loop at the plant input). MIMO Bode: σ_max(T_i) and the phase of
  T_i's eigenvalue of largest modulus (our "principal phase"). Root locus: s = ln(z)/dt."""
