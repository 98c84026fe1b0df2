"""Compiled kernels of the geometric SE(3) tracking controller (Lee, Leok & McClamroch 2010; t:paradigms, GC).

The maths and its conventions are documented in :mod:`ea_controller.geometric`. Frames: world ENU (e_3 up),
body FLU, R body to world, so Lee's NED law reads f = A · R e_3 with A = -k_x e_x - k_v e_v + m g e_3 + m ẍ_d.
Inputs are the float vectors the controller receives (odometry, setpoint: :mod:`ea_model.reference_state`);
every output and every intermediate goes into arrays the caller preallocates (this module allocates nothing;
the project's dynamics and mixer kernels it calls keep their own small scratch arrays).
"""

from __future__ import annotations

import math

import numpy as np
from ea_model.integrator import actuator_step_into
from ea_model.jit import kernel
from ea_model.mixer import is_saturated_kernel, saturate_wrench_into
from ea_model.params import P_GRAVITY, P_INERTIA, P_MASS, P_MAX_ROTOR_THRUST
from ea_model.rotations import quat_components_to_rotmat_into
from ea_model.state import state_from_odometry_into

from ea_controller.control_kernels import (
    G_ATTITUDE,
    G_MAX_THRUST_FRACTION,
    G_POSITION,
    G_RATE,
    G_VELOCITY,
    GAINS_SIZE,
    OK,
    awareness_into,
    correlation_into,
    correlation_statistics_into,
    limit_thrust_vector_into,
    model_acceleration_into,
)
from ea_controller.diagnostics import (
    D_DELTA_NORM,
    D_DET_CORRELATION,
    D_EA,
    D_EA_CHANGE,
    D_RHO_VV_MAX,
    D_RHO_VV_MEAN,
    D_RHO_VW_MAX,
    D_RHO_VW_MEAN,
    D_RHO_WW_MAX,
    D_RHO_WW_MEAN,
    D_SATURATED,
    D_THRUST_CAPPED,
)

# Gains vector (GeometricConfig.packed): K_p, K_v (world axes), K_R, K_Ω (body axes), max_thrust_fraction, in the
# flatness law's layout (control_kernels.G_*).
GEOMETRIC_GAINS_SIZE = GAINS_SIZE

# Rotation workspace (FRAMES_SHAPE): R̂, R_ref (setpoint attitude), R_d (Lee's desired attitude), C = R̂ᵀ R_d.
F_ATTITUDE, F_REFERENCE, F_DESIRED, F_RELATIVE = 0, 1, 2, 3
FRAMES_SHAPE = (4, 3, 3)

# Vector workspace (VECTORS_SHAPE): ẋ̂, Δ(η), a zero Δ (the nominal law beside the aware one), the errors.
V_XDOT, V_AWARENESS, V_ZERO, V_ERRORS = 0, 1, 2, 3
VECTORS_SHAPE = (4, 6)

# Matrix workspace (MATRICES_SHAPE): Σ, Σ̄, and the elimination copy for det Σ̄.
M_COVARIANCE, M_CORRELATION, M_ELIMINATION = 0, 1, 2
MATRICES_SHAPE = (3, 6, 6)

# The error vector V_ERRORS of the last law evaluation: e_R (0:3), e_Ω (3:6).


