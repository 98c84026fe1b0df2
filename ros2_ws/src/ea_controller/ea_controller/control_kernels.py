"""Compiled kernels of the controller: the two virtual-input laws, Σ̄ and Δ(η), and the (EA-)INDI step.

The maths and its caveats are documented in :mod:`ea_controller.indi` (INDI, EA),
:mod:`ea_controller.virtual_input` (ν laws) and :mod:`ea_controller.awareness` (Σ̄, Δ).
Inputs are the float vectors the controller receives (odometry, setpoint: :mod:`ea_model.vectors`);
outputs go into preallocated arrays.
"""

from __future__ import annotations

import math

import numpy as np
from ea_model.dynamics import state_derivative_into
from ea_model.integrator import actuator_step_into
from ea_model.jacobians import error_state_jacobians_into
from ea_model.jit import kernel
from ea_model.mixer import is_saturated_kernel, saturate_wrench_into
from ea_model.params import P_GRAVITY, P_INDUCED_DRAG, P_MASS, P_MAX_ROTOR_THRUST
from ea_model.rotations import euler_zyx_from_rotmat_into, quat_to_rotmat_into
from ea_model.state import STATE_DIM, state_from_odometry_into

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

# Gains vector of the flatness law (FlatnessConfig.packed).
G_POSITION, G_VELOCITY, G_ATTITUDE, G_RATE, G_MAX_THRUST_FRACTION = 0, 3, 6, 9, 12
GAINS_SIZE = 13

# Error codes of indi_kernel (the Python side raises with the entry named).
OK, NON_FINITE_COVARIANCE, NON_POSITIVE_VARIANCE = 0, 1, 2

LAW_LQR, LAW_FLATNESS = 0, 1


@kernel
def _setpoint_rotation_into(setpoint: np.ndarray, rotation: np.ndarray) -> None:
    q = np.empty(4)
    q[0], q[1], q[2], q[3] = setpoint[6], setpoint[3], setpoint[4], setpoint[5]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    scale = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    for i in range(4):
        q[i] *= scale
    quat_to_rotmat_into(q, rotation)


@kernel
def limit_thrust_vector_into(thrust: np.ndarray, limit: float) -> bool:
    """Shorten the demanded thrust vector f_des [N, world] in place to |f| <= ``limit``, altitude first.

    Inside the limit f is unchanged (returns False). Beyond it the vertical component is kept
    (clipped to the limit) and the horizontal one scaled to the remaining sqrt(limit^2 - f_z^2), so a
    saturated maneuver costs lateral acceleration, never lift.
    """
    if thrust[0] * thrust[0] + thrust[1] * thrust[1] + thrust[2] * thrust[2] <= limit * limit:
        return False
    vertical = min(max(thrust[2], -limit), limit)
    horizontal = math.sqrt(thrust[0] * thrust[0] + thrust[1] * thrust[1])
    room = math.sqrt(max(limit * limit - vertical * vertical, 0.0))
    scale = room / horizontal if horizontal > 0.0 else 0.0
    thrust[0], thrust[1], thrust[2] = thrust[0] * scale, thrust[1] * scale, vertical
    return True


@kernel
def desired_rotation_into(thrust: np.ndarray, yaw: float, fallback: np.ndarray, desired: np.ndarray) -> None:
    """R_des = [b1 b2 b3] from b3 = f/|f| and the yaw, ZYX-consistent (its ZYX yaw equals ``yaw``).

    y_c = (-sin ψ, cos ψ, 0), b1 = y_c × b3 / |y_c × b3|, b2 = b3 × b1. ``fallback`` (the current
    attitude) supplies b3 when the thrust vector vanishes (free fall) and b1 when b3 ∥ y_c.
    """
    norm = math.sqrt(thrust[0] * thrust[0] + thrust[1] * thrust[1] + thrust[2] * thrust[2])
    b3 = np.empty(3)
    for i in range(3):
        b3[i] = thrust[i] / norm if norm > 1e-9 else fallback[i, 2]
    yc0, yc1 = -math.sin(yaw), math.cos(yaw)
    b1 = np.empty(3)
    b1[0] = yc1 * b3[2]
    b1[1] = -yc0 * b3[2]
    b1[2] = yc0 * b3[1] - yc1 * b3[0]
    b1_norm = math.sqrt(b1[0] * b1[0] + b1[1] * b1[1] + b1[2] * b1[2])
    if b1_norm < 1e-9:
        along = fallback[0, 0] * b3[0] + fallback[1, 0] * b3[1] + fallback[2, 0] * b3[2]
        for i in range(3):
            b1[i] = fallback[i, 0] - along * b3[i]
        b1_norm = math.sqrt(b1[0] * b1[0] + b1[1] * b1[1] + b1[2] * b1[2])
    for i in range(3):
        desired[i, 0] = b1[i] / b1_norm
        desired[i, 2] = b3[i]
    desired[0, 1] = b3[1] * desired[2, 0] - b3[2] * desired[1, 0]
    desired[1, 1] = b3[2] * desired[0, 0] - b3[0] * desired[2, 0]
    desired[2, 1] = b3[0] * desired[1, 0] - b3[1] * desired[0, 0]


