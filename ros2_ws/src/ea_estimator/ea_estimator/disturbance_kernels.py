"""Compiled kernels of the disturbance-augmented error-state EKF (see :mod:`ea_estimator.ekf_disturbance`).

The error state is 18-dim: the EKF's 12 (δξ, δv^B, δθ, δω^B; :mod:`ea_model.state`) followed by the body-frame
force d_F^B [N] (indices 12-14) and torque d_τ^B [N m] (15-17) that act on the vehicle besides the modelled
wrench (eq:wrench). The nominal disturbance d̂ (6) is written into the external-wrench slots of the filter's own
copy of the packed parameters (``P_EXTERNAL_FORCE``, ``P_EXTERNAL_TORQUE``): the very slots through which the
plant feels ``sim.disturbance`` (ea_sim.plant), so prediction and accelerometer model see d̂ exactly where the
plant's dynamics and IMU see the true disturbance (body force added to f^B, body torque to τ^B, eq:x_dot_big).

Conventions as in :mod:`ea_estimator.ekf_kernels` (whose helpers these kernels call): state and covariance
updated in place, small products written as loops (IEEE-exact, the same in every process), the larger scratch
arrays handed in preallocated (``work``: (WORK_LAYERS, 18, 18)).
"""

from __future__ import annotations

import numpy as np
from ea_model.dynamics import specific_force_into
from ea_model.integrator import propagate_into
from ea_model.jacobians import error_state_jacobians_into
from ea_model.jit import kernel
from ea_model.mixer import saturate_wrench_into
from ea_model.params import P_EXTERNAL_FORCE, P_EXTERNAL_TORQUE, P_INERTIA_INV, P_MASS
from ea_model.rotations import relative_rotation_vector_into
from ea_model.state import retract_into

from ea_estimator.ekf_kernels import (
    ACCEL,
    ATTITUDE,
    BLOCK_ATTITUDE,
    BLOCK_POSITION,
    BLOCK_RATES,
    BLOCK_VELOCITY,
    GYRO,
    MIN_VARIANCE,
    POSITION,
    VELOCITY,
    accel_measurement_into,
    gated_innovation_into,
    transition_matrix_into,
)

BASE_DIM = 12
"""The EKF's error coordinates (δξ, δv^B, δθ, δω^B)."""
DISTURBANCE_DIM = 6
"""Body force d_F^B (3) and body torque d_τ^B (3)."""
AUGMENTED_DIM = BASE_DIM + DISTURBANCE_DIM
BLOCK_FORCE, BLOCK_TORQUE = 12, 15
"""Start of the force and torque blocks in the 18-dim error state."""
WORK_LAYERS = 8
"""Layers of the (WORK_LAYERS, 18, 18) scratch array the kernels take."""


@kernel
def load_disturbance_into(disturbance: np.ndarray, packed: np.ndarray) -> None:
    """packed's external-wrench slots ← d̂ = (d_F^B, d_τ^B): the model then applies it as the plant does."""
    for i in range(3):
        packed[P_EXTERNAL_FORCE + i] = disturbance[i]
        packed[P_EXTERNAL_TORQUE + i] = disturbance[3 + i]


@kernel
def disturbance_input_into(packed: np.ndarray, out: np.ndarray) -> None:
    """B = ∂δẋ/∂d (12x6): a body force enters v̇^B as d_F/m, a body torque enters ω̇^B as J⁻¹ d_τ (eq:x_dot_big).

    Neither depends on the state: both are added to f^B, τ^B (eq:wrench) after every state-dependent term.
    """
    for i in range(BASE_DIM):
        for j in range(DISTURBANCE_DIM):
            out[i, j] = 0.0
    inv_mass = 1.0 / packed[P_MASS]
    for i in range(3):
        out[3 + i, i] = inv_mass
        out[9 + i, 3 + i] = packed[P_INERTIA_INV + i]


@kernel
def augmented_jacobian_into(x: np.ndarray, u_act: np.ndarray, packed: np.ndarray, allocation: np.ndarray,
                            inverse: np.ndarray, jac_f: np.ndarray, jac_g: np.ndarray) -> None:
    """F₁₈ = [[F, B], [0, 0]] (18x18; eq:jacobians with the random-walk disturbance rows zero), G (12x4)."""
    for i in range(AUGMENTED_DIM):
        for j in range(AUGMENTED_DIM):
            jac_f[i, j] = 0.0
    base = np.empty((BASE_DIM, BASE_DIM))
    error_state_jacobians_into(x, u_act, packed, allocation, inverse, base, jac_g)
    for i in range(BASE_DIM):
        for j in range(BASE_DIM):
            jac_f[i, j] = base[i, j]
    inv_mass = 1.0 / packed[P_MASS]
    for i in range(3):
        jac_f[3 + i, BLOCK_FORCE + i] = inv_mass
        jac_f[9 + i, BLOCK_TORQUE + i] = packed[P_INERTIA_INV + i]


