"""Compiled kernels of the right-invariant EKF on SE_2(3) (ea_estimator.iekf has the maths and conventions).

State: the group element X̂ = [[R̂, v̂, p̂], [0, 1, 0], [0, 0, 1]] (5x5, ``group``: attitude body → world, world
velocity, world position) and the 9x9 covariance of the invariant error ζ = (θ, ν, ρ) with X = exp(ζ) X̂ (true
X; ζ ordered attitude, velocity, position, each in `world`). The IMU is the input, held in ``inputs``:

* ``inputs[0:3]`` gyro ω_m [rad/s], ``inputs[3:6]`` accelerometer f_m [m/s²] (body frame), the newest samples;
* ``inputs[6]``, ``inputs[7]``: their per-sample variances (from the message covariances);
* ``inputs[8]``: the step of the newest gyro sample, ``inputs[9]``: the steps between its last two samples.

Like ea_estimator.ekf_kernels the small products are loops (no BLAS, IEEE-exact, the same in every process),
and the kernels allocate nothing: their scratch arrays are the caller's (``work``: (5, 9, 9), ``small``:
(6, 3, 3), ``panels``: (3, 9, 3), ``vectors``: (2, 9), ``jac_h``: (3, 9), ``noise_map``: (9, 15)).
"""

from __future__ import annotations

import math

import numpy as np
from ea_model.jit import kernel
from ea_model.rotations import quat_to_rotmat_into, relative_rotation_vector_into, rotmat_to_quat_into

from ea_estimator.ekf_kernels import (
    ACCEL,
    ACCEPTED,
    ATTITUDE,
    GYRO,
    MIN_VARIANCE,
    POSITION,
    REJECTED,
    VELOCITY,
    _matmul,
    _sandwich,
)

DIM = 9
"""Dimension of the invariant error ζ = (θ, ν, ρ)."""
THETA, NU, RHO = 0, 3, 6
"""Start index of the attitude, velocity and position blocks of ζ."""
NOISE_SOURCES = 15
"""Columns of the noise map: gyro, accelerometer, plant position, plant body velocity, plant attitude."""
INPUTS_SIZE = 10
IN_GYRO, IN_ACCEL, IN_GYRO_VARIANCE, IN_ACCEL_VARIANCE, IN_LAST_STEP, IN_HOLD_STEPS = 0, 3, 6, 7, 8, 9
SERIES_ANGLE = 0.1
"""Below this angle [rad] the SO(3) coefficients are their Taylor series (truncation < 1e-20)."""


@kernel
def so3_coefficients(angle: float) -> tuple[float, float, float, float]:
    """(a, b, c, d) = (sin θ/θ, (1 - cos θ)/θ², (θ - sin θ)/θ³, (θ² + 2 cos θ - 2)/(2 θ⁴)) at θ = ``angle``.

    With K = [φ]×, |φ| = θ: Exp(φ) = I + a K + b K², Γ₁(φ) = Σ Kⁿ/(n+1)! = I + b K + c K² (the left Jacobian),
    Γ₂(φ) = Σ Kⁿ/(n+2)! = I/2 + c K + d K². Near zero the closed forms cancel: series to θ⁸ there.
    """
    if angle < SERIES_ANGLE:
        t2 = angle * angle
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)))
        b = 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0))))
        c = (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0 * (1.0 - t2 / 110.0)))) / 6.0
        d = (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0 * (1.0 - t2 / 132.0)))) / 24.0
        return a, b, c, d
    s, co = math.sin(angle), math.cos(angle)
    half = math.sin(0.5 * angle)
    t2 = angle * angle
    return s / angle, 2.0 * half * half / t2, (angle - s) / (t2 * angle), (t2 + 2.0 * co - 2.0) / (2.0 * t2 * t2)


@kernel
def _skew_into(x: float, y: float, z: float, out: np.ndarray) -> None:
    """out = [(x, y, z)]×."""
    out[0, 0], out[0, 1], out[0, 2] = 0.0, -z, y
    out[1, 0], out[1, 1], out[1, 2] = z, 0.0, -x
    out[2, 0], out[2, 1], out[2, 2] = -y, x, 0.0