@kernel
def flatness_virtual_input_into(
    x_hat: np.ndarray, setpoint: np.ndarray, gains: np.ndarray, packed: np.ndarray, nu: np.ndarray,
    incremental: bool, measured_acceleration: np.ndarray, thrust_base: float,
) -> bool:
    """ν of eq:virtual_inp (cascade on the flat output ξ, geometric attitude inner law); True if |f_des| was capped.

    ``incremental`` (INDI with a measured ẋ̂: the observer's or the sensors'): the thrust vector that sets the
    desired attitude is an increment on the one flown, f_des = R̂ e_z T_base + m (a_des − a_meas), with
    a_meas = R̂ (v̇^B_meas + ω̂ × v̂^B) the measured world acceleration and T_base the (filtered) collective
    thrust, as in cascaded INDI (Smeur et al. 2018): a force the model does not know then shows up in
    a_meas and is compensated, while the model-based law, f_des = m (a_des − g^I), leaves the steady
    position error F / (m K_p) of its proportional feedback. ν itself is the same in both: INDI's
    increment on the thrust row is the projection of this f_des on the current body z axis.
    """
    rotation = np.empty((3, 3))
    quat_to_rotmat_into(x_hat[6:10], rotation)
    reference_rotation = np.empty((3, 3))
    _setpoint_rotation_into(setpoint, reference_rotation)
    yaw = math.atan2(reference_rotation[1, 0], reference_rotation[0, 0])
    v0, v1, v2 = x_hat[3], x_hat[4], x_hat[5]
    w0, w1, w2 = x_hat[10], x_hat[11], x_hat[12]
    mass = packed[P_MASS]
    gravity = packed[P_GRAVITY]
    # eq:error_dot_y, r = 2 on ξ: ξ̈ = a_ref - K_v ε̇ - K_p ε
    a_des = np.empty(3)
    f_des = np.empty(3)
    for i in range(3):
        world_velocity = rotation[i, 0] * v0 + rotation[i, 1] * v1 + rotation[i, 2] * v2
        a_des[i] = (setpoint[13 + i] + gains[G_POSITION + i] * (setpoint[i] - x_hat[i])
                    + gains[G_VELOCITY + i] * (setpoint[7 + i] - world_velocity))
    measured = np.zeros(3)  # a_meas - (thrust flown)/m: what the thrust increment must add to a_des
    if incremental:
        m0, m1, m2 = measured_acceleration[0], measured_acceleration[1], measured_acceleration[2]
        body = ((m0 + (w1 * v2 - w2 * v1)), (m1 + (w2 * v0 - w0 * v2)), (m2 + (w0 * v1 - w1 * v0)))
        for i in range(3):
            world = rotation[i, 0] * body[0] + rotation[i, 1] * body[1] + rotation[i, 2] * body[2]
            measured[i] = world - rotation[i, 2] * thrust_base / mass
        f_des[0], f_des[1], f_des[2] = (mass * (a_des[0] - measured[0]), mass * (a_des[1] - measured[1]),
                                        mass * (a_des[2] - measured[2]))
    else:
        f_des[0], f_des[1], f_des[2] = mass * a_des[0], mass * a_des[1], mass * (a_des[2] + gravity)
    limit = gains[G_MAX_THRUST_FRACTION] * (4.0 * packed[P_MAX_ROTOR_THRUST])
    capped = limit_thrust_vector_into(f_des, limit)
    if capped and incremental:
        for i in range(3):
            a_des[i] = f_des[i] / mass + measured[i]
    elif capped:
        a_des[0], a_des[1], a_des[2] = f_des[0] / mass, f_des[1] / mass, f_des[2] / mass - gravity
    desired = np.empty((3, 3))
    desired_rotation_into(f_des, yaw, rotation, desired)
    # ξ̈ = R (v̇^B + ω × v^B)  =>  demanded v̇^B (eq:virtual_inp, translational rows)
    nu[0] = (rotation[0, 0] * a_des[0] + rotation[1, 0] * a_des[1] + rotation[2, 0] * a_des[2]) - (w1 * v2 - w2 * v1)
    nu[1] = (rotation[0, 1] * a_des[0] + rotation[1, 1] * a_des[1] + rotation[2, 1] * a_des[2]) - (w2 * v0 - w0 * v2)
    nu[2] = (rotation[0, 2] * a_des[0] + rotation[1, 2] * a_des[1] + rotation[2, 2] * a_des[2]) - (w0 * v1 - w1 * v0)
    # Attitude: ω̇ = -K_R e_R - K_ω (ω - ω_d) + ω̇_ff (eq:error_dot_y on SO(3), r = 2)
    relative = np.empty((3, 3))  # R̂ᵀ R_des
    for i in range(3):
        for j in range(3):
            relative[i, j] = rotation[0, i] * desired[0, j] + rotation[1, i] * desired[1, j] + rotation[2, i] * desired[
                2, j]
    # e_R = vee(½ (R_desᵀ R̂ - R̂ᵀ R_des)), R_desᵀ R̂ = relativeᵀ
    e0 = 0.5 * (relative[1, 2] - relative[2, 1])
    e1 = 0.5 * (relative[2, 0] - relative[0, 2])
    e2 = 0.5 * (relative[0, 1] - relative[1, 0])
    error = (e0, e1, e2)
    omega_d = np.empty(3)
    feed_forward = np.empty(3)
    for i in range(3):
        omega_d[i] = relative[i, 0] * setpoint[10] + relative[i, 1] * setpoint[11] + relative[i, 2] * setpoint[12]
        feed_forward[i] = (relative[i, 0] * setpoint[16] + relative[i, 1] * setpoint[17]
                           + relative[i, 2] * setpoint[18])
    feed_forward[0] -= w1 * omega_d[2] - w2 * omega_d[1]
    feed_forward[1] -= w2 * omega_d[0] - w0 * omega_d[2]
    feed_forward[2] -= w0 * omega_d[1] - w1 * omega_d[0]
    rates = (w0, w1, w2)
    for i in range(3):
        nu[3 + i] = (-gains[G_ATTITUDE + i] * error[i] - gains[G_RATE + i] * (rates[i] - omega_d[i])
                     + feed_forward[i])
    return capped