@kernel
def augmented_transition_into(jac_f: np.ndarray, input_matrix: np.ndarray, dt: float, phi: np.ndarray,
                              gamma: np.ndarray, work: np.ndarray) -> None:
    """Φ₁₈ = exp(F₁₈ Δt) to third order, in blocks: [[Φ, Γ], [0, I]].

    With A = F Δt and C = B Δt, [[A, C], [0, 0]]^k = [[A^k, A^(k-1) C], [0, 0]], so the third-order series
    gives Φ = I + A + A²/2 + A³/6 (``transition_matrix_into``) and Γ = (I + A/2 + A²/6) C = C + A (C/2 + A C/6).
    ``phi`` (12x12), ``gamma`` (12x6) out; ``work``: (3, 12, 12).
    """
    transition_matrix_into(jac_f, dt, phi, work[0:2])
    inner = work[2, :, 0:DISTURBANCE_DIM]
    for i in range(BASE_DIM):  # C/2 + A C/6
        for j in range(DISTURBANCE_DIM):
            total = 0.0
            for m in range(BASE_DIM):
                total += jac_f[i, m] * input_matrix[m, j]
            inner[i, j] = 0.5 * input_matrix[i, j] * dt + total * dt * dt / 6.0
    for i in range(BASE_DIM):  # C + A (C/2 + A C/6)
        for j in range(DISTURBANCE_DIM):
            total = 0.0
            for m in range(BASE_DIM):
                total += jac_f[i, m] * inner[m, j]
            gamma[i, j] = input_matrix[i, j] * dt + total * dt


@kernel
def copy_marginal_into(covariance: np.ndarray, marginal: np.ndarray) -> None:
    """marginal (12x12) ← the (δξ, δv, δθ, δω) block of the 18x18 covariance (the EKF's P)."""
    for i in range(BASE_DIM):
        for j in range(BASE_DIM):
            marginal[i, j] = covariance[i, j]


@kernel
def predict_augmented_kernel(
    x: np.ndarray, disturbance: np.ndarray, covariance: np.ndarray, marginal: np.ndarray, u_act: np.ndarray,
    u_cmd: np.ndarray, dt: float, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    process_variances: np.ndarray, work: np.ndarray,
) -> None:
    """Propagate (x, d, P₁₈, u_act) over dt with the known command held over the step, in place.

    Nominal: the plant's own step propagate(x̂, u_act, sat(u_cmd), dt) with d̂ in the external-wrench slots of
    ``packed`` (eq:state_space_est plus the disturbance wrench); d̂ is held (random walk: E[d_{k+1}] = d_k).
    Covariance: P ← Φ₁₈ P Φ₁₈ᵀ + Q (eq:error_space, discrete) with Φ₁₈ = [[Φ, Γ], [0, I]] from F at the
    start-of-step estimate (:func:`augmented_transition_into`), Q = diag(process_variances) per step;
    ``marginal`` ← the new 12x12 block.
    """
    load_disturbance_into(disturbance, packed)
    layer = work[0]
    jac_f = layer[0:12, 0:12]
    jac_g = layer[0:12, 12:16]
    input_matrix = work[1, 0:12, 0:6]
    phi = work[1, 0:12, 6:18]
    gamma = work[2, 0:12, 0:6]
    error_state_jacobians_into(x, u_act, packed, allocation, inverse, jac_f, jac_g)  # eq:jacobians
    disturbance_input_into(packed, input_matrix)
    augmented_transition_into(jac_f, input_matrix, dt, phi, gamma, work[3:6, 0:12, 0:12])
    target = work[2, 12, 0:4]
    saturate_wrench_into(u_cmd, packed, allocation, inverse, target)
    propagate_into(x, u_act, target, dt, packed, allocation, inverse, x, u_act)
    rows = work[6, 0:12, :]  # [Φ Γ] P: the first 12 rows of Φ₁₈ P
    for i in range(BASE_DIM):
        for j in range(AUGMENTED_DIM):
            total = 0.0
            for m in range(BASE_DIM):
                total += phi[i, m] * covariance[m, j]
            for m in range(DISTURBANCE_DIM):
                total += gamma[i, m] * covariance[BASE_DIM + m, j]
            rows[i, j] = total
    top = work[7, 0:12, 0:12]  # ([Φ Γ] P) [Φ Γ]ᵀ
    for i in range(BASE_DIM):
        for j in range(BASE_DIM):
            total = 0.0
            for m in range(BASE_DIM):
                total += rows[i, m] * phi[j, m]
            for m in range(DISTURBANCE_DIM):
                total += rows[i, BASE_DIM + m] * gamma[j, m]
            top[i, j] = total
    for i in range(BASE_DIM):
        for j in range(BASE_DIM):
            covariance[i, j] = 0.5 * (top[i, j] + top[j, i])
        covariance[i, i] += process_variances[i]
        for j in range(DISTURBANCE_DIM):  # Φ P_xd + Γ P_dd; the transpose block mirrors it
            covariance[i, BASE_DIM + j] = rows[i, BASE_DIM + j]
            covariance[BASE_DIM + j, i] = rows[i, BASE_DIM + j]
    for i in range(BASE_DIM, AUGMENTED_DIM):  # P_dd + Q_d
        covariance[i, i] += process_variances[i]
    copy_marginal_into(covariance, marginal)