@kernel
def quaternion_rotation_into(w: float, x: float, y: float, z: float, rotation: np.ndarray) -> None:
    """rotation = R(q) (body to world) of the quaternion (w, x, y, z), normalised first (ea_model's R(q))."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    quat_components_to_rotmat_into(w / n, x / n, y / n, z / n, rotation)


@kernel
def desired_attitude_into(thrust_vector: np.ndarray, heading: np.ndarray, fallback: np.ndarray,
                          desired: np.ndarray) -> None:
    """Lee's R_d = [b_2d × b_3d, b_2d, b_3d] with b_3d = A / |A| and b_2d = b_3d × b_1d / |b_3d × b_1d|.

    ``heading`` (3x3) supplies b_1d = its first column (the reference attitude's body x axis); ``fallback``
    (the current attitude R̂) supplies b_3d when |A| vanishes (free fall) and b_1d when b_3d ∥ b_1d.
    """
    norm = math.sqrt(thrust_vector[0] ** 2 + thrust_vector[1] ** 2 + thrust_vector[2] ** 2)
    if norm > 1e-9:
        z0, z1, z2 = thrust_vector[0] / norm, thrust_vector[1] / norm, thrust_vector[2] / norm
    else:
        z0, z1, z2 = fallback[0, 2], fallback[1, 2], fallback[2, 2]
    h0, h1, h2 = heading[0, 0], heading[1, 0], heading[2, 0]
    y0, y1, y2 = z1 * h2 - z2 * h1, z2 * h0 - z0 * h2, z0 * h1 - z1 * h0  # b_3d × b_1d
    y_norm = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    if y_norm < 1e-9:  # b_3d along the reference heading: the current body x axis instead
        h0, h1, h2 = fallback[0, 0], fallback[1, 0], fallback[2, 0]
        y0, y1, y2 = z1 * h2 - z2 * h1, z2 * h0 - z0 * h2, z0 * h1 - z1 * h0
        y_norm = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
        if y_norm < 1e-9:  # ... and along that too (a 90° roll): the current body y axis sets b_2d
            along = fallback[0, 1] * z0 + fallback[1, 1] * z1 + fallback[2, 1] * z2
            y0, y1, y2 = fallback[0, 1] - along * z0, fallback[1, 1] - along * z1, fallback[2, 1] - along * z2
            y_norm = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    y0, y1, y2 = y0 / y_norm, y1 / y_norm, y2 / y_norm
    desired[0, 0], desired[1, 0], desired[2, 0] = y1 * z2 - y2 * z1, y2 * z0 - y0 * z2, y0 * z1 - y1 * z0
    desired[0, 1], desired[1, 1], desired[2, 1] = y0, y1, y2
    desired[0, 2], desired[1, 2], desired[2, 2] = z0, z1, z2


@kernel
def attitude_error_into(rotation: np.ndarray, desired: np.ndarray, relative: np.ndarray, error: np.ndarray) -> None:
    """e_R = ½ (R_dᵀ R - Rᵀ R_d)^∨ (Lee's attitude error) into ``error`` (3); ``relative`` receives C = Rᵀ R_d.

    With R_dᵀ R = Exp(φ m): e_R = sin φ m; it is the gradient of Ψ = ½ tr(I - R_dᵀ R) (Ψ̇ = e_R · e_Ω).
    """
    for i in range(3):
        for j in range(3):
            relative[i, j] = rotation[0, i] * desired[0, j] + rotation[1, i] * desired[1, j] + rotation[2, i] * desired[
                2, j]
    # R_dᵀ R - Rᵀ R_d = Cᵀ - C; vee(S) = (S_21, S_02, S_10)
    error[0] = 0.5 * (relative[1, 2] - relative[2, 1])
    error[1] = 0.5 * (relative[2, 0] - relative[0, 2])
    error[2] = 0.5 * (relative[0, 1] - relative[1, 0])


@kernel
def rate_error_into(relative: np.ndarray, omega: np.ndarray, omega_desired: np.ndarray, error: np.ndarray) -> None:
    """e_Ω = Ω - Rᵀ R_d Ω_d (Lee's rate error) with ``relative`` = C = Rᵀ R_d; d/dt (R_dᵀ R) = R_dᵀ R e_Ω^."""
    for i in range(3):
        error[i] = omega[i] - (relative[i, 0] * omega_desired[0] + relative[i, 1] * omega_desired[1]
                               + relative[i, 2] * omega_desired[2])


@kernel
def geometric_wrench_into(
    x_hat: np.ndarray, setpoint: np.ndarray, gains: np.ndarray, packed: np.ndarray, awareness: np.ndarray,
    frames: np.ndarray, thrust_vector: np.ndarray, errors: np.ndarray, wrench: np.ndarray, nu: np.ndarray,
) -> bool:
    """Lee's unsaturated (f, M) at the 13-state ``x_hat`` for the setpoint vector; True if |A| was capped.

    A = m(-K_p e_x - K_v e_v + a_d + g e_3 + R̂ Δ_v), capped to max_thrust_fraction · 4 T_max altitude first,
    f = A · R̂ e_3, R_d from b_3d = A/|A| and b_1d = R_ref e_1 (:func:`desired_attitude_into`), and
    M = J(-K_R e_R - K_Ω e_Ω - Ω × (C Ω_d) + C Ω̇_d + Δ_ω) + Ω × JΩ with C = R̂ᵀ R_d, Ω_d and Ω̇_d the
    setpoint's body rates and angular acceleration (of R_ref, which R_d equals on the reference). ``awareness``
    is Δ = (Δ_v, Δ_ω) (zero: the plain law). Writes ``frames`` (R̂, R_ref, R_d, C), ``thrust_vector`` (A),
    ``errors`` (e_R, e_Ω), ``wrench`` (f, M) and ``nu`` (the demanded world acceleration A/m - g e_3 and body
    angular acceleration J⁻¹(M - Ω × JΩ)).
    """
    rotation = frames[F_ATTITUDE]
    reference = frames[F_REFERENCE]
    desired = frames[F_DESIRED]
    relative = frames[F_RELATIVE]
    quaternion_rotation_into(x_hat[6], x_hat[7], x_hat[8], x_hat[9], rotation)
    quaternion_rotation_into(setpoint[6], setpoint[3], setpoint[4], setpoint[5], reference)  # xyzw on the wire
    mass, gravity = packed[P_MASS], packed[P_GRAVITY]
    v0, v1, v2 = x_hat[3], x_hat[4], x_hat[5]
    d0, d1, d2 = awareness[0], awareness[1], awareness[2]
    for i in range(3):
        world_velocity = rotation[i, 0] * v0 + rotation[i, 1] * v1 + rotation[i, 2] * v2
        position_error = x_hat[i] - setpoint[i]
        velocity_error = world_velocity - setpoint[7 + i]
        aware = rotation[i, 0] * d0 + rotation[i, 1] * d1 + rotation[i, 2] * d2  # R̂ Δ_v
        thrust_vector[i] = mass * (-gains[G_POSITION + i] * position_error - gains[G_VELOCITY + i] * velocity_error
                                   + setpoint[13 + i] + aware)
    thrust_vector[2] += mass * gravity
    capped = limit_thrust_vector_into(thrust_vector, gains[G_MAX_THRUST_FRACTION] * 4.0 * packed[P_MAX_ROTOR_THRUST])
    wrench[0] = thrust_vector[0] * rotation[0, 2] + thrust_vector[1] * rotation[1, 2] + thrust_vector[2] * rotation[
        2, 2]
    desired_attitude_into(thrust_vector, reference, rotation, desired)
    attitude_error_into(rotation, desired, relative, errors[0:3])
    rate_error_into(relative, x_hat[10:13], setpoint[10:13], errors[3:6])
    w0, w1, w2 = x_hat[10], x_hat[11], x_hat[12]
    o0, o1, o2 = w0 - errors[3], w1 - errors[4], w2 - errors[5]  # C Ω_d
    cross = (w1 * o2 - w2 * o1, w2 * o0 - w0 * o2, w0 * o1 - w1 * o0)  # Ω^ C Ω_d
    j0, j1, j2 = packed[P_INERTIA], packed[P_INERTIA + 1], packed[P_INERTIA + 2]
    h0, h1, h2 = j0 * w0, j1 * w1, j2 * w2
    gyroscopic = (w1 * h2 - w2 * h1, w2 * h0 - w0 * h2, w0 * h1 - w1 * h0)  # Ω × JΩ
    inertia = (j0, j1, j2)
    for i in range(3):
        feed_forward = (relative[i, 0] * setpoint[16] + relative[i, 1] * setpoint[17]
                        + relative[i, 2] * setpoint[18])  # C Ω̇_d
        angular = (-gains[G_ATTITUDE + i] * errors[i] - gains[G_RATE + i] * errors[3 + i] - cross[i] + feed_forward
                   + awareness[3 + i])
        wrench[1 + i] = inertia[i] * angular + gyroscopic[i]
        nu[3 + i] = angular
        nu[i] = thrust_vector[i] / mass
    nu[2] -= gravity
    return capped


@kernel
def determinant_in_place(matrix: np.ndarray) -> float:
    """det of a square matrix by Gaussian elimination with partial pivoting; ``matrix`` is overwritten."""
    n = matrix.shape[0]
    det = 1.0
    for col in range(n):
        pivot = col
        for row in range(col + 1, n):
            if abs(matrix[row, col]) > abs(matrix[pivot, col]):
                pivot = row
        if matrix[pivot, col] == 0.0:
            return 0.0
        if pivot != col:
            for j in range(n):
                matrix[col, j], matrix[pivot, j] = matrix[pivot, j], matrix[col, j]
            det = -det
        det *= matrix[col, col]
        for row in range(col + 1, n):
            factor = matrix[row, col] / matrix[col, col]
            for j in range(col, n):
                matrix[row, j] -= factor * matrix[col, j]
    return det


@kernel
def geometric_step_kernel(
    state: np.ndarray, odometry: np.ndarray, setpoint: np.ndarray, ea_additive: bool, gains: np.ndarray,
    packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray, dt: float, use_given_xdot: bool,
    xdot_given: np.ndarray, u_base: np.ndarray, advance_steps: int, x_hat: np.ndarray, matrices: np.ndarray,
    vectors: np.ndarray, frames: np.ndarray, thrust_vector: np.ndarray, nominal: np.ndarray,
    unsaturated: np.ndarray, u_act: np.ndarray, u_cmd: np.ndarray, nu: np.ndarray, diagnostics: np.ndarray,
) -> tuple[int, int, int]:
    """One control step of the geometric law at the controller's ``state`` (odometry vector: the estimate or
    the truth), Σ from ``odometry``'s twist covariance.

    ``ea_additive``: Δ(η) = (I - Σ̄) ẋ̂ (eq:EA_act, eq:corr) enters the force and moment feed-forward, ẋ̂ the
    model's f(x̂, u_base) (or ``xdot_given`` with ``use_given_xdot``); an invalid Σ then returns (code, row,
    column) of :func:`ea_controller.control_kernels.correlation_into` with nothing written. Writes
    ``unsaturated`` (Lee's f, M), ``u_cmd`` (through the rotor saturation of ea_model.mixer), ``nu`` and every
    diagnostics entry but D_GAIN_SCALE; D_EA_CHANGE is the change Δ makes in the unsaturated command (the
    plain law is evaluated beside the aware one into ``nominal``). u_act advances over ``advance_steps``
    physics steps of ``dt`` under the new command, as the plant's lag does (0 leaves it).
    """
    state_from_odometry_into(state, x_hat)
    covariance = matrices[M_COVARIANCE]
    correlation = matrices[M_CORRELATION]
    for i in range(6):
        for j in range(6):
            covariance[i, j] = odometry[49 + 6 * i + j]
    code, row, column = correlation_into(covariance, correlation)  # eq:corr
    if ea_additive and code != OK:
        return code, row, column
    for i in range(D_THRUST_CAPPED + 1):
        diagnostics[i] = 0.0
    if code == OK:
        elimination = matrices[M_ELIMINATION]
        for i in range(6):
            for j in range(6):
                elimination[i, j] = correlation[i, j]
        diagnostics[D_DET_CORRELATION] = determinant_in_place(elimination)
        correlation_statistics_into(correlation, diagnostics)
    else:
        for i in (D_DET_CORRELATION, D_RHO_VV_MEAN, D_RHO_VV_MAX, D_RHO_VW_MEAN, D_RHO_VW_MAX, D_RHO_WW_MEAN,
                  D_RHO_WW_MAX):
            diagnostics[i] = math.nan
    awareness = vectors[V_AWARENESS]
    errors = vectors[V_ERRORS]
    if ea_additive:
        xdot = vectors[V_XDOT]
        if use_given_xdot:
            for i in range(6):
                xdot[i] = xdot_given[i]
        else:
            model_acceleration_into(x_hat, u_base, packed, allocation, inverse, xdot)  # ẋ̂_k = f(x̂_k, u_{k-1})
        awareness_into(correlation, xdot, awareness)  # eq:EA_act
        zero = vectors[V_ZERO]
        for i in range(6):
            zero[i] = 0.0
        geometric_wrench_into(x_hat, setpoint, gains, packed, zero, frames, thrust_vector, errors, nominal, nu)
    else:
        for i in range(6):
            awareness[i] = 0.0
    capped = geometric_wrench_into(x_hat, setpoint, gains, packed, awareness, frames, thrust_vector, errors,
                                   unsaturated, nu)
    norm = 0.0
    for i in range(6):
        norm += awareness[i] * awareness[i]
    diagnostics[D_DELTA_NORM] = math.sqrt(norm)
    if ea_additive:
        for i in range(4):
            diagnostics[D_EA_CHANGE + i] = unsaturated[i] - nominal[i]
    diagnostics[D_EA] = 1.0 if ea_additive else 0.0
    diagnostics[D_SATURATED] = 1.0 if is_saturated_kernel(unsaturated, packed, inverse) else 0.0
    diagnostics[D_THRUST_CAPPED] = 1.0 if capped else 0.0
    saturate_wrench_into(unsaturated, packed, allocation, inverse, u_cmd)
    for _ in range(advance_steps):
        actuator_step_into(u_act, u_cmd, dt, packed, u_act)
    return OK, -1, -1
