"""Analytic Jacobians F = d(delta_dot)/d(delta), G = d(delta_dot)/du of eq:jacobians.

Error coordinates are those of :mod:`ea_model.state` (attitude error on the right, body frame).
Derivation, with R = R_hat Exp(delta theta) and first-order terms only:
  delta xi_dot    = R_hat delta v - R_hat [v]x delta theta
  delta v_dot     = [R^T g]x delta theta + (-[omega]x + (1/m) d f/dv) delta v + [v]x delta omega
  delta theta_dot = -[omega]x delta theta + delta omega
  delta omega_dot = J^-1 ([J omega]x - [omega]x J - D_omega) delta omega (+ induced-drag torque)
"""

from __future__ import annotations

import numpy as np

from ea_model.dynamics import aero_force_jacobian
from ea_model.mixer import effective_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import quat_to_rotmat, skew
from ea_model.state import ACCEL_ROWS, ERROR_DIM, INPUT_DIM, QUAT, RATE, VEL


def error_state_jacobians(
    x: np.ndarray, u: np.ndarray, params: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """(F 12x12, G 12x4) at state x and delivered wrench u."""  # eq:jacobians
    rotation = quat_to_rotmat(x[QUAT])
    velocity = x[VEL]
    rates = x[RATE]
    inertia = params.inertia_matrix
    inverse_inertia = params.inertia_inverse
    _, d_wrench_d_velocity, d_wrench_d_input = effective_wrench(u, velocity, params)

    jac_f = np.zeros((ERROR_DIM, ERROR_DIM))
    jac_f[0:3, 3:6] = rotation
    jac_f[0:3, 6:9] = -rotation @ skew(velocity)

    d_force_d_velocity = aero_force_jacobian(velocity, params)
    d_force_d_velocity[2, :] += d_wrench_d_velocity[0, :]
    jac_f[3:6, 3:6] = -skew(rates) + d_force_d_velocity / params.mass
    jac_f[3:6, 6:9] = skew(rotation.T @ params.gravity_world)
    jac_f[3:6, 9:12] = skew(velocity)

    jac_f[6:9, 6:9] = -skew(rates)
    jac_f[6:9, 9:12] = np.eye(3)

    jac_f[9:12, 3:6] = inverse_inertia @ d_wrench_d_velocity[1:, :]
    jac_f[9:12, 9:12] = inverse_inertia @ (
        skew(inertia @ rates) - skew(rates) @ inertia - np.diag(params.rotational_damping)
    )

    return jac_f, _input_jacobian(d_wrench_d_input, params)


def _input_jacobian(d_wrench_d_input: np.ndarray, params: VehicleParams) -> np.ndarray:
    jac_g = np.zeros((ERROR_DIM, INPUT_DIM))
    jac_g[5, :] = d_wrench_d_input[0, :] / params.mass
    jac_g[9:12, :] = params.inertia_inverse @ d_wrench_d_input[1:, :]
    return jac_g


def acceleration_input_jacobian(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """ĝ: the 6x4 input Jacobian of the acceleration rows (v_dot^B, omega_dot^B) (eq:u_EA)."""
    _, _, d_wrench_d_input = effective_wrench(u, x[VEL], params)
    return _input_jacobian(d_wrench_d_input, params)[ACCEL_ROWS, :]
