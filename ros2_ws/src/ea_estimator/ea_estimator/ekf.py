"""Error-state EKF on the 12-dim error coordinates of :mod:`ea_model.state` (ROS-free).

The nominal estimate x̂ (13-state, quaternion attitude) is propagated along f and g with the
KNOWN command (eq:state_space_est): the filter keeps its own copy of the first-order actuator
state u_act and calls exactly the plant's integrator, ``propagate(x̂, u_act, sat(u_cmd), dt)``.
Because command, saturation and lag are known, u_act carries no uncertainty (ũ = 0 in the paper's
eq:jacobians) and is not part of the error state.

The covariance lives on the error δ with x = x̂ ⊕ δ (attitude error on the right, body frame) and
follows the linearized error system eq:error_space, δ̇ = F δ + w:

* prediction ``P <- Φ P Φᵀ + Q`` with Φ the 3rd-order Taylor series of exp(F Δt), F from
  ``error_state_jacobians`` at the start-of-step estimate (see :func:`transition_matrix`), and
  Q = diag(process_noise_std²) *per step*: the plant disturbs the truth as x <- x ⊕ w after its
  integration step, so the true error is δ' = Φ δ + w to first order.
* corrections: sequential 3-dim Joseph-form updates with a χ² innovation gate, the error mean
  injected with ``retract`` and the covariance carried to the new error coordinates with the
  attitude reset Jacobian (applied; see :func:`reset_jacobian_attitude`).

Convention: every ``ekf_*`` function **updates the given EkfState in place and returns it** (so
``state = ekf_predict(state, ...)`` and plain calls are both correct); use :meth:`EkfState.copy`
to keep a snapshot. A measurement rejected by the gate leaves x and P untouched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from ea_model.dynamics import aero_force_jacobian, specific_force
from ea_model.integrator import propagate
from ea_model.jacobians import error_state_jacobians
from ea_model.measurements import AttitudeSample, ImuSample, Measurement, PositionSample, VelocitySample
from ea_model.mixer import effective_wrench, saturate_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import quat_conjugate, quat_log, quat_multiply, quat_to_rotmat
from ea_model.state import (
    ERR_ATT,
    ERR_POS,
    ERR_RATE,
    ERR_VEL,
    ERROR_DIM,
    INPUT_DIM,
    POS,
    QUAT,
    RATE,
    STATE_DIM,
    VEL,
    difference,
    retract,
)

from ea_estimator.config import EstimatorConfig

SENSORS = ("gyro", "accel", "attitude", "position", "velocity")
"""Sensor names, in the fixed order in which :func:`ekf_fuse` applies them."""

MEASUREMENT_DIM = 3
MIN_STD = 1e-12
"""Floor on a sensor std so that S = H P Hᵀ + R stays positive definite for 'ideal' sensors."""

_EYE = np.eye(ERROR_DIM)


@dataclass
class SensorStats:
    """Per-sensor bookkeeping: gate decisions and the last normalized innovation squared."""

    accepted: int = 0
    rejected: int = 0
    stale: int = 0  # samples older than the filter time (delivered late): not fused
    last_nis: float = math.nan  # r^T S^-1 r of the last sample (accepted or not)


@dataclass
class EkfState:
    """Filter state: nominal estimate, error covariance, actuator model, time and statistics.

    ``gate_threshold`` is the χ² threshold for the (3-dof) innovations, ``inf`` when gating is
    off; :func:`ekf_init` sets it and :func:`ekf_fuse` refreshes it from the config it is given.
    """

    x: np.ndarray  # (13,) nominal x̂: position, body velocity, quaternion (w, x, y, z), body rates
    covariance: np.ndarray  # (12, 12) P of the error δ, x = x̂ ⊕ δ
    u_act: np.ndarray  # (4,) modelled delivered wrench (thrust, tau_x, tau_y, tau_z)
    time: float
    gate_threshold: float = math.inf
    stats: dict[str, SensorStats] = field(default_factory=lambda: {name: SensorStats() for name in SENSORS})

    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """Plain ``{sensor: {"accepted": n, "rejected": m}}`` (for records and diagnostics)."""
        return {name: {"accepted": s.accepted, "rejected": s.rejected, "stale": s.stale}
                for name, s in self.stats.items()}

    def copy(self) -> EkfState:
        """A deep copy (arrays and counters), e.g. to keep the prior of a step."""
        return EkfState(
            self.x.copy(), self.covariance.copy(), self.u_act.copy(), self.time, self.gate_threshold,
            {name: SensorStats(s.accepted, s.rejected, s.stale, s.last_nis) for name, s in self.stats.items()},
        )


# --------------------------------------------------------------------------------------------
# configuration-derived constants (cached: nothing from scipy on the hot path)


@lru_cache(maxsize=64)
def chi_square_gate(probability: float, dof: int) -> float:
    """χ² innovation gate chi2.ppf(probability, dof), computed once per (probability, dof)."""
    from scipy.stats import chi2

    return float(chi2.ppf(probability, dof))


def gate_threshold(config: EstimatorConfig, dof: int = MEASUREMENT_DIM) -> float:
    """The threshold the config asks for: χ² quantile, or ``inf`` when gating is disabled."""
    return chi_square_gate(config.gate_probability, dof) if config.gating_enabled else math.inf


def _group_diagonal(stds: tuple[float, ...]) -> np.ndarray:
    """12-vector of variances from 4 per-group stds (position, velocity, attitude, rates)."""
    out = np.repeat(np.square(np.asarray(stds, dtype=float)), 3)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=64)
def process_noise_variances(stds: tuple[float, ...]) -> np.ndarray:
    """diag(Q) per step, read-only (cached per std tuple)."""
    return _group_diagonal(stds)


def initial_covariance(config: EstimatorConfig) -> np.ndarray:
    """P0 = diag(initial_std² per group)."""
    return np.diag(_group_diagonal(config.initial_std))


# --------------------------------------------------------------------------------------------
# prediction


def transition_matrix(jac_f: np.ndarray, dt: float) -> np.ndarray:
    """Φ = I + A + A²/2 + A³/6 with A = F Δt: exp(F Δt) to third order (Horner form).

    Two 12x12 products, no scipy. The truncation error is bounded by ‖A‖⁴/24 · e^‖A‖; at
    Δt = 1 ms ‖A‖₂ is about 0.01 (mostly the gravity and R̂ blocks), so the bound is ~1e-9 (about
    1e-12 measured against scipy.linalg.expm, since A is nearly nilpotent). That is far below the
    EKF's own first-order error from freezing F at the start of the step, O(Δt² ‖Ḟ‖): ~1e-5 against
    the finite-difference Jacobian of ``propagate`` at aggressive states (2 m/s, 0.5 rad/s). Unlike
    the public code's P = F P Fᵀ + W with the continuous F, this is the discrete transition.
    """
    a = jac_f * dt
    phi = _EYE + (a @ (_EYE + (a @ (_EYE + a / 3.0)) / 2.0))
    return phi


def ekf_init(
    x0: np.ndarray, u_act0: np.ndarray, config: EstimatorConfig, time: float = 0.0
) -> EkfState:
    """Start at the nominal x0 with P0 = diag(initial_std²) and the actuator state u_act0."""
    x = np.array(x0, dtype=float)
    u_act = np.array(u_act0, dtype=float)
    if x.shape != (STATE_DIM,) or u_act.shape != (INPUT_DIM,):
        raise ValueError(f"x0 must have shape ({STATE_DIM},) and u_act0 ({INPUT_DIM},)")
    x = retract(x, np.zeros(ERROR_DIM))  # normalize the quaternion
    return EkfState(x, initial_covariance(config), u_act, float(time), gate_threshold(config))


def ekf_predict(
    state: EkfState, u_cmd: np.ndarray, dt: float, params: VehicleParams, config: EstimatorConfig
) -> EkfState:
    """Propagate over dt with the known command (held over the step), in place.

    Nominal: ``propagate(x̂, u_act, saturate_wrench(u_cmd), dt)``, the plant's own prediction
    (eq:state_space_est with ℓ = 0). Covariance: P <- Φ P Φᵀ + Q, with Φ from F (eq:jacobians) at
    the start-of-step estimate and actuator state, and Q the per-step process noise.

    Q is added once per call (the plant's per-step convention), so call this once per plant step
    of length dt; with a different step, scale ``config.process_noise_std`` accordingly.
    """
    if dt < 0.0:
        raise ValueError(f"dt = {dt} must be >= 0")
    if dt == 0.0:
        return state
    jac_f, _ = error_state_jacobians(state.x, state.u_act, params)  # eq:jacobians
    phi = transition_matrix(jac_f, dt)
    state.x, state.u_act = propagate(state.x, state.u_act, saturate_wrench(u_cmd, params), dt, params)
    p = phi @ state.covariance @ phi.T  # eq:error_space, discrete
    p.flat[:: ERROR_DIM + 1] += process_noise_variances(config.process_noise_std)
    state.covariance = 0.5 * (p + p.T)
    state.time += dt
    return state


# --------------------------------------------------------------------------------------------
# correction


def reset_jacobian_attitude(delta_attitude: np.ndarray) -> np.ndarray:
    """G_att = I - [δθ̂/2]×: the attitude block of d δ⁺ / d δ when the mean δθ̂ is injected.

    With R̂⁺ = R̂ Exp(μ), μ = δθ̂, the new error is δθ⁺ = log(Exp(-μ) Exp(δθ)) ≈ δθ - μ - ½ μ × δθ
    (BCH to first order in δθ); position, velocity and rates are additive, their blocks are I.
    """
    h = 0.5 * delta_attitude
    return np.array([[1.0, h[2], -h[1]], [-h[2], 1.0, h[0]], [h[1], -h[0], 1.0]])


def _update(
    state: EkfState,
    sensor: str,
    residual: np.ndarray,
    std: float,
    block: slice | None = None,
    jac_h: np.ndarray | None = None,
) -> EkfState:
    """One 3-dim Joseph-form update with χ² gate (eq:observer_approx: δ̂ = K ỹ).

    H is either the selector of the error block ``block`` (H = [0 .. I .. 0]) or the dense 3x12
    ``jac_h``. K = P Hᵀ S⁻¹ from one solve with S = H P Hᵀ + σ² I; NIS = ỹᵀ S⁻¹ ỹ is gated against
    ``state.gate_threshold``. P⁺ = (I - K H) P (I - K H)ᵀ + σ² K Kᵀ (a sum of PSD terms, then
    symmetrized) keeps P symmetric positive definite; the mean is injected with ``retract`` and P
    carried to the new attitude error with the reset Jacobian G (applied, not ignored: it costs
    two 3x12 products and keeps P exact to first order after large corrections).
    """
    stats = state.stats[sensor]
    variance = max(float(std), MIN_STD) ** 2
    p = state.covariance
    if block is not None:
        pht = p[:, block]
        s = pht[block, :].copy()
    else:
        pht = p @ jac_h.T
        s = jac_h @ pht
    s.flat[::4] += variance
    rhs = np.empty((3, ERROR_DIM + 1))
    rhs[:, :ERROR_DIM] = pht.T
    rhs[:, ERROR_DIM] = residual
    solved = np.linalg.solve(s, rhs)  # [S⁻¹ H P | S⁻¹ ỹ]
    nis = float(residual @ solved[:, ERROR_DIM])
    stats.last_nis = nis
    if not nis <= state.gate_threshold:  # also rejects NaN innovations
        stats.rejected += 1
        return state
    stats.accepted += 1
    gain = solved[:, :ERROR_DIM].T.copy()  # K = P Hᵀ S⁻¹ (S symmetric)
    delta = pht @ solved[:, ERROR_DIM]  # K ỹ
    a = _EYE.copy()
    if block is not None:
        a[:, block] -= gain
    else:
        a -= gain @ jac_h
    # Reset folded in: P⁺ = G [(I-KH) P (I-KH)ᵀ + σ² K Kᵀ] Gᵀ = (G A) P (G A)ᵀ + σ² (G K)(G K)ᵀ,
    # G = blockdiag(I, I, G_att, I); G only mixes the three attitude rows.
    g_att = reset_jacobian_attitude(delta[ERR_ATT])
    a[ERR_ATT, :] = g_att @ a[ERR_ATT, :]
    gain[ERR_ATT, :] = g_att @ gain[ERR_ATT, :]
    p_new = a @ p @ a.T + variance * (gain @ gain.T)  # Joseph form
    state.covariance = 0.5 * (p_new + p_new.T)
    state.x = retract(state.x, delta)  # x̂ ⊕ δ̂
    return state


def ekf_update_gyro(state: EkfState, rates: np.ndarray, std: float) -> EkfState:
    """Gyro: h(x) = ω^B, H = [0 0 0 I]."""
    return _update(state, "gyro", np.asarray(rates, dtype=float) - state.x[RATE], std, block=ERR_RATE)


def accel_jacobian(x: np.ndarray, u_act: np.ndarray, params: VehicleParams) -> np.ndarray:
    """H = ∂ specific_force(x ⊕ δ, u_act) / ∂δ (3x12), analytic.

    f^B/m = (f_aero(v^B) + e_z T̂(u, v^B_z)) / m depends on the error only through δv (drag and,
    if enabled, the induced-drag thrust correction); attitude and rates do not enter the
    body-frame specific force.
    """
    _, d_wrench_d_velocity, _ = effective_wrench(u_act, x[VEL], params)
    d_force = aero_force_jacobian(x[VEL], params)
    d_force[2, :] += d_wrench_d_velocity[0, :]
    jac_h = np.zeros((3, ERROR_DIM))
    jac_h[:, ERR_VEL] = d_force / params.mass
    return jac_h


def ekf_update_accel(
    state: EkfState, specific_force_meas: np.ndarray, std: float, params: VehicleParams
) -> EkfState:
    """Accelerometer: h(x) = ea_model.dynamics.specific_force(x, u_act) (eq:load_factor · g)."""
    predicted = specific_force(state.x, state.u_act, params)
    residual = np.asarray(specific_force_meas, dtype=float) - predicted
    return _update(state, "accel", residual, std, jac_h=accel_jacobian(state.x, state.u_act, params))


def ekf_update_attitude(state: EkfState, quaternion: np.ndarray, std: float) -> EkfState:
    """AHRS attitude on SO(3): ỹ = log(q̂* ⊙ q_meas) (body frame), H = [0 0 I 0]."""
    residual = quat_log(quat_multiply(quat_conjugate(state.x[QUAT]), np.asarray(quaternion, dtype=float)))
    return _update(state, "attitude", residual, std, block=ERR_ATT)


def ekf_update_position(state: EkfState, position: np.ndarray, std: float) -> EkfState:
    """Position fix in `world`: h(x) = ξ^I, H = [I 0 0 0]."""
    return _update(state, "position", np.asarray(position, dtype=float) - state.x[POS], std, block=ERR_POS)


def ekf_update_velocity(state: EkfState, body_velocity: np.ndarray, std: float) -> EkfState:
    """Body velocity in `base_link`: h(x) = v^B, H = [0 I 0 0]."""
    return _update(state, "velocity", np.asarray(body_velocity, dtype=float) - state.x[VEL], std,
                   block=ERR_VEL)


_ORDER = {ImuSample: 0, AttitudeSample: 2, PositionSample: 3, VelocitySample: 4}


STALE_TOLERANCE_S = 1e-9


def _sensor_names(sample: Measurement) -> list[str]:
    if isinstance(sample, ImuSample):
        return [n for n, v in (("gyro", sample.gyro), ("accel", sample.accel)) if v is not None]
    return [{AttitudeSample: "attitude", PositionSample: "position", VelocitySample: "velocity"}[type(sample)]]


def ekf_count_stale(state: EkfState, samples: Sequence[Measurement]) -> EkfState:
    """Count late samples (stamped before the filter time) as ``stale``; they are not fused.

    The filter keeps no history to roll back to the sample's stamp, so a delayed measurement is
    rejected rather than fused at the wrong time (ea_sim.faults sensor_delay).
    """
    for sample in samples:
        for name in _sensor_names(sample):
            state.stats[name].stale += 1
    return state


def split_stale(samples: Sequence[Measurement], time: float) -> tuple[list[Measurement], list[Measurement]]:
    """(samples stamped at ``time`` or later, samples stamped before it)."""
    fresh = [s for s in samples if s.time >= time - STALE_TOLERANCE_S]
    stale = [s for s in samples if s.time < time - STALE_TOLERANCE_S]
    return fresh, stale


def ekf_fuse(
    state: EkfState, samples: Sequence[Measurement], params: VehicleParams, config: EstimatorConfig,
    now: float | None = None,
) -> EkfState:
    """Fuse samples stamped at the current filter time, in the fixed order gyro, accel, attitude,
    position, velocity (stable within a kind), skipping the ``None`` parts of an ImuSample.

    The gate threshold is refreshed from ``config`` first (so gating can be changed at run
    time). Sample stamps are not checked against ``state.time``: the caller predicts to the
    sample time before fusing. With ``now`` given, samples stamped before ``now`` (delivered late)
    are counted as stale (:func:`ekf_count_stale`) and not fused.
    """
    if now is not None:
        samples, stale = split_stale(samples, now)
        ekf_count_stale(state, stale)
    state.gate_threshold = gate_threshold(config)
    ordered = sorted(samples, key=lambda s: _ORDER[type(s)]) if len(samples) > 1 else samples
    accels: list[ImuSample] = []
    for sample in ordered:
        if isinstance(sample, ImuSample):
            if sample.gyro is not None:
                ekf_update_gyro(state, sample.gyro, sample.gyro_std)
            if sample.accel is not None:
                accels.append(sample)
            continue
        # All gyro updates precede every accel update even with several IMU samples.
        for imu in accels:
            ekf_update_accel(state, imu.accel, imu.accel_std, params)
        accels.clear()
        if isinstance(sample, AttitudeSample):
            ekf_update_attitude(state, sample.quaternion, sample.std)
        elif isinstance(sample, PositionSample):
            ekf_update_position(state, sample.position, sample.std)
        elif isinstance(sample, VelocitySample):
            ekf_update_velocity(state, sample.velocity, sample.std)
    for imu in accels:
        ekf_update_accel(state, imu.accel, imu.accel_std, params)
    return state


# --------------------------------------------------------------------------------------------
# outputs


_TWIST = np.r_[ERR_VEL.start:ERR_VEL.stop, ERR_RATE.start:ERR_RATE.stop]
_POSE = np.r_[ERR_POS.start:ERR_POS.stop, ERR_ATT.start:ERR_ATT.stop]


def twist_covariance(state: EkfState) -> np.ndarray:
    """6x6 covariance of (v^B, ω^B), both in `base_link`: nav_msgs/Odometry twist.covariance."""
    return state.covariance[np.ix_(_TWIST, _TWIST)]


def pose_covariance(state: EkfState) -> np.ndarray:
    """6x6 covariance of (ξ^I, attitude about the *world* axes): Odometry pose.covariance.

    R = R̂ Exp(δθ) = Exp(R̂ δθ) R̂, so the world-frame rotation error is R̂ δθ: the attitude block
    becomes R̂ P_att R̂ᵀ and the position-attitude cross terms P_pa R̂ᵀ.
    """
    transform = np.eye(6)
    transform[3:, 3:] = quat_to_rotmat(state.x[QUAT])
    return transform @ state.covariance[np.ix_(_POSE, _POSE)] @ transform.T


def nees(state: EkfState, x_true: np.ndarray) -> float:
    """Normalized estimation error squared δᵀ P⁻¹ δ with δ = x_true ⊖ x̂ (χ²₁₂ if consistent)."""
    delta = difference(x_true, state.x)
    return float(delta @ np.linalg.solve(state.covariance, delta))