@kernel
def perceived_error12_into(x_hat: np.ndarray, setpoint: np.ndarray, error: np.ndarray) -> None:
    """ε̂ = x̂ - x_ref in the paper's 12 coordinates (ξ, v^B, Θ, ω^B), Euler differences wrapped (eq:err_perc)."""
    rotation = np.empty((3, 3))
    quat_to_rotmat_into(x_hat[6:10], rotation)
    euler = np.empty(3)
    euler_zyx_from_rotmat_into(rotation, euler)
    reference_rotation = np.empty((3, 3))
    _setpoint_rotation_into(setpoint, reference_rotation)
    reference_euler = np.empty(3)
    euler_zyx_from_rotmat_into(reference_rotation, reference_euler)
    for i in range(3):
        error[i] = x_hat[i] - setpoint[i]
        body_velocity = (reference_rotation[0, i] * setpoint[7] + reference_rotation[1, i] * setpoint[8]
                         + reference_rotation[2, i] * setpoint[9])
        error[3 + i] = x_hat[3 + i] - body_velocity
        difference = euler[i] - reference_euler[i]
        error[6 + i] = math.atan2(math.sin(difference), math.cos(difference))
        error[9 + i] = x_hat[10 + i] - setpoint[10 + i]


@kernel
def lqr_virtual_input_into(x_hat: np.ndarray, setpoint: np.ndarray, gain: np.ndarray, nu: np.ndarray) -> None:
    """ν = -K ε̂ (public code; no feed-forward, and ν_x, ν_y are unactuated downstream)."""
    error = np.empty(12)
    perceived_error12_into(x_hat, setpoint, error)
    for i in range(6):
        total = 0.0
        for j in range(12):
            total += -gain[i, j] * error[j]
        nu[i] = total