@kernel
def so3_exp_integrals_into(x: float, y: float, z: float, rotation: np.ndarray, gamma1: np.ndarray,
                           gamma2: np.ndarray) -> None:
    """rotation = Exp(φ), gamma1 = Γ₁(φ), gamma2 = Γ₂(φ) for φ = (x, y, z) (see :func:`so3_coefficients`).

    With a body rate ω and specific force f held over dt: R(dt) = R Exp(ω dt), ∫ R(s) f ds = R Γ₁(ω dt) f dt,
    ∬ R(s) f ds² = R Γ₂(ω dt) f dt².
    """
    sq = x * x + y * y + z * z
    a, b, c, d = so3_coefficients(math.sqrt(sq))
    phi = (x, y, z)
    for i in range(3):
        for j in range(3):
            square = phi[i] * phi[j] - (sq if i == j else 0.0)  # K² = φ φᵀ - θ² I
            rotation[i, j] = b * square
            gamma1[i, j] = c * square
            gamma2[i, j] = d * square
    # + the K terms (K = [φ]×) and the identity parts
    rotation[0, 1] -= a * z
    rotation[0, 2] += a * y
    rotation[1, 0] += a * z
    rotation[1, 2] -= a * x
    rotation[2, 0] -= a * y
    rotation[2, 1] += a * x
    gamma1[0, 1] -= b * z
    gamma1[0, 2] += b * y
    gamma1[1, 0] += b * z
    gamma1[1, 2] -= b * x
    gamma1[2, 0] -= b * y
    gamma1[2, 1] += b * x
    gamma2[0, 1] -= c * z
    gamma2[0, 2] += c * y
    gamma2[1, 0] += c * z
    gamma2[1, 2] -= c * x
    gamma2[2, 0] -= c * y
    gamma2[2, 1] += c * x
    for i in range(3):
        rotation[i, i] += 1.0
        gamma1[i, i] += 1.0
        gamma2[i, i] += 0.5


@kernel
def se23_exp_into(xi: np.ndarray, out: np.ndarray, small: np.ndarray) -> None:
    """out (5x5) = exp(ξ) of ξ = (θ, ν, ρ): [[Exp(θ), Γ₁(θ) ν, Γ₁(θ) ρ], [0, 1, 0], [0, 0, 1]]. small: (3, 3, 3)."""
    so3_exp_integrals_into(xi[0], xi[1], xi[2], small[0], small[1], small[2])
    for i in range(5):
        for j in range(5):
            out[i, j] = 1.0 if i == j else 0.0
    for i in range(3):
        for j in range(3):
            out[i, j] = small[0, i, j]
        out[i, 3] = small[1, i, 0] * xi[3] + small[1, i, 1] * xi[4] + small[1, i, 2] * xi[5]
        out[i, 4] = small[1, i, 0] * xi[6] + small[1, i, 1] * xi[7] + small[1, i, 2] * xi[8]


