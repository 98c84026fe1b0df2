"""Compiled kernels of the error-state EKF: prediction, the five 3-dim Joseph updates, the outputs.

The filter (see :mod:`ea_estimator.ekf` for the maths and the conventions) keeps the nominal
estimate ``x`` (13), the error covariance ``P`` (12x12) and the modelled actuator state ``u_act``
(4) in preallocated arrays that these kernels update in place. Small matrix products are written
as loops (no BLAS): results are IEEE-exact and the same in every process.
"""

from __future__ import annotations

import math

import numpy as np
from ea_model.dynamics import specific_force_into
from ea_model.integrator import propagate_into
from ea_model.jacobians import error_state_jacobians_into
from ea_model.jit import kernel
from ea_model.mixer import effective_wrench_into, saturate_wrench_into
from ea_model.params import P_DRAG, P_MASS
from ea_model.rotations import quat_to_rotmat_into, relative_rotation_vector_into
from ea_model.state import retract_into

N = 12
MIN_VARIANCE = 1e-24
"""Floor on a measurement variance so that S = H P Hᵀ + R stays positive definite for 'ideal' sensors."""

# Sensor rows of the statistics arrays, in the fixed fusion order.
GYRO, ACCEL, ATTITUDE, POSITION, VELOCITY = 0, 1, 2, 3, 4
SENSOR_COUNT = 5
ACCEPTED, REJECTED, STALE = 0, 1, 2

# Error-coordinate blocks (start index) of the selector measurements.
BLOCK_POSITION, BLOCK_VELOCITY, BLOCK_ATTITUDE, BLOCK_RATES = 0, 3, 6, 9