@kernel
def _determinant6(matrix: np.ndarray) -> float:
    """det of a 6x6 matrix by Gaussian elimination with partial pivoting."""
    a = matrix.copy()
    det = 1.0
    for col in range(6):
        pivot = col
        for row in range(col + 1, 6):
            if abs(a[row, col]) > abs(a[pivot, col]):
                pivot = row
        if a[pivot, col] == 0.0:
            return 0.0
        if pivot != col:
            for j in range(6):
                a[col, j], a[pivot, j] = a[pivot, j], a[col, j]
            det = -det
        det *= a[col, col]
        for row in range(col + 1, 6):
            factor = a[row, col] / a[col, col]
            for j in range(col, 6):
                a[row, j] -= factor * a[col, j]
    return det


@kernel
def correlation_into(covariance: np.ndarray, correlation: np.ndarray) -> tuple[int, int, int]:
    """Σ̄ = D^-1/2 Σ D^-1/2 with D = diag(Σ) (eq:corr) of a square Σ; returns (code, row, column).

    code NON_FINITE_COVARIANCE for a non-finite entry, NON_POSITIVE_VARIANCE for a zero or negative
    variance (no correlation coefficient exists); the first offending entry is named. The unit
    diagonal is set exactly.
    """
    n = covariance.shape[0]
    for i in range(n):
        for j in range(n):
            if not math.isfinite(covariance[i, j]):
                return NON_FINITE_COVARIANCE, i, j
    for i in range(n):
        if not covariance[i, i] > 0.0:
            return NON_POSITIVE_VARIANCE, i, i
    inv_std = np.empty(n)
    for i in range(n):
        inv_std[i] = 1.0 / math.sqrt(covariance[i, i])
    for i in range(n):
        for j in range(n):
            correlation[i, j] = 1.0 if i == j else inv_std[i] * covariance[i, j] * inv_std[j]
    return OK, -1, -1


@kernel
def awareness_into(correlation: np.ndarray, xdot: np.ndarray, awareness: np.ndarray) -> None:
    """Δ = (I - Σ̄) ẋ̂ (eq:EA_act) for a correlation matrix Σ̄ and ẋ̂ = (v̇^B, ω̇^B)."""
    n = xdot.shape[0]
    for i in range(n):
        total = 0.0
        for j in range(n):
            total += correlation[i, j] * xdot[j]
        awareness[i] = xdot[i] - total


@kernel
def correlation_statistics_into(correlation: np.ndarray, diagnostics: np.ndarray) -> None:
    """Mean and max |ρ| of the vv, vω and ωω blocks of Σ̄ (off-diagonal pairs of the square blocks)."""
    vv_sum, vv_max, ww_sum, ww_max = 0.0, 0.0, 0.0, 0.0
    for i in range(3):
        for j in range(i + 1, 3):
            vv = abs(correlation[i, j])
            ww = abs(correlation[3 + i, 3 + j])
            vv_sum += vv
            ww_sum += ww
            vv_max = max(vv_max, vv)
            ww_max = max(ww_max, ww)
    vw_sum, vw_max = 0.0, 0.0
    for i in range(3):
        for j in range(3):
            vw = abs(correlation[i, 3 + j])
            vw_sum += vw
            vw_max = max(vw_max, vw)
    diagnostics[D_RHO_VV_MEAN], diagnostics[D_RHO_VV_MAX] = vv_sum / 3.0, vv_max
    diagnostics[D_RHO_VW_MEAN], diagnostics[D_RHO_VW_MAX] = vw_sum / 9.0, vw_max
    diagnostics[D_RHO_WW_MEAN], diagnostics[D_RHO_WW_MAX] = ww_sum / 3.0, ww_max


@kernel
def model_acceleration_into(
    x_hat: np.ndarray, u_prev: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    xdot: np.ndarray,
) -> None:
    """ẋ̂ = (v̇^B, ω̇^B) of the model at (x̂_k, u_{k-1}) (the rows INDI inverts)."""
    derivative = np.empty(STATE_DIM)
    state_derivative_into(x_hat, u_prev, packed, allocation, inverse, derivative)
    for i in range(3):
        xdot[i] = derivative[3 + i]
        xdot[3 + i] = derivative[10 + i]


