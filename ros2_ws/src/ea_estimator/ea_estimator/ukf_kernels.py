"""Compiled kernels of the scaled unscented Kalman filter (:mod:`ea_estimator.ukf`).

Two layers:

* **The unscented core** (Julier & Uhlmann's unscented transform with van der Merwe's scaled sigma points,
  Wan & van der Merwe 2000), written once for any dimension and any space whose points the caller can
  map to and from offsets in R^n: the weights (:func:`merwe_weights`), the sigma offsets ±columns of
  sqrt((n+λ)P) (:func:`sigma_offsets_into`), the weighted mean and covariance of transformed points
  (:func:`weighted_mean_into`, :func:`weighted_covariance_into`) and the measurement update from the
  residuals of the sigma points (:func:`unscented_correction_into`). On a plain vector space the sigma points
  are m + offset and their deviations p - m (:class:`ea_estimator.ukf.VectorUnscentedFilter`, tested against
  filterpy); on the manifold they are x̂ ⊕ offset and x ⊖ x̂ (below).
* **The filter on the 12-dim error coordinates** of :mod:`ea_model.state` (x = x̂ ⊕ δ, attitude error on the
  right): predict (:func:`ukf_predict_kernel`), one 3-dim sensor update (:func:`ukf_update_kernel`) and
  one step's fusion in the EKF's fixed order (:func:`ukf_fuse_kernel`), with the EKF's measurement models,
  χ² gate, statistics rows and attitude reset (see :mod:`ea_estimator.ekf_kernels`).

Small matrix products are loops (no BLAS, no fastmath): the results are IEEE-exact and the same in every
process. Work arrays come from the caller (the filter preallocates them); the kernels of ea_model they call
allocate their own few small temporaries, as they do in the EKF.
"""

from __future__ import annotations

import math

import numpy as np
from ea_model.dynamics import specific_force_into
from ea_model.integrator import propagate_into
from ea_model.jit import kernel
from ea_model.mixer import saturate_wrench_into
from ea_model.rotations import relative_rotation_vector_into
from ea_model.state import difference_into, retract_into

from ea_estimator.ekf_kernels import (
    ACCEL,
    ACCEPTED,
    ATTITUDE,
    GYRO,
    MIN_VARIANCE,
    POSITION,
    REJECTED,
    VELOCITY,
)

N = 12
"""Dimension of the error coordinates (ea_model.state.ERROR_DIM)."""
SIGMA_COUNT = 2 * N + 1
MEASUREMENT_DIM = 3

MEAN_TOLERANCE = 1.0e-12
"""The manifold mean iteration stops once its attitude step is below this [rad] (the vector parts converge
in one iteration: only the attitude's log/exp make the mean implicit)."""
MAX_MEAN_ITERATIONS = 10

FACTOR_FAILED = -1
"""Returned by :func:`cholesky_lower_into` for a matrix with a NaN or infinite pivot."""