@kernel
def update_augmented_kernel(
    x: np.ndarray, disturbance: np.ndarray, covariance: np.ndarray, residual: np.ndarray, variance: float,
    block: int, jac_h: np.ndarray, gate: float, sensor: int, stats: np.ndarray, last_nis: np.ndarray,
    work: np.ndarray,
) -> bool:
    """One 3-dim Joseph-form update of the 18-state with χ² gate (eq:observer_approx: δ̂ = K ỹ); True if accepted.

    ``ekf_kernels.update_kernel`` on 18 dims: H is the selector of the error block starting at ``block`` or,
    with ``block`` < 0, the dense 3x18 ``jac_h``; K = P Hᵀ S⁻¹ from one solve with S = H P Hᵀ + σ² I; NIS =
    ỹᵀ S⁻¹ ỹ gated against ``gate`` (rejected or NaN: x, d, P untouched). P⁺ = G [(I - K H) P (I - K H)ᵀ +
    σ² K Kᵀ] Gᵀ with the attitude reset G = blockdiag(I₆, G_att, I₉), G_att = I - [δθ̂/2]×, then symmetrized
    (the product (I - K H) P (I - K H)ᵀ evaluated as two rank-3 corrections: the same Joseph form, O(n²) not
    O(n³)); x̂ ← x̂ ⊕ δ̂[0:12], d̂ ← d̂ + δ̂[12:18]. ``work``: (WORK_LAYERS, 18, 18), layers 0-2 used.
    """
    n = AUGMENTED_DIM
    variance = max(variance, MIN_VARIANCE)
    pht = work[0, :, 0:3]  # P Hᵀ (18x3)
    solved = np.empty((3, n + 1))
    if not gated_innovation_into(covariance, residual, variance, block, jac_h, gate, sensor, stats, last_nis, pht,
                                 solved):
        return False
    gain = work[0, :, 3:6]  # K = P Hᵀ S⁻¹ (S symmetric)
    delta = work[0, :, 6]  # K ỹ
    for i in range(n):
        for j in range(3):
            gain[i, j] = solved[j, i]
        delta[i] = pht[i, 0] * solved[0, n] + pht[i, 1] * solved[1, n] + pht[i, 2] * solved[2, n]
    # A P with A = I - K H: P - K (H P), H P = (P Hᵀ)ᵀ
    ap = work[1]
    for i in range(n):
        for j in range(n):
            ap[i, j] = covariance[i, j] - (gain[i, 0] * pht[j, 0] + gain[i, 1] * pht[j, 1]
                                           + gain[i, 2] * pht[j, 2])
    aph = work[0, :, 7:10]  # (A P) Hᵀ
    if block >= 0:
        for i in range(n):
            for j in range(3):
                aph[i, j] = ap[i, block + j]
    else:
        for i in range(n):
            for j in range(3):
                total = 0.0
                for m in range(n):
                    total += ap[i, m] * jac_h[j, m]
                aph[i, j] = total
    product = work[2]  # (A P) Aᵀ + σ² K Kᵀ = A P - (A P Hᵀ) Kᵀ + σ² K Kᵀ
    for i in range(n):
        for j in range(n):
            total = ap[i, j]
            for m in range(3):
                total += (variance * gain[i, m] - aph[i, m]) * gain[j, m]
            product[i, j] = total
    # attitude reset folded in: G product Gᵀ, G = blockdiag(I, I, G_att, I, I)
    h0, h1, h2 = 0.5 * delta[6], 0.5 * delta[7], 0.5 * delta[8]
    g_att = np.array([[1.0, h2, -h1], [-h2, 1.0, h0], [h1, -h0, 1.0]])
    mixed = np.empty(3)
    for j in range(n):  # rows 6-8 ← G_att rows
        for i in range(3):
            mixed[i] = g_att[i, 0] * product[6, j] + g_att[i, 1] * product[7, j] + g_att[i, 2] * product[8, j]
        for i in range(3):
            product[6 + i, j] = mixed[i]
    for i in range(n):  # columns 6-8 ← ... G_attᵀ
        for j in range(3):
            mixed[j] = product[i, 6] * g_att[j, 0] + product[i, 7] * g_att[j, 1] + product[i, 8] * g_att[j, 2]
        for j in range(3):
            product[i, 6 + j] = mixed[j]
    for i in range(n):
        for j in range(n):
            covariance[i, j] = 0.5 * (product[i, j] + product[j, i])
    retract_into(x, delta[0:BASE_DIM], x)  # x̂ ⊕ δ̂
    for i in range(DISTURBANCE_DIM):
        disturbance[i] += delta[BASE_DIM + i]
    return True