@kernel
def input_pinv_into(x_hat: np.ndarray, u_prev: np.ndarray, packed: np.ndarray, allocation: np.ndarray,
                    inverse: np.ndarray, constant_pinv: np.ndarray, pinv: np.ndarray) -> None:
    """ĝ^† (4x6) at (x̂, u_{k-1}): the constant one when k_V = 0, else the pseudo-inverse of ĝ there."""
    if packed[P_INDUCED_DRAG] == 0.0:
        for i in range(4):
            for j in range(6):
                pinv[i, j] = constant_pinv[i, j]
        return
    jac_f = np.empty((12, 12))
    jac_g = np.empty((12, 4))
    error_state_jacobians_into(x_hat, u_prev, packed, allocation, inverse, jac_f, jac_g)
    rows = np.empty((6, 4))
    for j in range(4):
        for i in range(3):
            rows[i, j] = jac_g[3 + i, j]
            rows[3 + i, j] = jac_g[9 + i, j]
    result = np.linalg.pinv(rows)
    for i in range(4):
        for j in range(6):
            pinv[i, j] = result[i, j]


@kernel
def indi_command_kernel(
    x_hat: np.ndarray, u_base: np.ndarray, nu: np.ndarray, covariance: np.ndarray, ea: bool, packed: np.ndarray,
    allocation: np.ndarray, inverse: np.ndarray, constant_pinv: np.ndarray, use_given_xdot: bool,
    xdot_given: np.ndarray, unsaturated: np.ndarray, diagnostics: np.ndarray,
) -> tuple[int, int, int]:
    """Unsaturated u_k = u_{k-1} + ĝ^†(ν - ẋ̂ + Δ) (eq:u_EA) with Δ = (I - Σ̄) ẋ̂ in EA mode, 0 in baseline.

    ``u_base`` is u_{k-1}: the actuator-state model (its low-passed value with a sensor ẋ̂);
    ``covariance`` the 6x6 twist covariance Σ; ẋ̂ is the model's f(x̂, u_{k-1}) unless ``use_given_xdot``
    (then ``xdot_given``: an observer's or the sensors'). Fills every diagnostics entry except
    D_THRUST_CAPPED. Returns (code, row, column) of an invalid Σ in EA mode (nothing written then); in
    baseline mode an invalid Σ gives det Σ̄ = NaN.
    """
    correlation = np.empty((6, 6))
    code, row, column = correlation_into(covariance, correlation)  # eq:corr
    if ea and code != OK:
        return code, row, column
    for i in range(D_THRUST_CAPPED):
        diagnostics[i] = 0.0
    if code == OK:
        diagnostics[D_DET_CORRELATION] = _determinant6(correlation)
        correlation_statistics_into(correlation, diagnostics)
    else:
        for i in (D_DET_CORRELATION, D_RHO_VV_MEAN, D_RHO_VV_MAX, D_RHO_VW_MEAN, D_RHO_VW_MAX, D_RHO_WW_MEAN,
                  D_RHO_WW_MAX):
            diagnostics[i] = math.nan
    xdot = np.empty(6)
    if use_given_xdot:
        for i in range(6):
            xdot[i] = xdot_given[i]
    else:
        model_acceleration_into(x_hat, u_base, packed, allocation, inverse, xdot)  # ẋ̂_k = f(x̂_k, u_{k-1})
    awareness = np.zeros(6)
    if ea:
        awareness_into(correlation, xdot, awareness)
    pinv = np.empty((4, 6))
    input_pinv_into(x_hat, u_base, packed, allocation, inverse, constant_pinv, pinv)
    for i in range(4):
        total = 0.0
        change = 0.0
        for j in range(6):
            total += pinv[i, j] * ((nu[j] - xdot[j]) + awareness[j])
            change += pinv[i, j] * awareness[j]
        unsaturated[i] = u_base[i] + total  # eq:u_EA
        diagnostics[D_EA_CHANGE + i] = change
    norm = 0.0
    for i in range(6):
        norm += awareness[i] * awareness[i]
    diagnostics[D_DELTA_NORM] = math.sqrt(norm)
    diagnostics[D_EA] = 1.0 if ea else 0.0
    diagnostics[D_SATURATED] = 1.0 if is_saturated_kernel(unsaturated, packed, inverse) else 0.0
    return OK, -1, -1