# Rows of the filter's diagnostics counters (int64).
DIAG_CLAMPED_PIVOTS, DIAG_MEAN_ITERATIONS, DIAG_PREDICTIONS = 0, 1, 2
DIAGNOSTICS_SIZE = 3


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(n + λ, Wm, Wc) of the scaled sigma points, λ = α²(n + κ) - n (van der Merwe; filterpy's convention).

    Wm₀ = λ/(n + λ), Wc₀ = Wm₀ + 1 - α² + β, Wm_i = Wc_i = 1/(2(n + λ)) for the 2n points x ± column i of
    sqrt((n + λ) P). Refuses n + κ <= 0 (no real spread) naming the values.
    """
    if not (n >= 1 and n + kappa > 0.0 and alpha > 0.0 and math.isfinite(alpha + beta + kappa)):
        raise ValueError(f"unscented weights: need n >= 1, alpha > 0 and n + kappa > 0; got n = {n}, "
                         f"alpha = {alpha!r}, kappa = {kappa!r}")
    lam = alpha * alpha * (n + kappa) - n
    scale = n + lam
    wm = np.full(2 * n + 1, 0.5 / scale)
    wc = np.full(2 * n + 1, 0.5 / scale)
    wm[0] = lam / scale
    wc[0] = lam / scale + (1.0 - alpha * alpha + beta)
    return scale, wm, wc


# ------------------------------------------------------------------------------------------------ the core


@kernel
def cholesky_lower_into(matrix: np.ndarray, scale: float, factor: np.ndarray) -> int:
    """factor = L, lower triangular, with L Lᵀ = scale · matrix (lower triangle of a symmetric matrix read).

    A pivot <= 0 (a covariance left semi-definite by rounding, e.g. after a near-ideal sensor) zeroes its
    column: that direction gets no sigma spread. Returns the number of such pivots, or FACTOR_FAILED for a
    NaN or infinite pivot.
    """
    n = matrix.shape[0]
    clamped = 0
    for j in range(n):
        pivot = scale * matrix[j, j]
        for k in range(j):
            pivot -= factor[j, k] * factor[j, k]
        if not math.isfinite(pivot):
            return FACTOR_FAILED
        for i in range(j):
            factor[i, j] = 0.0
        if pivot <= 0.0:
            clamped += 1
            for i in range(j, n):
                factor[i, j] = 0.0
            continue
        diagonal = math.sqrt(pivot)
        factor[j, j] = diagonal
        for i in range(j + 1, n):
            total = scale * matrix[i, j]
            for k in range(j):
                total -= factor[i, k] * factor[j, k]
            factor[i, j] = total / diagonal
    return clamped


@kernel
def cholesky_solve_into(factor: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> None:
    """out = (L Lᵀ)⁻¹ rhs for a lower-triangular L with a nonzero diagonal (forward, then back substitution)."""
    m = factor.shape[0]
    for i in range(m):
        total = rhs[i]
        for k in range(i):
            total -= factor[i, k] * out[k]
        out[i] = total / factor[i, i]
    for i in range(m - 1, -1, -1):
        total = out[i]
        for k in range(i + 1, m):
            total -= factor[k, i] * out[k]
        out[i] = total / factor[i, i]


@kernel
def sigma_offsets_into(covariance: np.ndarray, scale: float, factor: np.ndarray, offsets: np.ndarray) -> int:
    """offsets (2n+1, n): row 0 = 0, rows 1..n = +columns of L, rows n+1..2n = -columns, L Lᵀ = scale · P.

    The sigma points are mean + offset (vector space) or x̂ ⊕ offset (manifold). Returns what
    :func:`cholesky_lower_into` returns (clamped pivots, or FACTOR_FAILED).
    """
    n = covariance.shape[0]
    status = cholesky_lower_into(covariance, scale, factor)
    for j in range(n):
        offsets[0, j] = 0.0
    for i in range(n):
        for j in range(n):
            offsets[1 + i, j] = factor[j, i]
            offsets[1 + n + i, j] = -factor[j, i]
    return status


@kernel
def weighted_mean_into(points: np.ndarray, weights: np.ndarray, out: np.ndarray) -> None:
    """out = Σ_i w_i points_i (rows of ``points``)."""
    count, dim = points.shape
    for j in range(dim):
        total = 0.0
        for i in range(count):
            total += weights[i] * points[i, j]
        out[j] = total


@kernel
def weighted_covariance_into(deviations: np.ndarray, center: np.ndarray, weights: np.ndarray,
                             out: np.ndarray) -> None:
    """out = Σ_i w_i (d_i - c)(d_i - c)ᵀ over the rows d_i of ``deviations`` (exactly symmetric)."""
    count, dim = deviations.shape
    for a in range(dim):
        for b in range(a, dim):
            total = 0.0
            for i in range(count):
                total += weights[i] * (deviations[i, a] - center[a]) * (deviations[i, b] - center[b])
            out[a, b] = total
            out[b, a] = total


@kernel
def unscented_correction_into(
    offsets: np.ndarray, residuals: np.ndarray, wm: np.ndarray, wc: np.ndarray, noise: np.ndarray, gate: float,
    covariance: np.ndarray, correction: np.ndarray, gain_work: np.ndarray, square_work: np.ndarray,
    vector_work: np.ndarray,
) -> float:
    """One unscented measurement update from the residuals e_i = z ⊖ h(χ_i) of the sigma points χ_i = m ⊕ offset_i.

    Innovation ỹ = Σ Wm e_i (= z - ẑ), S = Σ Wc (e_i - ỹ)(e_i - ỹ)ᵀ + R, cross covariance
    C = Σ Wc offset_i (h_i - ẑ)ᵀ = -Σ Wc offset_i (e_i - ỹ)ᵀ, K = C S⁻¹ (eq:observer_approx: δ̂ = K ỹ).
    Returns NIS = ỹᵀ S⁻¹ ỹ (NaN if S is not positive definite). Only if NIS <= ``gate``: ``correction`` = K ỹ
    (the caller applies it: m + δ̂ or x̂ ⊕ δ̂) and P ← P - K S Kᵀ (written as P - (K Cᵀ + C Kᵀ)/2, K S = C);
    otherwise P is untouched. Work: ``gain_work`` (2, n, m) for C and K, ``square_work`` (2, m, m) for S and
    its Cholesky factor, ``vector_work`` (2, m) for ỹ and S⁻¹ ỹ.
    """
    count, n = offsets.shape
    m = residuals.shape[1]
    cross = gain_work[0]
    gain = gain_work[1]
    innovation_covariance = square_work[0]
    innovation_factor = square_work[1]
    innovation = vector_work[0]
    solved = vector_work[1]
    weighted_mean_into(residuals, wm, innovation)
    weighted_covariance_into(residuals, innovation, wc, innovation_covariance)
    for a in range(m):
        for b in range(m):
            innovation_covariance[a, b] += noise[a, b]
    for a in range(n):
        for b in range(m):
            total = 0.0
            for i in range(count):
                total -= wc[i] * offsets[i, a] * (residuals[i, b] - innovation[b])
            cross[a, b] = total
    if cholesky_lower_into(innovation_covariance, 1.0, innovation_factor) != 0:
        return math.nan  # S not positive definite: no gate decision possible, the caller rejects
    cholesky_solve_into(innovation_factor, innovation, solved)
    nis = 0.0
    for a in range(m):
        nis += innovation[a] * solved[a]
    if not nis <= gate:  # also rejects NaN
        return nis
    for a in range(n):
        cholesky_solve_into(innovation_factor, cross[a], gain[a])  # row a of K = C S⁻¹ (S symmetric)
        total = 0.0
        for b in range(m):
            total += cross[a, b] * solved[b]
        correction[a] = total
    for a in range(n):
        for b in range(a, n):
            total = 0.0
            for c in range(m):
                total += gain[a, c] * cross[b, c] + cross[a, c] * gain[b, c]
            value = covariance[a, b] - 0.5 * total
            covariance[a, b] = value
            covariance[b, a] = value
    return nis


# ------------------------------------------------------------------------------------------------ the manifold


@kernel
def manifold_mean_into(sigmas: np.ndarray, wm: np.ndarray, mean: np.ndarray, deviations: np.ndarray,
                       mean_deviation: np.ndarray) -> int:
    """The weighted mean of 13-states on the manifold, iterated: m ← m ⊕ Σ Wm (χ_i ⊖ m) from m = χ₀.

    Gauss-Newton on Σ Wm |χ_i ⊖ m|² (the weighted Karcher mean): stops when the attitude step is below
    MEAN_TOLERANCE (the vector parts are exact after the first step) or after MAX_MEAN_ITERATIONS. On return
    ``deviations`` = χ_i ⊖ m_prev of the last iterate m_prev and ``mean_deviation`` = their weighted mean
    (m = m_prev ⊕ mean_deviation): d_i - mean_deviation are the deviations from m, exactly in the vector parts
    and to O(|step| |δθ_i|) <= 1e-12 |δθ_i| in attitude. Returns the number of iterations.
    """
    count = sigmas.shape[0]
    for j in range(mean.shape[0]):
        mean[j] = sigmas[0, j]
    iterations = 0
    while iterations < MAX_MEAN_ITERATIONS:
        for i in range(count):
            difference_into(sigmas[i], mean, deviations[i])
        weighted_mean_into(deviations, wm, mean_deviation)
        retract_into(mean, mean_deviation, mean)
        iterations += 1
        step = math.sqrt(mean_deviation[6] ** 2 + mean_deviation[7] ** 2 + mean_deviation[8] ** 2)
        if step <= MEAN_TOLERANCE:
            break
    return iterations


@kernel
def attitude_reset_into(covariance: np.ndarray, delta_attitude: np.ndarray) -> None:
    """P ← G P Gᵀ, G = blockdiag(I, I, G_att, I), G_att = I - [δθ̂/2]×: the covariance carried to the error
    coordinates of x̂ ⊕ δ̂ (the EKF's reset Jacobian, ea_estimator.ekf.reset_jacobian_attitude), symmetrized."""
    h0, h1, h2 = 0.5 * delta_attitude[0], 0.5 * delta_attitude[1], 0.5 * delta_attitude[2]
    for j in range(N):  # rows 6..8: G_att P[6:9, :]
        p6, p7, p8 = covariance[6, j], covariance[7, j], covariance[8, j]
        covariance[6, j] = p6 + h2 * p7 - h1 * p8
        covariance[7, j] = -h2 * p6 + p7 + h0 * p8
        covariance[8, j] = h1 * p6 - h0 * p7 + p8
    for i in range(N):  # columns 6..8: P[:, 6:9] G_attᵀ
        p6, p7, p8 = covariance[i, 6], covariance[i, 7], covariance[i, 8]
        covariance[i, 6] = p6 + h2 * p7 - h1 * p8
        covariance[i, 7] = -h2 * p6 + p7 + h0 * p8
        covariance[i, 8] = h1 * p6 - h0 * p7 + p8
    for i in range(N):
        for j in range(i + 1, N):
            value = 0.5 * (covariance[i, j] + covariance[j, i])
            covariance[i, j] = value
            covariance[j, i] = value


@kernel
def measurement_residual_into(
    sensor: int, state: np.ndarray, u_act: np.ndarray, measured: np.ndarray, packed: np.ndarray,
    allocation: np.ndarray, inverse: np.ndarray, out: np.ndarray,
) -> None:
    """out = z ⊖ h(x) of one sensor at the 13-state ``state``: the EKF's measurement models (ekf_kernels).

    gyro ω^B, accelerometer specific force f^B/m (eq:load_factor · g, with the filter's u_act), attitude
    log(q* ⊙ q_meas) on SO(3) (``measured`` = (w, x, y, z)), position ξ^I, body velocity v^B.
    """
    if sensor == GYRO:
        for i in range(3):
            out[i] = measured[i] - state[10 + i]
    elif sensor == ACCEL:
        specific_force_into(state, u_act, packed, allocation, inverse, out)
        for i in range(3):
            out[i] = measured[i] - out[i]
    elif sensor == ATTITUDE:
        relative_rotation_vector_into(state[6:10], measured, out)
    elif sensor == POSITION:
        for i in range(3):
            out[i] = measured[i] - state[i]
    else:  # VELOCITY
        for i in range(3):
            out[i] = measured[i] - state[3 + i]


@kernel
def ukf_predict_kernel(
    x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray, u_cmd: np.ndarray, dt: float, packed: np.ndarray,
    allocation: np.ndarray, inverse: np.ndarray, process_variances: np.ndarray, scale: float, wm: np.ndarray,
    wc: np.ndarray, sigmas: np.ndarray, offsets: np.ndarray, deviations: np.ndarray, factor: np.ndarray,
    vectors: np.ndarray, diagnostics: np.ndarray,
) -> None:
    """Propagate (x̂, P, u_act) over dt with the known command held over the step, in place (eq:state_space_est).

    χ_i = x̂ ⊕ offset_i, each propagated exactly as the EKF propagates its nominal: the plant's
    propagate(χ_i, u_act, sat(u_cmd), dt) (actuator lag and saturation known, u_act carries no uncertainty).
    x̂ ← the manifold mean of the propagated points (:func:`manifold_mean_into`), P ← Σ Wc (χ'_i ⊖ x̂)(·)ᵀ + Q,
    Q = diag(process_variances) per step (the plant's x ← x ⊕ w after its step, as in the EKF).
    Work: sigmas (2n+1, 13), offsets and deviations (2n+1, 12), factor (12, 12), vectors (4, 13).
    """
    status = sigma_offsets_into(covariance, scale, factor, offsets)
    if status == FACTOR_FAILED:
        raise ValueError("UKF predict: the covariance has a NaN or infinite entry")
    diagnostics[DIAG_CLAMPED_PIVOTS] += status
    target = vectors[3, 0:4]
    u_next = vectors[3, 4:8]
    saturate_wrench_into(u_cmd, packed, allocation, inverse, target)
    for i in range(sigmas.shape[0]):
        retract_into(x, offsets[i], sigmas[i])
        propagate_into(sigmas[i], u_act, target, dt, packed, allocation, inverse, sigmas[i], u_next)
    for i in range(4):
        u_act[i] = u_next[i]  # the same for every sigma point: the lag does not depend on the state
    mean = vectors[0]
    mean_deviation = vectors[1, 0:N]
    diagnostics[DIAG_MEAN_ITERATIONS] += manifold_mean_into(sigmas, wm, mean, deviations, mean_deviation)
    diagnostics[DIAG_PREDICTIONS] += 1
    for j in range(x.shape[0]):
        x[j] = mean[j]
    weighted_covariance_into(deviations, mean_deviation, wc, covariance)
    for i in range(N):
        covariance[i, i] += process_variances[i]


@kernel
def ukf_update_kernel(
    x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray, sensor: int, measured: np.ndarray, variance: float,
    gate: float, stats: np.ndarray, last_nis: np.ndarray, scale: float, wm: np.ndarray, wc: np.ndarray,
    packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray, sigmas: np.ndarray, offsets: np.ndarray,
    residuals: np.ndarray, factor: np.ndarray, vectors: np.ndarray, noise: np.ndarray, gain_work: np.ndarray,
    square_work: np.ndarray, vector_work: np.ndarray, diagnostics: np.ndarray,
) -> bool:
    """One 3-dim unscented update of ``sensor`` with σ² I₃ noise and the χ² gate, in place; True if accepted.

    Sigma points χ_i = x̂ ⊕ offset_i from the current P; residuals z ⊖ h(χ_i) (:func:`measurement_residual_into`);
    :func:`unscented_correction_into`; NIS recorded in ``last_nis[sensor]`` and the decision in
    ``stats[sensor, ACCEPTED | REJECTED]`` as ekf_kernels.update_kernel does. Accepted: x̂ ← x̂ ⊕ δ̂ and P carried
    to the new error coordinates with the attitude reset Jacobian (:func:`attitude_reset_into`). A rejected
    (or NaN) innovation leaves x̂ and P untouched. ``measured``: 3 values, or the quaternion (w, x, y, z).
    """
    status = sigma_offsets_into(covariance, scale, factor, offsets)
    if status == FACTOR_FAILED:
        raise ValueError("UKF update: the covariance has a NaN or infinite entry")
    diagnostics[DIAG_CLAMPED_PIVOTS] += status
    for i in range(sigmas.shape[0]):
        retract_into(x, offsets[i], sigmas[i])
        measurement_residual_into(sensor, sigmas[i], u_act, measured, packed, allocation, inverse, residuals[i])
    variance = max(variance, MIN_VARIANCE)
    for i in range(MEASUREMENT_DIM):
        for j in range(MEASUREMENT_DIM):
            noise[i, j] = variance if i == j else 0.0
    correction = vectors[2, 0:N]
    nis = unscented_correction_into(offsets, residuals, wm, wc, noise, gate, covariance, correction, gain_work,
                                    square_work, vector_work)
    last_nis[sensor] = nis
    if not nis <= gate:  # also rejects NaN innovations
        stats[sensor, REJECTED] += 1
        return False
    stats[sensor, ACCEPTED] += 1
    attitude_reset_into(covariance, correction[6:9])
    retract_into(x, correction, x)  # x̂ ⊕ δ̂
    return True


@kernel
def ukf_fuse_kernel(
    x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray, imu: np.ndarray, has_imu: bool, position: np.ndarray,
    has_position: bool, velocity: np.ndarray, has_velocity: bool, gate: float, packed: np.ndarray,
    allocation: np.ndarray, inverse: np.ndarray, stats: np.ndarray, last_nis: np.ndarray, scale: float,
    wm: np.ndarray, wc: np.ndarray, sigmas: np.ndarray, offsets: np.ndarray, residuals: np.ndarray,
    factor: np.ndarray, vectors: np.ndarray, noise: np.ndarray, gain_work: np.ndarray, square_work: np.ndarray,
    vector_work: np.ndarray, diagnostics: np.ndarray,
) -> None:
    """Fuse one step's messages (float vectors of /imu, /position, /velocity) in the EKF's fixed order gyro,
    accelerometer, attitude, position, velocity; as ekf_kernels.fuse_kernel, a quantity whose covariance[0] < 0
    is not provided (REP-145) and the variance is the covariance's first element."""
    measured = vectors[3, 0:4]
    if has_imu:
        if imu[16] >= 0.0:  # gyro
            for i in range(3):
                measured[i] = imu[13 + i]
            ukf_update_kernel(x, covariance, u_act, GYRO, measured, imu[16], gate, stats, last_nis, scale, wm, wc,
                              packed, allocation, inverse, sigmas, offsets, residuals, factor, vectors, noise,
                              gain_work, square_work, vector_work, diagnostics)
        if imu[28] >= 0.0:  # accelerometer
            for i in range(3):
                measured[i] = imu[25 + i]
            ukf_update_kernel(x, covariance, u_act, ACCEL, measured, imu[28], gate, stats, last_nis, scale, wm, wc,
                              packed, allocation, inverse, sigmas, offsets, residuals, factor, vectors, noise,
                              gain_work, square_work, vector_work, diagnostics)
        if imu[4] >= 0.0:  # AHRS attitude: message (x, y, z, w) -> (w, x, y, z)
            measured[0], measured[1], measured[2], measured[3] = imu[3], imu[0], imu[1], imu[2]
            ukf_update_kernel(x, covariance, u_act, ATTITUDE, measured, imu[4], gate, stats, last_nis, scale, wm,
                              wc, packed, allocation, inverse, sigmas, offsets, residuals, factor, vectors, noise,
                              gain_work, square_work, vector_work, diagnostics)
    if has_position:  # position fix in `world`
        for i in range(3):
            measured[i] = position[i]
        ukf_update_kernel(x, covariance, u_act, POSITION, measured, position[7], gate, stats, last_nis, scale, wm,
                          wc, packed, allocation, inverse, sigmas, offsets, residuals, factor, vectors, noise,
                          gain_work, square_work, vector_work, diagnostics)
    if has_velocity:  # body velocity in `base_link`
        for i in range(3):
            measured[i] = velocity[i]
        ukf_update_kernel(x, covariance, u_act, VELOCITY, measured, velocity[6], gate, stats, last_nis, scale, wm,
                          wc, packed, allocation, inverse, sigmas, offsets, residuals, factor, vectors, noise,
                          gain_work, square_work, vector_work, diagnostics)