@kernel
def accel_augmented_into(
    x: np.ndarray, disturbance: np.ndarray, u_act: np.ndarray, packed: np.ndarray, allocation: np.ndarray,
    inverse: np.ndarray, predicted: np.ndarray, jac_h: np.ndarray, jac_base: np.ndarray,
) -> None:
    """h(x, d) = specific force with d̂_F (eq:load_factor · g): (f_aero + T̂ e_z + d_F)/m, and H (3x18).

    The plant's IMU measures the specific force of the plant's packed parameters, i.e. with its disturbance force
    (ea_sim.sensors); a disturbance torque does not enter it. H = [∂h/∂δ (velocity block, as the EKF's), I/m, 0].
    ``jac_base``: (3, 12) scratch.
    """
    load_disturbance_into(disturbance, packed)
    accel_measurement_into(x, u_act, packed, allocation, inverse, predicted, jac_base)
    for i in range(3):
        for j in range(AUGMENTED_DIM):
            jac_h[i, j] = jac_base[i, j] if j < BASE_DIM else 0.0
        jac_h[i, BLOCK_FORCE + i] = 1.0 / packed[P_MASS]


@kernel
def fuse_augmented_kernel(
    x: np.ndarray, disturbance: np.ndarray, covariance: np.ndarray, marginal: np.ndarray, u_act: np.ndarray,
    imu: np.ndarray, has_imu: bool, position: np.ndarray, has_position: bool, velocity: np.ndarray,
    has_velocity: bool, gate: float, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    stats: np.ndarray, last_nis: np.ndarray, work: np.ndarray,
) -> None:
    """``ekf_kernels.fuse_kernel`` on the 18-state: one step's /imu, /position, /velocity vectors in the fixed order
    gyro, accelerometer, attitude, position, velocity (covariance[0] < 0: not provided); ``marginal`` ← 12x12."""
    residual = np.empty(3)
    jac_h = work[3, 0:3, :]
    if has_imu:
        if imu[16] >= 0.0:  # gyro: h = ω^B
            for i in range(3):
                residual[i] = imu[13 + i] - x[10 + i]
            update_augmented_kernel(x, disturbance, covariance, residual, imu[16], BLOCK_RATES, jac_h, gate, GYRO,
                                    stats, last_nis, work)
        if imu[28] >= 0.0:  # accelerometer: h = specific force with d̂_F
            predicted = np.empty(3)
            accel_augmented_into(x, disturbance, u_act, packed, allocation, inverse, predicted, jac_h,
                                 work[4, 0:3, 0:12])
            for i in range(3):
                residual[i] = imu[25 + i] - predicted[i]
            update_augmented_kernel(x, disturbance, covariance, residual, imu[28], -1, jac_h, gate, ACCEL, stats,
                                    last_nis, work)
        if imu[4] >= 0.0:  # AHRS attitude on SO(3): ỹ = log(q̂* ⊙ q_meas)
            measured = np.array([imu[3], imu[0], imu[1], imu[2]])
            relative_rotation_vector_into(x[6:10], measured, residual)
            update_augmented_kernel(x, disturbance, covariance, residual, imu[4], BLOCK_ATTITUDE, jac_h, gate,
                                    ATTITUDE, stats, last_nis, work)
    if has_position:  # position fix in `world`: h = ξ^I
        for i in range(3):
            residual[i] = position[i] - x[i]
        update_augmented_kernel(x, disturbance, covariance, residual, position[7], BLOCK_POSITION, jac_h, gate,
                                POSITION, stats, last_nis, work)
    if has_velocity:  # body velocity in `base_link`: h = v^B
        for i in range(3):
            residual[i] = velocity[i] - x[3 + i]
        update_augmented_kernel(x, disturbance, covariance, residual, velocity[6], BLOCK_VELOCITY, jac_h, gate,
                                VELOCITY, stats, last_nis, work)
    copy_marginal_into(covariance, marginal)


@kernel
def specific_force_with_disturbance_into(x: np.ndarray, disturbance: np.ndarray, u_act: np.ndarray,
                                         packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
                                         out: np.ndarray) -> None:
    """out = the specific force the model predicts with d̂ (what :func:`accel_augmented_into` compares with)."""
    load_disturbance_into(disturbance, packed)
    specific_force_into(x, u_act, packed, allocation, inverse, out)