@kernel
def controller_step_kernel(
    state: np.ndarray, odometry: np.ndarray, setpoint: np.ndarray, ea: bool, law: int, gains: np.ndarray,
    lqr_gain: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray, constant_pinv: np.ndarray,
    dt: float, use_given_xdot: bool, xdot_given: np.ndarray, u_base: np.ndarray, advance_steps: int,
    u_act: np.ndarray, u_cmd: np.ndarray, nu: np.ndarray, diagnostics: np.ndarray,
) -> tuple[int, int, int]:
    """One control step: ν (``law``) at the controller's ``state`` (an odometry vector: the estimate, or the
    ground truth), (EA-)INDI with Σ from ``odometry``'s twist covariance, rotor saturation, and the actuator
    model u_act advanced over ``advance_steps`` physics steps of ``dt`` under the new command (held over the
    control period, exactly as the plant's lag advances it; 0 leaves it). Writes u_cmd (saturated, 4), nu
    (6), diagnostics. Returns (code, row, column) as :func:`indi_command_kernel`.
    """
    x_hat = np.empty(STATE_DIM)
    state_from_odometry_into(state, x_hat)
    covariance = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            covariance[i, j] = odometry[49 + 6 * i + j]
    capped = False
    if law == LAW_LQR:
        lqr_virtual_input_into(x_hat, setpoint, lqr_gain, nu)
    else:
        capped = flatness_virtual_input_into(x_hat, setpoint, gains, packed, nu, use_given_xdot, xdot_given[0:3],
                                             u_base[0])
    unsaturated = np.empty(4)
    code, row, column = indi_command_kernel(x_hat, u_base, nu, covariance, ea, packed, allocation, inverse,
                                            constant_pinv, use_given_xdot, xdot_given, unsaturated, diagnostics)
    if code != OK:
        return code, row, column
    diagnostics[D_THRUST_CAPPED] = 1.0 if capped else 0.0
    saturate_wrench_into(unsaturated, packed, allocation, inverse, u_cmd)
    for _ in range(advance_steps):
        actuator_step_into(u_act, u_cmd, dt, packed, u_act)
    return OK, -1, -1


@kernel
def butterworth_step_into(b: np.ndarray, a: np.ndarray, memory: np.ndarray, x: np.ndarray, y: np.ndarray) -> None:
    """One sample of a 2nd-order IIR filter per channel (direct form II transposed), in place on ``memory``.

    y = b0 x + z1; z1 ← b1 x − a1 y + z2; z2 ← b2 x − a2 y; ``memory`` is (2, channels), a0 = 1.
    """
    for c in range(x.shape[0]):
        out = b[0] * x[c] + memory[0, c]
        memory[0, c] = b[1] * x[c] - a[1] * out + memory[1, c]
        memory[1, c] = b[2] * x[c] - a[2] * out
        y[c] = out


@kernel
def sensor_acceleration_into(x_hat: np.ndarray, specific_force: np.ndarray, angular_acceleration: np.ndarray,
                             packed: np.ndarray, xdot: np.ndarray) -> None:
    """ẋ = (v̇^B, ω̇^B) from measured (filtered) signals: v̇^B = f^B/m + R̂ᵀ g^I − ω̂ × v̂^B, ω̇^B as given.

    The accelerometer reads the specific force f^B/m = v̇^B + ω × v^B − Rᵀ g^I; gravity and the transport
    term are restored with the state the controller flies on (eq:x_dot_big, translational rows).
    """
    rotation = np.empty((3, 3))
    quat_to_rotmat_into(x_hat[6:10], rotation)
    g = -packed[P_GRAVITY]
    v0, v1, v2 = x_hat[3], x_hat[4], x_hat[5]
    w0, w1, w2 = x_hat[10], x_hat[11], x_hat[12]
    xdot[0] = specific_force[0] + rotation[2, 0] * g - (w1 * v2 - w2 * v1)
    xdot[1] = specific_force[1] + rotation[2, 1] * g - (w2 * v0 - w0 * v2)
    xdot[2] = specific_force[2] + rotation[2, 2] * g - (w0 * v1 - w1 * v0)
    for i in range(3):
        xdot[3 + i] = angular_acceleration[i]
