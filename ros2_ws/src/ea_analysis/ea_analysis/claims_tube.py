"""The paper's invariant error tube evaluated on a flight, with its own definitions where it gives them (ROS-free).

The paper (Sec. sec:stability) takes V(ε̂) = ½ ε̂ᵀPε̂ (eq:V_Lyp) with P solving FᵀP + PF = −Q for a Hurwitz F,
λ = λ_min(Q) / λ_max(P), and assumes V̇ ≤ −λ‖ε̂‖² + μ‖x̃‖² + d (eq:V_dot_neg, Prop. prop:stability). Then
ρ = λ/μ (the separation index), the outer radius γ(t) = √((μ‖x̃(t)‖² + d)/λ) (eq:upper_bound, Prop. Prop:uub) and
the tube ‖x̃‖ ≤ ‖ε̂‖ ≤ γ (eq:Inv_tube, Cor. cor:tube), whose thickness γ − ‖x̃‖ tends to −‖x̃‖ as ρ → ∞
(Thm. thm:thickness): at high gain the paper's own tube is empty.

Here ε̂ and x̃ are the world position and velocity errors (6-vectors, :mod:`ea_analysis.claims_signals`) and F
is the flatness law's nominal error dynamics per axis, ε̈ = −K_p ε − K_v ε̇ (eq:error_dot_y with r = 2), so
F = [[0, I], [−K_p, −K_v]] with Q = I (the paper leaves Q free; Q = I is the choice that makes λ the plain rate
of Appendix appendix:proj with P ≈ I). μ and d are not given by the paper: :func:`fit_coupling` takes the
smallest constants for which its premise eq:V_dot_neg holds at every control step of the flight (a linear
program minimizing the mean of μ‖x̃‖² + d), which gives the tightest tube the proposition allows. V̇ is the
forward difference of V over the control steps.

The perception limit eq:lower_bound, ‖ε̂‖ ≥ |‖ε‖ − ‖x̃‖|, is the reverse triangle inequality of ε̂ = ε − x̃ and
holds at every step whatever the flight; the tube's inner boundary ‖x̃‖ ≤ ‖ε̂‖ is a different statement, and
:func:`tube_numbers` measures how often each holds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
from scipy.linalg import solve_continuous_lyapunov
from scipy.optimize import linprog

from ea_analysis.claims_signals import ErrorSignals


def error_dynamics(position_gain: Sequence[float] | np.ndarray, velocity_gain: Sequence[float] | np.ndarray
                   ) -> np.ndarray:
    """F = [[0, I], [−diag K_p, −diag K_v]] (6 × 6): the nominal closed-loop dynamics of (ε_ξ, ε_v) under the
    flatness law ν = ξ̈_ref − K_p ε_ξ − K_v ε_v (ValueError unless both gains are 3 positive numbers)."""
    kp, kv = np.asarray(position_gain, dtype=float), np.asarray(velocity_gain, dtype=float)
    if kp.shape != (3,) or kv.shape != (3,) or np.any(kp <= 0) or np.any(kv <= 0):
        raise ValueError(f"error_dynamics: position_gain {kp.tolist()} and velocity_gain {kv.tolist()} must be three "
                         "positive numbers each")
    out = np.zeros((6, 6))
    out[:3, 3:] = np.eye(3)
    out[3:, :3] = -np.diag(kp)
    out[3:, 3:] = -np.diag(kv)
    return out


@dataclass(frozen=True)
class Lyapunov:
    """P of FᵀP + PF = −Q and the paper's dissipation rate λ = λ_min(Q) / λ_max(P) (Prop. prop:stability)."""

    p: np.ndarray
    rate: float


def lyapunov(dynamics: np.ndarray, weight: np.ndarray | None = None) -> Lyapunov:
    """:class:`Lyapunov` of a Hurwitz ``dynamics`` F with Q = ``weight`` (default I); ValueError when F is not
    Hurwitz (no P ≻ 0 exists)."""
    q = np.eye(dynamics.shape[0]) if weight is None else np.asarray(weight, dtype=float)
    if np.max(np.linalg.eigvals(dynamics).real) >= 0.0:
        raise ValueError("lyapunov: F is not Hurwitz (an eigenvalue has a non-negative real part)")
    p = solve_continuous_lyapunov(dynamics.T, -q)
    p = 0.5 * (p + p.T)
    return Lyapunov(p, float(np.min(np.linalg.eigvalsh(q)) / np.max(np.linalg.eigvalsh(p))))


class Coupling(TypedDict):
    """The constants of eq:V_dot_neg fitted to a flight (:func:`fit_coupling`)."""

    mu: float
    d: float