@kernel
def propagate_group_into(group: np.ndarray, gyro: np.ndarray, accel: np.ndarray, dt: float, gravity: float,
                         small: np.ndarray) -> None:
    """X̂ ← Γ f₀(X̂) Υ over dt, in place: the exact solution of Ṙ = R [ω_m]×, v̇ = R f_m + g, ṗ = v with the
    IMU sample (ω_m, f_m) held over the step and g = (0, 0, -gravity).

    R⁺ = R Exp(ω dt), v⁺ = v + R Γ₁(ω dt) f dt + g dt, p⁺ = p + v dt + R Γ₂(ω dt) f dt² + g dt²/2: the product
    of Γ = (I, g dt, g dt²/2), the automorphism f₀(R, v, p) = (R, v, p + v dt) and the body-frame increment
    Υ = (Exp(ω dt), Γ₁ f dt, Γ₂ f dt²), which makes the error propagation exact (iekf module docstring).
    ``small``: (6, 3, 3).
    """
    so3_exp_integrals_into(gyro[0] * dt, gyro[1] * dt, gyro[2] * dt, small[0], small[1], small[2])
    increment = small[3]  # column 0: Δv = Γ₁ f dt, column 1: Δp = Γ₂ f dt²
    for i in range(3):
        increment[i, 0] = dt * (small[1, i, 0] * accel[0] + small[1, i, 1] * accel[1] + small[1, i, 2] * accel[2])
        increment[i, 1] = dt * dt * (small[2, i, 0] * accel[0] + small[2, i, 1] * accel[1]
                                     + small[2, i, 2] * accel[2])
    rotated = small[4]  # R Δv, R Δp in columns 0, 1; R Exp(ω dt) below
    for i in range(3):
        for c in range(2):
            rotated[i, c] = (group[i, 0] * increment[0, c] + group[i, 1] * increment[1, c]
                             + group[i, 2] * increment[2, c])
    for i in range(3):
        g_i = -gravity if i == 2 else 0.0
        group[i, 4] += group[i, 3] * dt + rotated[i, 1] + 0.5 * g_i * dt * dt
        group[i, 3] += rotated[i, 0] + g_i * dt
    new_rotation = small[5]
    for i in range(3):
        for j in range(3):
            new_rotation[i, j] = (group[i, 0] * small[0, 0, j] + group[i, 1] * small[0, 1, j]
                                  + group[i, 2] * small[0, 2, j])
    for i in range(3):
        for j in range(3):
            group[i, j] = new_rotation[i, j]


@kernel
def transition_into(dt: float, gravity: float, phi: np.ndarray) -> None:
    """phi = Φ(dt) = exp(A dt) of the invariant error, ζ_{k+1} = Φ ζ_k (noise-free, exact for any ζ).

    A = [[0, 0, 0], [[g]×, 0, 0], [0, I, 0]] in (θ, ν, ρ) is nilpotent, so
    Φ = [[I, 0, 0], [dt [g]×, I, 0], [dt²/2 [g]×, dt I, I]]: it does not depend on the state or the IMU.
    """
    for i in range(DIM):
        for j in range(DIM):
            phi[i, j] = 1.0 if i == j else 0.0
    # [g]× for g = (0, 0, -gravity): [[0, gravity, 0], [-gravity, 0, 0], [0, 0, 0]]
    phi[NU + 0, THETA + 1] = dt * gravity
    phi[NU + 1, THETA + 0] = -dt * gravity
    phi[RHO + 0, THETA + 1] = 0.5 * dt * dt * gravity
    phi[RHO + 1, THETA + 0] = -0.5 * dt * dt * gravity
    for i in range(3):
        phi[RHO + i, NU + i] = dt


@kernel
def group_from_state_into(x: np.ndarray, group: np.ndarray) -> None:
    """X̂ of a 13-state (ξ^I, v^B, q, ω^B): R = R(q), v = R v^B (world), p = ξ^I."""
    for i in range(5):
        for j in range(5):
            group[i, j] = 1.0 if i == j else 0.0
    quat_to_rotmat_into(x[6:10], group[0:3, 0:3])
    for i in range(3):
        group[i, 3] = group[i, 0] * x[3] + group[i, 1] * x[4] + group[i, 2] * x[5]
        group[i, 4] = x[i]


@kernel
def error_map_into(group: np.ndarray, out: np.ndarray) -> None:
    """out (9x9) = M = ∂δ/∂ζ at ζ = 0: the EKF error δ = (δp, δv^B, δθ) of X = exp(ζ) X̂ (iekf docstring).

    δp = -[p̂]× θ + ρ, δv^B = R̂ᵀ ν, δθ = R̂ᵀ θ (rows δp, δv^B, δθ; columns θ, ν, ρ).
    """
    for i in range(DIM):
        for j in range(DIM):
            out[i, j] = 0.0
    _skew_into(-group[0, 4], -group[1, 4], -group[2, 4], out[0:3, 0:3])
    for i in range(3):
        out[i, RHO + i] = 1.0
        for j in range(3):
            out[3 + i, NU + j] = group[j, i]
            out[6 + i, THETA + j] = group[j, i]


