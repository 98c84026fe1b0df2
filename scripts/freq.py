#!/usr/bin/env python3
"""Frozen-time frequency-domain analysis at coordinated-turn trims; writes docs/frequency.md + figures.

Example:  ./scripts/freq.py --presets paper_text,paper_code --laws lqr,flatness
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from ea_bringup.provenance import stamp  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PAPER_CSV = ROOT / "ros2_ws/src/ea_model/ea_model/data/table_frequency_metrics.csv"
COLUMNS = ("dc_gain_db", "cutoff_rad_s", "time_constant_s", "gain_crossover_rad_s", "phase_margin_deg",
           "phase_crossover_rad_s", "gain_margin_db")
HEAD = ("DC [dB]", "ω_c [rad/s]", "τ [s]", "ω_gc [rad/s]", "PM [°]", "ω_pc [rad/s]", "GM [dB]")


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--velocities", help="comma list [m/s] (default: linspace(2, 16, 15) + 2, 6.67, 11.3, 16)")
    p.add_argument("--presets", default="paper_text,paper_code")
    p.add_argument("--laws", default="lqr,flatness")
    p.add_argument("--turn-rate", type=float, default=None, help="turn rate Ω [rad/s] (default 0.3)")
    p.add_argument("--out", default=str(ROOT / "docs"), help="output directory of frequency.md")
    p.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    return p.parse_args(argv)


def read_paper():
    import csv

    rows = {}
    with PAPER_CSV.open() as f:
        for row in csv.DictReader(line for line in f if not line.startswith("#")):
            rows[(float(row["forward_velocity_mps"]), row["controller"])] = {c: float(row[c]) for c in COLUMNS}
    return rows


def fmt(x):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    if isinstance(x, float) and math.isinf(x):
        return "∞"
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.1f}"


def rel(a, b):
    if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return "–"
    return f"{100.0 * (a - b) / abs(b):+.2f} %"


def main(argv):
    args = parse_args(argv)
    from ea_bringup import frequency as fr
    from ea_bringup.loop_config import flight_config

    warnings.simplefilter("ignore")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = time.time()
    turn_rate = fr.DEFAULT_TURN_RATE if args.turn_rate is None else args.turn_rate
    if args.velocities:
        velocities = sorted({float(v) for v in args.velocities.split(",")})
    else:
        velocities = sorted(set(np.round(np.linspace(2.0, 16.0, 15), 6)) | set(fr.PAPER_VELOCITIES))
    presets = args.presets.split(",")
    laws = args.laws.split(",")
    out = Path(args.out)
    figdir = out / "figures" / "frequency"
    figdir.mkdir(parents=True, exist_ok=True)
    paper = read_paper()
    results = {}
    for preset in presets:
        flight = flight_config(preset)
        omega = fr.default_omega(flight.settings.dt)
        for law in laws:
            for v in velocities:
                results[(preset, law, v)] = fr.analyze_point(flight, law, v, turn_rate, omega)
    dt_by_preset = {p: flight_config(p).settings.dt for p in presets}

    lines = []
    command = "./scripts/freq.py " + " ".join(argv) if argv else "./scripts/freq.py"
    lines += ["# Frozen-time frequency-domain analysis (paper Table t:err_2)", "", stamp(command),
              "Every number below is computed by `ea_bringup/frequency.py`.", ""]
    lines += [METHOD.format(turn_rate=turn_rate, vmin=min(velocities), vmax=max(velocities), n=len(velocities)), ""]

    # trims and Σ̄
    lines += ["## Operating points", "",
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

    # tables
    table_json = []
    for preset in presets:
        for law in laws:
            lines += [f"## Table: preset `{preset}`, law `{law}`", "",
                      "Rows per velocity: paper baseline / paper EA, then ours per channel (baseline, EA, "
                      "relative change EA vs baseline).", "",
                      "| V | source | channel | " + " | ".join(HEAD) + " |", "|---" * (3 + len(HEAD)) + "|"]
            for v in fr.PAPER_VELOCITIES:
                if (preset, law, v) not in results:
                    continue
                for mode in ("baseline", "ea"):
                    pr = paper.get((v, mode))
                    if pr:
                        lines.append(f"| {v:g} | paper {mode} | (lumped) | "
                                     + " | ".join(fmt(pr[c]) for c in COLUMNS) + " |")
                r = results[(preset, law, v)]
                for ch in fr.CHANNELS:
                    b = r.metrics["baseline"][ch].as_dict()
                    e = r.metrics["ea"][ch].as_dict()
                    lines.append(f"| {v:g} | ours baseline | {fr.CHANNEL_LABELS[ch]} | "
                                 + " | ".join(fmt(b[c]) for c in COLUMNS) + " |")
                    lines.append(f"| {v:g} | ours EA | {fr.CHANNEL_LABELS[ch]} | "
                                 + " | ".join(fmt(e[c]) for c in COLUMNS) + " |")
                    lines.append(f"| {v:g} | EA vs baseline | {fr.CHANNEL_LABELS[ch]} | "
                                 + " | ".join(rel(e[c], b[c]) for c in COLUMNS) + " |")
                    table_json.append({"preset": preset, "law": law, "velocity": v, "channel": ch,
                                       "baseline": b, "ea": e})
            lines.append("")

    # figures
    cmap = plt.get_cmap("coolwarm")
    norm = matplotlib.colors.Normalize(min(velocities), max(velocities))
    for preset in presets:
        for law in laws:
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
            fig.savefig(figdir / f"root_locus_{preset}_{law}.png", dpi=110)
            plt.close(fig)

            fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
            omega = fr.default_omega(dt_by_preset[preset], 800)
            for v in fr.PAPER_VELOCITIES:
                if (preset, law, v) not in results:
                    continue
                r = results[(preset, law, v)]
                for mode, style in (("baseline", "--"), ("ea", "-")):
                    smax, phase = fr.mimo_bode(r.systems[mode], omega)
                    a1.semilogx(omega, 20 * np.log10(smax), style, color=cmap(norm(v)),
                                label=f"{v:g} m/s {mode}")
                    a2.semilogx(omega, phase, style, color=cmap(norm(v)))
            a1.set_ylabel("σ_max(T_i) [dB]")
            a2.set_ylabel("principal phase [°]")
            a2.set_xlabel("ω [rad/s]")
            a1.legend(fontsize=7, ncol=2)
            a1.grid(alpha=0.3)
            a2.grid(alpha=0.3)
            fig.suptitle(f"Input complementary sensitivity, {preset}, {law} (baseline dashed, EA solid)")
            fig.savefig(figdir / f"bode_{preset}_{law}.png", dpi=110)
            plt.close(fig)
            lines += [f"![root locus {preset} {law}](figures/frequency/root_locus_{preset}_{law}.png)", "",
                      f"![bode {preset} {law}](figures/frequency/bode_{preset}_{law}.png)", ""]

    lines += ["## What matches the paper and what does not", "", *findings(results, presets, laws, fr), ""]
    elapsed = time.time() - start
    lines += [f"Run time of the analysis: {elapsed:.1f} s.", ""]
    (out / "frequency.md").write_text("\n".join(lines))
    if args.json:
        print(json.dumps(table_json, indent=1, default=float))
    print(f"wrote {out / 'frequency.md'} in {elapsed:.1f} s", file=sys.stderr)
    return 0


def findings(results, presets, laws, fr):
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
                names = ["ξx", "ξy", "ξz", "vx", "vy", "vz", "θx", "θy", "θz", "ωx", "ωy", "ωz",
                         "u_T", "u_τx", "u_τy", "u_τz"]
                top = np.argsort(-np.abs(vec[:, k]))[:2]
                s_pole = np.log(complex(ev[k])) / r0.systems["baseline"].dt
                out.append(f"  Most unstable pole at {r0.speed:g} m/s: s = {s_pole.real:.1f} ± {abs(s_pole.imag):.1f}j "
                           f"1/s, eigenvector dominated by {', '.join(names[i] for i in top)}.")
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


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