def fit_coupling(excitation: np.ndarray, est_sq: np.ndarray) -> Coupling:
    """The smallest (μ, d) ≥ 0 with μ‖x̃_k‖² + d ≥ e_k at every step k, where e_k = V̇_k + λ‖ε̂_k‖² is what the
    premise eq:V_dot_neg asks the excitation term to bound: the linear program minimizing the mean of μ‖x̃‖² + d
    (HiGHS). ``est_sq``: ‖x̃_k‖²."""
    a, e = np.asarray(est_sq, dtype=float), np.asarray(excitation, dtype=float)
    keep = np.isfinite(a) & np.isfinite(e)
    a, e = a[keep], e[keep]
    if not a.size:
        return Coupling(mu=math.nan, d=math.nan)
    result = linprog(c=[float(np.mean(a)), 1.0], A_ub=-np.column_stack([a, np.ones_like(a)]), b_ub=-e,
                     bounds=[(0.0, None), (0.0, None)], method="highs")
    if not result.success:
        return Coupling(mu=math.nan, d=math.nan)
    return Coupling(mu=float(result.x[0]), d=float(result.x[1]))


class TubeNumbers(TypedDict):
    """The tube of one flight (fractions of its control steps after ``skip_s``)."""

    tube_lambda: float  # λ [1/s]
    tube_mu: float  # fitted μ
    tube_d: float  # fitted d
    tube_rho: float  # ρ = λ / μ
    lower_bound_holds: float  # ‖ε̂‖ ≥ |‖ε‖ − ‖x̃‖| (eq:lower_bound)
    inner_bound_holds: float  # ‖x̃‖ ≤ ‖ε̂‖ (the tube's inner boundary, 6-vectors)
    inner_bound_holds_pos: float  # the same for the position errors alone
    outer_bound_holds: float  # ‖ε̂‖ ≤ γ
    inside_tube: float  # both boundaries at once
    tube_empty: float  # γ < ‖x̃‖: the tube has no room (thm:thickness)


@dataclass(frozen=True)
class TubeSeries:
    """Per-step norms of a flight's tube (for its figure): ‖ε̂‖, ‖x̃‖, γ and ‖ε‖."""

    time: np.ndarray
    perceived: np.ndarray
    est: np.ndarray
    gamma: np.ndarray
    trk: np.ndarray


def tube(signals: ErrorSignals, dynamics: np.ndarray, skip_s: float = 0.0) -> tuple[TubeNumbers, TubeSeries]:
    """The tube of a flight (see the module docstring): its numbers and its series, over the rows at or after
    ``skip_s``."""
    keep = signals.time >= skip_s
    time = signals.time[keep]
    perceived, est, trk = signals.perceived[keep], signals.est[keep], signals.trk[keep]
    law = lyapunov(dynamics)
    potential = 0.5 * np.einsum("ni,ij,nj->n", perceived, law.p, perceived)
    perceived_sq = np.sum(perceived * perceived, axis=1)
    est_sq = np.sum(est * est, axis=1)
    rate = np.diff(potential) / np.diff(time) if time.size > 1 else np.zeros(0)
    coupling = fit_coupling(rate + law.rate * perceived_sq[:-1], est_sq[:-1])
    gamma = np.sqrt((coupling["mu"] * est_sq + coupling["d"]) / law.rate)
    norm_perceived, norm_est, norm_trk = np.sqrt(perceived_sq), np.sqrt(est_sq), np.linalg.norm(trk, axis=1)
    pos_perceived = np.linalg.norm(signals.perceived_pos[keep], axis=1)
    pos_est = np.linalg.norm(signals.est_pos[keep], axis=1)
    inner, outer = norm_est <= norm_perceived, norm_perceived <= gamma
    numbers = TubeNumbers(
        tube_lambda=law.rate, tube_mu=coupling["mu"], tube_d=coupling["d"],
        tube_rho=law.rate / coupling["mu"] if coupling["mu"] > 0 else math.inf,
        lower_bound_holds=float(np.mean(norm_perceived >= np.abs(norm_trk - norm_est) - 1e-12)),
        inner_bound_holds=float(np.mean(inner)), inner_bound_holds_pos=float(np.mean(pos_est <= pos_perceived)),
        outer_bound_holds=float(np.mean(outer)), inside_tube=float(np.mean(inner & outer)),
        tube_empty=float(np.mean(gamma < norm_est)))
    return numbers, TubeSeries(time, norm_perceived, norm_est, gamma, norm_trk)