@kernel
def error_map_inverse_into(group: np.ndarray, out: np.ndarray) -> None:
    """out = M⁻¹: θ = R̂ δθ, ν = R̂ δv^B, ρ = δp + [p̂]× R̂ δθ (rows θ, ν, ρ; columns δp, δv^B, δθ)."""
    for i in range(DIM):
        for j in range(DIM):
            out[i, j] = 0.0
    px, py, pz = group[0, 4], group[1, 4], group[2, 4]
    for i in range(3):
        out[RHO + i, i] = 1.0
        for j in range(3):
            out[THETA + i, 6 + j] = group[i, j]
            out[NU + i, 3 + j] = group[i, j]
    for j in range(3):  # [p]× R, row by row: (p × R e_j)
        r0, r1, r2 = group[0, j], group[1, j], group[2, j]
        out[RHO + 0, 6 + j] = py * r2 - pz * r1
        out[RHO + 1, 6 + j] = pz * r0 - px * r2
        out[RHO + 2, 6 + j] = px * r1 - py * r0


@kernel
def invariant_covariance_into(group: np.ndarray, covariance12: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """out (9x9) = M⁻¹ P_δ M⁻ᵀ: the covariance of ζ of the (δp, δv^B, δθ) block of a 12x12 EKF-form covariance
    (:func:`error_map_inverse_into`), symmetrized. work: (3+, 9, 9)."""
    inverse_map, block = work[0], work[1]
    error_map_inverse_into(group, inverse_map)
    for i in range(DIM):
        for j in range(DIM):
            block[i, j] = covariance12[i, j]
    _sandwich(inverse_map, block, work[2], out)
    for i in range(DIM):
        for j in range(i + 1, DIM):
            mean = 0.5 * (out[i, j] + out[j, i])
            out[i, j] = mean
            out[j, i] = mean


@kernel
def reorthonormalize_into(group: np.ndarray, quaternion: np.ndarray) -> None:
    """quaternion = q(R̂) (w >= 0, unit), and R̂ ← R(q): keeps R̂ on SO(3) to rounding after many products."""
    rotmat_to_quat_into(group[0:3, 0:3], quaternion)
    quat_to_rotmat_into(quaternion, group[0:3, 0:3])


@kernel
def outputs_into(group: np.ndarray, covariance: np.ndarray, inputs: np.ndarray, x: np.ndarray,
                 covariance12: np.ndarray, work: np.ndarray) -> None:
    """The EKF-form outputs of X̂ (R̂ on SO(3), q̂ already in x[6:10]): x = (p̂, R̂ᵀ v̂, q̂, ω̂ = ω_m) and the 12x12
    covariance in δ = (δp, δv^B, δθ, δω): M P Mᵀ (:func:`error_map_into`), the ω block the gyro variance, no
    cross terms (the held gyro sample's noise has not entered the state yet). work: (2+, 9, 9)."""
    for i in range(3):
        x[i] = group[i, 4]
        x[3 + i] = group[0, i] * group[0, 3] + group[1, i] * group[1, 3] + group[2, i] * group[2, 3]
        x[10 + i] = inputs[IN_GYRO + i]
    error_map = work[0]
    error_map_into(group, error_map)
    _matmul(error_map, covariance, work[1])
    for i in range(DIM):
        for j in range(DIM):
            total = 0.0
            for m in range(DIM):
                total += work[1, i, m] * error_map[j, m]
            covariance12[i, j] = total
    for i in range(12):
        for j in range(9, 12):
            covariance12[i, j] = 0.0
            covariance12[j, i] = 0.0
    for i in range(9, 12):
        covariance12[i, i] = inputs[IN_GYRO_VARIANCE]
    for i in range(DIM):  # exact symmetry of the published covariance
        for j in range(i + 1, DIM):
            mean = 0.5 * (covariance12[i, j] + covariance12[j, i])
            covariance12[i, j] = mean
            covariance12[j, i] = mean


@kernel
def noise_map_into(group: np.ndarray, inputs: np.ndarray, plant_stds: np.ndarray, dt: float,
                   noise_map: np.ndarray) -> None:
    """noise_map B (9x15) with Q = B Bᵀ the per-step noise of ζ at X̂ = X̂_{k+1} (iekf module docstring).

    Columns: gyro (Ad_X̂ [I; 0; 0] √c_g), accelerometer (Ad_X̂ [0; I; dt/2 I] √c_a), then the plant's per-step
    disturbance x ← x ⊕ w in position, body velocity and attitude mapped by M⁻¹ (σ_p, σ_v, σ_θ); c = σ² dt T
    with T the IMU sample period (the hold), so that a held sample's noise sums to σ² T² over its hold.
    """
    hold = inputs[IN_HOLD_STEPS] * dt
    sg = math.sqrt(max(inputs[IN_GYRO_VARIANCE], 0.0) * dt * hold)
    sa = math.sqrt(max(inputs[IN_ACCEL_VARIANCE], 0.0) * dt * hold)
    sp, sv, st = plant_stds[0], plant_stds[1], plant_stds[2]
    for i in range(DIM):
        for j in range(NOISE_SOURCES):
            noise_map[i, j] = 0.0
    vx, vy, vz = group[0, 3], group[1, 3], group[2, 3]
    px, py, pz = group[0, 4], group[1, 4], group[2, 4]
    for j in range(3):
        r0, r1, r2 = group[0, j], group[1, j], group[2, j]
        # [v]× R e_j and [p]× R e_j
        vr0, vr1, vr2 = vy * r2 - vz * r1, vz * r0 - vx * r2, vx * r1 - vy * r0
        pr0, pr1, pr2 = py * r2 - pz * r1, pz * r0 - px * r2, px * r1 - py * r0
        column = (r0, r1, r2)
        v_column = (vr0, vr1, vr2)
        p_column = (pr0, pr1, pr2)
        for i in range(3):
            noise_map[THETA + i, j] = sg * column[i]  # gyro: Ad_X̂ columns of θ
            noise_map[NU + i, j] = sg * v_column[i]
            noise_map[RHO + i, j] = sg * p_column[i]
            noise_map[NU + i, 3 + j] = sa * column[i]  # accelerometer: ε = (0, n dt, n dt²/2)
            noise_map[RHO + i, 3 + j] = sa * 0.5 * dt * column[i]
            noise_map[NU + i, 9 + j] = sv * column[i]  # plant: ν = R̂ δv^B
            noise_map[THETA + i, 12 + j] = st * column[i]  # plant: θ = R̂ δθ, ρ ∋ [p̂]× R̂ δθ
            noise_map[RHO + i, 12 + j] = st * p_column[i]
        noise_map[RHO + j, 6 + j] = sp  # plant: ρ ∋ δp


@kernel
def predict_kernel(group: np.ndarray, covariance: np.ndarray, transition: np.ndarray, inputs: np.ndarray,
                   plant_stds: np.ndarray, dt: float, gravity: float, x: np.ndarray, covariance12: np.ndarray,
                   work: np.ndarray, small: np.ndarray, noise_map: np.ndarray) -> None:
    """One step dt with the held IMU sample, in place: P ← Φ P Φᵀ + B Bᵀ (B at X̂_{k+1}), X̂ ← the exact
    propagation; then the EKF-form outputs x, covariance12."""
    _sandwich(transition, covariance, work[0], work[1])
    propagate_group_into(group, inputs[IN_GYRO:IN_GYRO + 3], inputs[IN_ACCEL:IN_ACCEL + 3], dt, gravity, small)
    reorthonormalize_into(group, x[6:10])
    noise_map_into(group, inputs, plant_stds, dt, noise_map)
    for i in range(DIM):
        for j in range(i, DIM):
            total = 0.0
            for m in range(NOISE_SOURCES):
                total += noise_map[i, m] * noise_map[j, m]
            value = 0.5 * (work[1, i, j] + work[1, j, i]) + total
            covariance[i, j] = value
            covariance[j, i] = value
    outputs_into(group, covariance, inputs, x, covariance12, work)


@kernel
def _cholesky3(s: np.ndarray) -> tuple[bool, float, float, float, float, float, float]:
    """S = L Lᵀ for a 3x3 S: (ok, l00, l10, l11, l20, l21, l22); ok is False unless S is positive definite."""
    d0 = s[0, 0]
    if not d0 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    l00 = math.sqrt(d0)
    l10, l20 = s[1, 0] / l00, s[2, 0] / l00
    d1 = s[1, 1] - l10 * l10
    if not d1 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    l11 = math.sqrt(d1)
    l21 = (s[2, 1] - l20 * l10) / l11
    d2 = s[2, 2] - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return True, l00, l10, l11, l20, l21, math.sqrt(d2)


@kernel
def _solve_into(l00: float, l10: float, l11: float, l20: float, l21: float, l22: float, b0: float, b1: float,
                b2: float, out: np.ndarray, row: int) -> None:
    """out[row] = S⁻¹ b with S = L Lᵀ (forward, then back substitution)."""
    y0 = b0 / l00
    y1 = (b1 - l10 * y0) / l11
    y2 = (b2 - l20 * y0 - l21 * y1) / l22
    z2 = y2 / l22
    z1 = (y1 - l21 * z2) / l11
    z0 = (y0 - l10 * z1 - l20 * z2) / l00
    out[row, 0], out[row, 1], out[row, 2] = z0, z1, z2


@kernel
def inject_into(group: np.ndarray, mu: np.ndarray, small: np.ndarray) -> None:
    """X̂ ← exp(μ) X̂: R̂ ← E R̂, v̂ ← E v̂ + Γ₁ μ_ν, p̂ ← E p̂ + Γ₁ μ_ρ with E = Exp(μ_θ), Γ₁ = Γ₁(μ_θ).

    small: (6, 3, 3); the new top three rows of X̂ are built in small[4] (R̂) and small[5] (columns v̂, p̂).
    """
    so3_exp_integrals_into(mu[0], mu[1], mu[2], small[0], small[1], small[2])
    e, g1, rotation, translation = small[0], small[1], small[4], small[5]
    for i in range(3):
        for j in range(3):
            rotation[i, j] = e[i, 0] * group[0, j] + e[i, 1] * group[1, j] + e[i, 2] * group[2, j]
        for c in range(2):
            column = 3 + c
            offset = NU if c == 0 else RHO
            translation[i, c] = (e[i, 0] * group[0, column] + e[i, 1] * group[1, column] + e[i, 2] * group[2, column]
                                 + g1[i, 0] * mu[offset] + g1[i, 1] * mu[offset + 1] + g1[i, 2] * mu[offset + 2])
    for i in range(3):
        for j in range(3):
            group[i, j] = rotation[i, j]
        group[i, 3] = translation[i, 0]
        group[i, 4] = translation[i, 1]


@kernel
def update_kernel(group: np.ndarray, covariance: np.ndarray, residual: np.ndarray, variance: float,
                  jac_h: np.ndarray, gate: float, sensor: int, stats: np.ndarray, last_nis: np.ndarray,
                  work: np.ndarray, small: np.ndarray, panels: np.ndarray, vectors: np.ndarray) -> bool:
    """One 3-dim Joseph-form update of ζ with the dense H (3x9) ``jac_h`` and χ² gate, in place; True if accepted.

    S = H P Hᵀ + σ² I, NIS = ỹᵀ S⁻¹ ỹ against ``gate`` (a rejected or NaN innovation leaves X̂ and P untouched);
    K = P Hᵀ S⁻¹, μ = K ỹ; P⁺ = (G A) P (G A)ᵀ + σ² (G K)(G K)ᵀ with A = I - K H and the reset Jacobian
    G = I + ad_μ / 2 (ζ⁺ = log(exp(ζ) exp(-μ)) to first order in ζ - μ, BCH); X̂ ← exp(μ) X̂.
    """
    variance = max(variance, MIN_VARIANCE)
    pht, gain, shifted = panels[0], panels[1], panels[2]
    for i in range(DIM):
        for j in range(3):
            total = 0.0
            for m in range(DIM):
                total += covariance[i, m] * jac_h[j, m]
            pht[i, j] = total
    s = small[0]
    for i in range(3):
        for j in range(3):
            total = 0.0
            for m in range(DIM):
                total += jac_h[i, m] * pht[m, j]
            s[i, j] = total
    for i in range(3):
        for j in range(i + 1, 3):
            mean = 0.5 * (s[i, j] + s[j, i])
            s[i, j] = mean
            s[j, i] = mean
        s[i, i] += variance
    ok, l00, l10, l11, l20, l21, l22 = _cholesky3(s)
    nis = math.nan
    weights = small[1]
    if ok:
        _solve_into(l00, l10, l11, l20, l21, l22, residual[0], residual[1], residual[2], weights, 0)
        nis = residual[0] * weights[0, 0] + residual[1] * weights[0, 1] + residual[2] * weights[0, 2]
    last_nis[sensor] = nis
    if not nis <= gate:  # also rejects NaN innovations and a singular S
        stats[sensor, REJECTED] += 1
        return False
    stats[sensor, ACCEPTED] += 1
    mu = vectors[0]
    for i in range(DIM):
        _solve_into(l00, l10, l11, l20, l21, l22, pht[i, 0], pht[i, 1], pht[i, 2], gain, i)  # K = P Hᵀ S⁻¹
        mu[i] = gain[i, 0] * residual[0] + gain[i, 1] * residual[1] + gain[i, 2] * residual[2]
    a = work[0]
    for i in range(DIM):
        for j in range(DIM):
            a[i, j] = (1.0 if i == j else 0.0) - (gain[i, 0] * jac_h[0, j] + gain[i, 1] * jac_h[1, j]
                                                  + gain[i, 2] * jac_h[2, j])
    # G = I + ad_μ/2, ad_μ = [[[θ]×, 0, 0], [[ν]×, [θ]×, 0], [[ρ]×, 0, [θ]×]]: G A into work[1], G K into shifted
    ad = small[2:5]  # [θ]×, [ν]×, [ρ]× of μ/2
    _skew_into(0.5 * mu[0], 0.5 * mu[1], 0.5 * mu[2], ad[0])
    _skew_into(0.5 * mu[3], 0.5 * mu[4], 0.5 * mu[5], ad[1])
    _skew_into(0.5 * mu[6], 0.5 * mu[7], 0.5 * mu[8], ad[2])
    ga = work[1]
    for block in range(3):
        for i in range(3):
            row = 3 * block + i
            for j in range(DIM):
                total = a[row, j] + ad[0, i, 0] * a[3 * block, j] + ad[0, i, 1] * a[3 * block + 1, j] \
                    + ad[0, i, 2] * a[3 * block + 2, j]
                if block > 0:
                    total += ad[block, i, 0] * a[0, j] + ad[block, i, 1] * a[1, j] + ad[block, i, 2] * a[2, j]
                ga[row, j] = total
            for j in range(3):
                total = gain[row, j] + ad[0, i, 0] * gain[3 * block, j] + ad[0, i, 1] * gain[3 * block + 1, j] \
                    + ad[0, i, 2] * gain[3 * block + 2, j]
                if block > 0:
                    total += ad[block, i, 0] * gain[0, j] + ad[block, i, 1] * gain[1, j] \
                        + ad[block, i, 2] * gain[2, j]
                shifted[row, j] = total
    product = work[2]
    _sandwich(ga, covariance, work[3], product)  # Joseph form
    for i in range(DIM):
        for j in range(i, DIM):
            total = variance * (shifted[i, 0] * shifted[j, 0] + shifted[i, 1] * shifted[j, 1]
                                + shifted[i, 2] * shifted[j, 2])
            value = 0.5 * (product[i, j] + product[j, i]) + total
            covariance[i, j] = value
            covariance[j, i] = value
    inject_into(group, mu, small)
    return True


@kernel
def fuse_kernel(group: np.ndarray, covariance: np.ndarray, inputs: np.ndarray, step: int, imu: np.ndarray,
                has_imu: bool, position: np.ndarray, has_position: bool, velocity: np.ndarray, has_velocity: bool,
                gate: float, stats: np.ndarray, last_nis: np.ndarray, x: np.ndarray, covariance12: np.ndarray,
                work: np.ndarray, small: np.ndarray, panels: np.ndarray, vectors: np.ndarray,
                jac_h: np.ndarray) -> None:
    """One step's messages (float vectors of /imu, /position, /velocity), in ea_estimator.ekf_kernels.fuse_kernel's
    fixed order: gyro and accelerometer (taken as the input held over the next step, counted accepted, NIS NaN),
    AHRS attitude, position, body velocity; a quantity with covariance[0] < 0 is not provided. Then the outputs.

    Measurement Jacobians in ζ (X = exp(ζ) X̂, first order): attitude ỹ = log(q̂* q_m) ≈ R̂ᵀ θ, H = [R̂ᵀ, 0, 0];
    position ỹ = y - p̂ ≈ ρ - [p̂]× θ, H = [-[p̂]×, 0, I]; body velocity ỹ = y - R̂ᵀ v̂ ≈ R̂ᵀ ν, H = [0, R̂ᵀ, 0].
    """
    residual = vectors[1]
    if has_imu:
        if imu[16] >= 0.0:
            if inputs[IN_LAST_STEP] >= 0.0 and step > inputs[IN_LAST_STEP]:
                inputs[IN_HOLD_STEPS] = step - inputs[IN_LAST_STEP]
            inputs[IN_LAST_STEP] = step
            for i in range(3):
                inputs[IN_GYRO + i] = imu[13 + i]
            inputs[IN_GYRO_VARIANCE] = imu[16]
            stats[GYRO, ACCEPTED] += 1
            last_nis[GYRO] = math.nan
        if imu[28] >= 0.0:
            for i in range(3):
                inputs[IN_ACCEL + i] = imu[25 + i]
            inputs[IN_ACCEL_VARIANCE] = imu[28]
            stats[ACCEL, ACCEPTED] += 1
            last_nis[ACCEL] = math.nan
        if imu[4] >= 0.0:
            estimate = vectors[0, 0:4]
            measured = vectors[0, 4:8]
            rotmat_to_quat_into(group[0:3, 0:3], estimate)
            measured[0], measured[1], measured[2], measured[3] = imu[3], imu[0], imu[1], imu[2]
            relative_rotation_vector_into(estimate, measured, residual)
            for i in range(3):
                for j in range(DIM):
                    jac_h[i, j] = group[j, i] if j < 3 else 0.0
            update_kernel(group, covariance, residual, imu[4], jac_h, gate, ATTITUDE, stats, last_nis, work, small,
                          panels, vectors)
    if has_position:
        for i in range(3):
            residual[i] = position[i] - group[i, 4]
        for i in range(3):
            for j in range(DIM):
                jac_h[i, j] = 0.0
            jac_h[i, RHO + i] = 1.0
        _skew_into(-group[0, 4], -group[1, 4], -group[2, 4], small[5])
        for i in range(3):
            for j in range(3):
                jac_h[i, THETA + j] = small[5, i, j]
        update_kernel(group, covariance, residual, position[7], jac_h, gate, POSITION, stats, last_nis, work, small,
                      panels, vectors)
    if has_velocity:
        for i in range(3):
            residual[i] = velocity[i] - (group[0, i] * group[0, 3] + group[1, i] * group[1, 3]
                                         + group[2, i] * group[2, 3])
            for j in range(DIM):
                jac_h[i, j] = group[j - NU, i] if NU <= j < RHO else 0.0
        update_kernel(group, covariance, residual, velocity[6], jac_h, gate, VELOCITY, stats, last_nis, work, small,
                      panels, vectors)
    reorthonormalize_into(group, x[6:10])
    outputs_into(group, covariance, inputs, x, covariance12, work)
