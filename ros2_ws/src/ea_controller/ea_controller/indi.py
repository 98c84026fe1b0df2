"""INDI and estimation-aware INDI (eq:u_EA), with saturation and the controller's actuator model.

One step at t_k, from the estimate x̂_k, the twist covariance Σ_k and the reference:
  ν_k      virtual input (``virtual_input``: LQR or flatness law)
  ẋ̂_k      = (v̇^B, ω̇^B) of the model at (x̂_k, u_{k-1})
  Δ(η_k)   = (I - Σ̄_k) ẋ̂_k in EA mode, 0 in baseline mode (eq:EA_act, eq:corr)
  u_k      = u_{k-1} + ĝ^† (ν_k - ẋ̂_k + Δ(η_k))                       (eq:u_EA)
with ĝ = ∂(v̇^B, ω̇^B)/∂u at (x̂_k, u_{k-1}) (6x4; its v̇_x, v̇_y rows are zero) and u_{k-1} the
controller's *model* of the delivered wrench: its own saturated commands passed through the
modelled first-order lag (ea_model.integrator.actuator_step, the map the plant uses). u_k is then
saturated through the rotor limits (ea_model.mixer.saturate_wrench) and held for one step.

Note (it matters for interpreting the results): ẋ̂_k is computed from the model at u_{k-1}, not
measured, and with k_V = 0 the model is affine in u with constant ĝ: ẋ̂_k = f_drift(x̂_k) + ĝ u_{k-1}.
Hence ĝ^† ĝ u_{k-1} = u_{k-1} (ĝ has full column rank) and the increment cancels u_{k-1} exactly:
this INDI *equals* NDI, u_k = ĝ^†(ν_k - f_drift(x̂_k)), except through saturation (u_{k-1} differs
from the unsaturated command only then). The incremental form brings no robustness to model
error here. EA changes the command only by ĝ^†(I - Σ̄)ẋ̂ = -ĝ^† offdiag(Σ̄) ẋ̂, because Σ̄ has a
unit diagonal; with uncorrelated estimation errors EA and baseline coincide. Only the rows v̇_z
and ω̇ of Δ reach the command (ĝ^† discards v̇_x, v̇_y), but those rows mix in ẋ̂_x, ẋ̂_y.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from ea_model.dynamics import acceleration_rows
from ea_model.integrator import actuator_step
from ea_model.jacobians import acceleration_input_jacobian
from ea_model.mixer import is_saturated, saturate_wrench
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState
from ea_model.state import INPUT_DIM, hover_state

from ea_controller.awareness import awareness_from_correlation, correlation_matrix
from ea_controller.config import MODES, ControllerConfig
from ea_controller.virtual_input import lqr_gain, virtual_input_flatness, virtual_input_lqr


@dataclass(frozen=True)
class ControllerState:
    """What the controller carries from step to step."""

    u_act: np.ndarray  # model of the delivered wrench (u_z, τ_x, τ_y, τ_z) at the current step
    u_cmd: np.ndarray  # last (saturated) command
    mode: str  # mode applied at the last step ("baseline" or "ea")


@dataclass(frozen=True)
class Diagnostics:
    """Per-step quantities for logging and plots."""

    det_correlation: float  # det(Σ̄); NaN when no (valid) covariance was available
    awareness_norm: float  # ‖Δ(η)‖ (0 in baseline mode)
    mode: str
    saturated: bool  # some rotor thrust of the unsaturated command left [0, T_max]
    nu: np.ndarray  # virtual input ν (6)
    awareness: np.ndarray = field(default_factory=lambda: np.zeros(6))  # Δ(η) (6)


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"controller mode {mode!r} is not one of {', '.join(MODES)}")
    return mode


def controller_init(u_act0: np.ndarray, mode: str = "baseline") -> ControllerState:
    """Start with the actuator model at ``u_act0`` (e.g. the hover wrench (m g, 0, 0, 0))."""
    u0 = np.array(u_act0, dtype=float)
    if u0.shape != (INPUT_DIM,):
        raise ValueError(f"u_act0 must have {INPUT_DIM} entries; got shape {u0.shape}")
    return ControllerState(u_act=u0, u_cmd=u0.copy(), mode=_check_mode(mode))


@lru_cache(maxsize=16)
def _constant_input_pinv(params: VehicleParams) -> np.ndarray:
    # With k_V = 0 the effective wrench is u itself, so ĝ does not depend on (x, u).
    pinv = np.linalg.pinv(acceleration_input_jacobian(hover_state(), np.zeros(INPUT_DIM), params))
    pinv.setflags(write=False)
    return pinv


def input_pinv(x_hat: np.ndarray, u_prev: np.ndarray, params: VehicleParams) -> np.ndarray:
    """ĝ^† (4x6) at (x̂, u_{k-1}); cached when ĝ is constant (k_V = 0)."""
    if params.induced_drag_coefficient == 0.0:
        return _constant_input_pinv(params)
    return np.linalg.pinv(acceleration_input_jacobian(x_hat, u_prev, params))


def _monitored_det(sigma: np.ndarray | None) -> float:
    """det(Σ̄) for the diagnostics of baseline mode: NaN when Σ is absent or invalid (never raises)."""
    if sigma is None:
        return math.nan
    try:
        return float(np.linalg.det(correlation_matrix(sigma)))
    except ValueError:
        return math.nan


def indi_command(
    x_hat: np.ndarray,
    u_act: np.ndarray,
    nu: np.ndarray,
    sigma_twist: np.ndarray | None,
    params: VehicleParams,
) -> tuple[np.ndarray, Diagnostics]:
    """Unsaturated u_k = u_{k-1} + ĝ^†(ν - ẋ̂ + Δ) (eq:u_EA); EA when Σ is given, baseline if None.

    ``u_act`` is u_{k-1}, the actuator-state model. An invalid Σ (zero, negative or non-finite
    variance) raises ValueError from :func:`correlation_matrix`.
    """
    u_prev = np.asarray(u_act, dtype=float)
    xdot_hat = acceleration_rows(x_hat, u_prev, params)  # ẋ̂_k = f(x̂_k, u_{k-1}), rows (v̇^B, ω̇^B)
    if sigma_twist is None:
        mode = "baseline"
        det_corr = math.nan
        awareness = np.zeros_like(xdot_hat)
    else:
        mode = "ea"
        corr = correlation_matrix(sigma_twist)  # eq:corr
        det_corr = float(np.linalg.det(corr))
        awareness = awareness_from_correlation(corr, xdot_hat)  # eq:EA_act
    increment = nu - xdot_hat + awareness  # Δχ̂_k
    u_cmd = u_prev + input_pinv(x_hat, u_prev, params) @ increment  # eq:u_EA
    diagnostics = Diagnostics(
        det_correlation=det_corr,
        awareness_norm=float(np.linalg.norm(awareness)),
        mode=mode,
        saturated=is_saturated(u_cmd, params),
        nu=np.array(nu, dtype=float),
        awareness=awareness,
    )
    return u_cmd, diagnostics


def controller_step(
    state: ControllerState,
    x_hat: np.ndarray,
    sigma_twist: np.ndarray | None,
    ref: ReferenceState,
    config: ControllerConfig,
    params: VehicleParams,
    dt: float,
    lqr_K: np.ndarray | None = None,
) -> tuple[np.ndarray, ControllerState, Diagnostics]:
    """One control step: ν, (EA-)INDI, rotor saturation, actuator-model update.

    The mode is ``config.mode`` (a change takes effect at this step, i.e. the step after it was
    set). In EA mode ``sigma_twist`` (6x6 covariance of (v^B, ω^B), or the flat 36-array of
    nav_msgs/Odometry.twist.covariance) is required; in baseline mode it is optional and only
    feeds det(Σ̄) in the diagnostics (NaN when absent or invalid). ``lqr_K`` defaults to
    ``lqr_gain(config.lqr)``. Returns (saturated command to hold over [t_k, t_k + dt], new state,
    diagnostics).
    """
    mode = _check_mode(config.mode)
    if config.virtual_input == "lqr":
        gain = lqr_gain(config.lqr) if lqr_K is None else lqr_K
        nu = virtual_input_lqr(gain, x_hat, ref)
    elif config.virtual_input == "flatness":
        nu = virtual_input_flatness(x_hat, ref, config.flatness, params)
    else:
        raise ValueError(f"unknown virtual input {config.virtual_input!r}")

    if mode == "ea":
        if sigma_twist is None:
            raise ValueError("EA mode needs the twist covariance Σ of (v^B, ω^B); got None")
        u_unsat, diagnostics = indi_command(x_hat, state.u_act, nu, sigma_twist, params)
    else:
        u_unsat, diagnostics = indi_command(x_hat, state.u_act, nu, None, params)
        diagnostics = dataclasses.replace(diagnostics, det_correlation=_monitored_det(sigma_twist))

    u_sat = saturate_wrench(u_unsat, params)
    u_act_next = actuator_step(state.u_act, u_sat, dt, params)
    return u_sat, ControllerState(u_act=u_act_next, u_cmd=u_sat, mode=mode), diagnostics


def hover_wrench(params: VehicleParams) -> np.ndarray:
    """(m g, 0, 0, 0): a natural initial actuator state."""
    return np.array([params.hover_thrust, 0.0, 0.0, 0.0])