@kernel
def _matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a @ b (square n x n, n = len(out): every filter's error-state size)."""
    n = out.shape[0]
    for i in range(n):
        for j in range(n):
            total = 0.0
            for m in range(n):
                total += a[i, m] * b[m, j]
            out[i, j] = total


@kernel
def _sandwich(a: np.ndarray, p: np.ndarray, tmp: np.ndarray, out: np.ndarray) -> None:
    """out = a @ p @ a.T (square n x n), via tmp = a @ p."""
    _matmul(a, p, tmp)
    n = out.shape[0]
    for i in range(n):
        for j in range(n):
            total = 0.0
            for m in range(n):
                total += tmp[i, m] * a[j, m]
            out[i, j] = total


@kernel
def transition_matrix_into(jac_f: np.ndarray, dt: float, phi: np.ndarray, work: np.ndarray) -> None:
    """phi = I + A + A²/2 + A³/6 with A = F Δt (Horner form: I + A (I + A (I + A/3) / 2)); work: (2, N, N)."""
    a = work[0]
    inner = work[1]
    for i in range(N):
        for j in range(N):
            a[i, j] = jac_f[i, j] * dt
    for i in range(N):
        for j in range(N):
            inner[i, j] = a[i, j] / 3.0 + (1.0 if i == j else 0.0)
    _matmul(a, inner, phi)  # A (I + A/3)
    for i in range(N):
        for j in range(N):
            inner[i, j] = phi[i, j] / 2.0 + (1.0 if i == j else 0.0)
    _matmul(a, inner, phi)  # A (I + A (I + A/3) / 2)
    for i in range(N):
        phi[i, i] += 1.0


@kernel
def predict_kernel(
    x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray, u_cmd: np.ndarray, dt: float, packed: np.ndarray,
    allocation: np.ndarray, inverse: np.ndarray, process_variances: np.ndarray, work: np.ndarray,
    continuous_jacobian: bool = False,
) -> None:
    """Propagate (x, P, u_act) over dt with the known command held over the step, in place.

    Nominal: the plant's own prediction propagate(x̂, u_act, sat(u_cmd), dt) (eq:state_space_est
    with ℓ = 0). Covariance: P ← Φ P Φᵀ + Q (eq:error_space, discrete), Φ from F (eq:jacobians) at
    the start-of-step estimate and actuator state; Q = diag(process_variances) per step.
    ``continuous_jacobian``: P ← F P Fᵀ + Q with F itself in place of Φ (the public code's S_Solve.m 27).
    ``work``: (5, 12, 12).
    """
    jac_f = work[0]
    jac_g = work[1, :, 0:4]
    phi = work[2]
    error_state_jacobians_into(x, u_act, packed, allocation, inverse, jac_f, jac_g)  # eq:jacobians
    if continuous_jacobian:
        for i in range(N):
            for j in range(N):
                phi[i, j] = jac_f[i, j]
    else:
        transition_matrix_into(jac_f, dt, phi, work[3:5])
    target = np.empty(4)
    saturate_wrench_into(u_cmd, packed, allocation, inverse, target)
    propagate_into(x, u_act, target, dt, packed, allocation, inverse, x, u_act)
    product = work[3]
    _sandwich(phi, covariance, work[4], product)  # eq:error_space, discrete
    for i in range(N):
        product[i, i] += process_variances[i]
    for i in range(N):
        for j in range(N):
            covariance[i, j] = 0.5 * (product[i, j] + product[j, i])


@kernel
def _solve3(s: np.ndarray, rhs: np.ndarray, out: np.ndarray) -> bool:
    """out = s^-1 rhs for a 3x3 s and a (3, M) rhs by Gaussian elimination with partial pivoting; False if singular."""
    a = s.copy()
    b = rhs.copy()
    m = b.shape[1]
    for col in range(3):
        pivot = col
        for row in range(col + 1, 3):
            if abs(a[row, col]) > abs(a[pivot, col]):
                pivot = row
        if not abs(a[pivot, col]) > 0.0:
            return False
        if pivot != col:
            for j in range(3):
                a[col, j], a[pivot, j] = a[pivot, j], a[col, j]
            for j in range(m):
                b[col, j], b[pivot, j] = b[pivot, j], b[col, j]
        for row in range(col + 1, 3):
            factor = a[row, col] / a[col, col]
            for j in range(col, 3):
                a[row, j] -= factor * a[col, j]
            for j in range(m):
                b[row, j] -= factor * b[col, j]
    for row in range(2, -1, -1):
        for j in range(m):
            total = b[row, j]
            for c in range(row + 1, 3):
                total -= a[row, c] * out[c, j]
            out[row, j] = total / a[row, row]
    return True


@kernel
def gated_innovation_into(
    covariance: np.ndarray, residual: np.ndarray, variance: float, block: int, jac_h: np.ndarray, gate: float,
    sensor: int, stats: np.ndarray, last_nis: np.ndarray, pht: np.ndarray, solved: np.ndarray,
) -> bool:
    """The gate of a 3-dim update, shared by every error-state size n = len(P): P Hᵀ into ``pht`` (n x 3), one
    solve of S = H P Hᵀ + σ² I for [S⁻¹ (P Hᵀ)ᵀ | S⁻¹ ỹ] into ``solved`` (3 x n+1), NIS = ỹᵀ S⁻¹ ỹ into
    ``last_nis[sensor]`` and the accepted/rejected count; True if NIS ≤ ``gate`` (NaN is rejected).

    H is the selector of the error block starting at ``block`` or, with ``block`` < 0, the dense 3 x n ``jac_h``;
    ``variance`` is σ² after the :data:`MIN_VARIANCE` floor.
    """
    n = covariance.shape[0]
    if block >= 0:
        for i in range(n):
            for j in range(3):
                pht[i, j] = covariance[i, block + j]
    else:
        for i in range(n):
            for j in range(3):
                total = 0.0
                for m in range(n):
                    total += covariance[i, m] * jac_h[j, m]
                pht[i, j] = total
    s = np.empty((3, 3))
    if block >= 0:
        for i in range(3):
            for j in range(3):
                s[i, j] = pht[block + i, j]
    else:
        for i in range(3):
            for j in range(3):
                total = 0.0
                for m in range(n):
                    total += jac_h[i, m] * pht[m, j]
                s[i, j] = total
    for i in range(3):
        s[i, i] += variance
    rhs = np.empty((3, n + 1))
    for i in range(3):
        for j in range(n):
            rhs[i, j] = pht[j, i]
        rhs[i, n] = residual[i]
    nis = math.nan
    if _solve3(s, rhs, solved):
        nis = residual[0] * solved[0, n] + residual[1] * solved[1, n] + residual[2] * solved[2, n]
    last_nis[sensor] = nis
    if not nis <= gate:  # also rejects NaN innovations
        stats[sensor, REJECTED] += 1
        return False
    stats[sensor, ACCEPTED] += 1
    return True


@kernel
def update_kernel(
    x: np.ndarray, covariance: np.ndarray, residual: np.ndarray, variance: float, block: int, jac_h: np.ndarray,
    gate: float, sensor: int, stats: np.ndarray, last_nis: np.ndarray, work: np.ndarray,
) -> bool:
    """One 3-dim Joseph-form update with χ² gate (eq:observer_approx: δ̂ = K ỹ), in place; True if accepted.

    H is the selector of the error block starting at ``block`` (H = [0 .. I .. 0]) or, with
    ``block`` < 0, the dense 3x12 ``jac_h``. K = P Hᵀ S⁻¹ from one solve with S = H P Hᵀ + σ² I;
    NIS = ỹᵀ S⁻¹ ỹ is gated against ``gate``. P⁺ = (I - K H) P (I - K H)ᵀ + σ² K Kᵀ, carried to
    the new attitude error with the reset Jacobian G_att = I - [δθ̂/2]× (applied), then symmetrized;
    x̂ ← x̂ ⊕ δ̂. A rejected (or NaN) innovation leaves x and P untouched. ``work``: (3, 12, 12).
    """
    variance = max(variance, MIN_VARIANCE)
    pht = np.empty((N, 3))
    solved = np.empty((3, N + 1))
    if not gated_innovation_into(covariance, residual, variance, block, jac_h, gate, sensor, stats, last_nis, pht,
                                 solved):
        return False
    gain = np.empty((N, 3))  # K = P Hᵀ S⁻¹ (S symmetric)
    for i in range(N):
        for j in range(3):
            gain[i, j] = solved[j, i]
    delta = np.empty(N)  # K ỹ
    for i in range(N):
        delta[i] = pht[i, 0] * solved[0, N] + pht[i, 1] * solved[1, N] + pht[i, 2] * solved[2, N]
    a = work[0]
    for i in range(N):
        for j in range(N):
            a[i, j] = 1.0 if i == j else 0.0
    if block >= 0:
        for i in range(N):
            for j in range(3):
                a[i, block + j] -= gain[i, j]
    else:
        for i in range(N):
            for j in range(N):
                a[i, j] -= gain[i, 0] * jac_h[0, j] + gain[i, 1] * jac_h[1, j] + gain[i, 2] * jac_h[2, j]
    # Reset folded in: P⁺ = (G A) P (G A)ᵀ + σ² (G K)(G K)ᵀ, G = blockdiag(I, I, G_att, I).
    h0, h1, h2 = 0.5 * delta[6], 0.5 * delta[7], 0.5 * delta[8]
    g_att = np.array([[1.0, h2, -h1], [-h2, 1.0, h0], [h1, -h0, 1.0]])
    rows = np.empty((3, N))
    for i in range(3):
        for j in range(N):
            rows[i, j] = g_att[i, 0] * a[6, j] + g_att[i, 1] * a[7, j] + g_att[i, 2] * a[8, j]
    for i in range(3):
        for j in range(N):
            a[6 + i, j] = rows[i, j]
    gain_rows = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            gain_rows[i, j] = g_att[i, 0] * gain[6, j] + g_att[i, 1] * gain[7, j] + g_att[i, 2] * gain[8, j]
    for i in range(3):
        for j in range(3):
            gain[6 + i, j] = gain_rows[i, j]
    product = work[1]
    _sandwich(a, covariance, work[2], product)  # Joseph form
    for i in range(N):
        for j in range(N):
            product[i, j] += variance * (gain[i, 0] * gain[j, 0] + gain[i, 1] * gain[j, 1] + gain[i, 2] * gain[j, 2])
    for i in range(N):
        for j in range(N):
            covariance[i, j] = 0.5 * (product[i, j] + product[j, i])
    retract_into(x, delta, x)  # x̂ ⊕ δ̂
    return True


@kernel
def accel_measurement_into(
    x: np.ndarray, u_act: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    predicted: np.ndarray, jac_h: np.ndarray,
) -> None:
    """h(x) = specific_force(x, u_act) (eq:load_factor · g) and H = ∂h/∂δ (3x12: only the velocity block).

    f^B/m = (f_aero(v^B) + e_z T̂(u, v^B_z)) / m depends on the error only through δv (drag and, if
    enabled, the induced-drag thrust correction); attitude and rates do not enter it.
    """
    specific_force_into(x, u_act, packed, allocation, inverse, predicted)
    wrench = np.empty(4)
    d_vz = np.empty(4)
    d_wrench = np.empty((4, 4))
    effective_wrench_into(u_act, x[5], packed, allocation, inverse, wrench, d_vz, d_wrench)
    mass = packed[P_MASS]
    v0, v1, v2 = x[3], x[4], x[5]
    velocity = (v0, v1, v2)
    speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    jac_h[:, :] = 0.0
    for i in range(3):
        for j in range(3):
            d_force = 0.0
            if speed > 0.0:
                d_force = -packed[P_DRAG + i] * ((speed if i == j else 0.0) + velocity[i] * velocity[j] / speed)
            if i == 2 and j == 2:
                d_force += d_vz[0]
            jac_h[i, 3 + j] = d_force / mass


@kernel
def fuse_kernel(
    x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray, imu: np.ndarray, has_imu: bool, position: np.ndarray,
    has_position: bool, velocity: np.ndarray, has_velocity: bool, gate: float, packed: np.ndarray,
    allocation: np.ndarray, inverse: np.ndarray, stats: np.ndarray, last_nis: np.ndarray, work: np.ndarray,
) -> None:
    """Fuse one step's messages (float vectors of /imu, /position, /velocity) in the fixed order gyro,
    accelerometer, attitude, position, velocity; a quantity with covariance[0] < 0 is not provided."""
    residual = np.empty(3)
    jac_h = np.zeros((3, N))
    if has_imu:
        if imu[16] >= 0.0:  # gyro: h(x) = ω^B, H = [0 0 0 I]
            for i in range(3):
                residual[i] = imu[13 + i] - x[10 + i]
            update_kernel(x, covariance, residual, imu[16], BLOCK_RATES, jac_h, gate, GYRO, stats, last_nis, work)
        if imu[28] >= 0.0:  # accelerometer: h(x) = specific force
            predicted = np.empty(3)
            accel_measurement_into(x, u_act, packed, allocation, inverse, predicted, jac_h)
            for i in range(3):
                residual[i] = imu[25 + i] - predicted[i]
            update_kernel(x, covariance, residual, imu[28], -1, jac_h, gate, ACCEL, stats, last_nis, work)
        if imu[4] >= 0.0:  # AHRS attitude on SO(3): ỹ = log(q̂* ⊙ q_meas), H = [0 0 I 0]
            measured = np.array([imu[3], imu[0], imu[1], imu[2]])
            relative_rotation_vector_into(x[6:10], measured, residual)
            update_kernel(x, covariance, residual, imu[4], BLOCK_ATTITUDE, jac_h, gate, ATTITUDE, stats, last_nis,
                          work)
    if has_position:  # position fix in `world`: h(x) = ξ^I, H = [I 0 0 0]
        for i in range(3):
            residual[i] = position[i] - x[i]
        update_kernel(x, covariance, residual, position[7], BLOCK_POSITION, jac_h, gate, POSITION, stats, last_nis,
                      work)
    if has_velocity:  # body velocity in `base_link`: h(x) = v^B, H = [0 I 0 0]
        for i in range(3):
            residual[i] = velocity[i] - x[3 + i]
        update_kernel(x, covariance, residual, velocity[6], BLOCK_VELOCITY, jac_h, gate, VELOCITY, stats, last_nis,
                      work)


# Error-coordinate indices of the Odometry covariance blocks.
_POSE_INDEX = (0, 1, 2, 6, 7, 8)
_TWIST_INDEX = (3, 4, 5, 9, 10, 11)


@kernel
def odometry_into(x: np.ndarray, covariance: np.ndarray, odometry: np.ndarray) -> None:
    """The odometry vector (85, nav_msgs/Odometry order) of the estimate.

    Pose covariance: (ξ^I, attitude about the *world* axes). R = R̂ Exp(δθ) = Exp(R̂ δθ) R̂, so the
    world-frame rotation error is R̂ δθ: the attitude block becomes R̂ P_att R̂ᵀ and the
    position-attitude cross terms P_pa R̂ᵀ. Twist covariance: (v^B, ω^B), both in `base_link`, as is.
    """
    rotation = np.empty((3, 3))
    quat_to_rotmat_into(x[6:10], rotation)
    transform = np.zeros((6, 6))
    for i in range(3):
        transform[i, i] = 1.0
        for j in range(3):
            transform[3 + i, 3 + j] = rotation[i, j]
    block = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            block[i, j] = covariance[_POSE_INDEX[i], _POSE_INDEX[j]]
    tmp = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            total = 0.0
            for m in range(6):
                total += transform[i, m] * block[m, j]
            tmp[i, j] = total
    for i in range(6):
        for j in range(6):
            total = 0.0
            for m in range(6):
                total += tmp[i, m] * transform[j, m]
            odometry[7 + 6 * i + j] = total
            odometry[49 + 6 * i + j] = covariance[_TWIST_INDEX[i], _TWIST_INDEX[j]]
    for i in range(3):
        odometry[i] = x[i]
        odometry[43 + i] = x[3 + i]
        odometry[46 + i] = x[10 + i]
    odometry[3], odometry[4], odometry[5], odometry[6] = x[7], x[8], x[9], x[6]
