"""Control-affine rigid-body dynamics of eq:x_dot_big with the appendix aerodynamics.

Input u = (collective thrust u_z [N], tau_x, tau_y, tau_z [N m]) is the wrench the rotors deliver
(after saturation and actuator lag); the induced-drag correction, when enabled, is applied here.
"""

from __future__ import annotations

import math

import numpy as np

from ea_model.mixer import effective_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import cross, quat_to_rotmat
from ea_model.state import POS, QUAT, RATE, STATE_DIM, VEL


def aero_force(body_velocity: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Parasitic drag f_aero^B = -c_V ∘ (|v^B| v^B)."""  # eq:aero_thrust
    speed = math.sqrt(float(body_velocity @ body_velocity))
    return -params.translational_drag * speed * body_velocity


def aero_force_jacobian(body_velocity: np.ndarray, params: VehicleParams) -> np.ndarray:
    """d f_aero^B / d v^B = -diag(c_V) (|v| I + v v^T / |v|)."""
    speed = math.sqrt(float(body_velocity @ body_velocity))
    if speed == 0.0:
        return np.zeros((3, 3))
    return -params.translational_drag[:, None] * (
        speed * np.eye(3) + np.outer(body_velocity, body_velocity) / speed
    )


def aero_moment(body_rates: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Rotational damping tau_aero^B = -D_omega omega^B."""  # eq:aero_moment
    return -params.rotational_damping * body_rates


def body_wrench(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Total body force f^B and torque tau^B (eq:wrench)."""
    velocity = x[VEL]
    wrench, _, _ = effective_wrench(u, velocity, params)
    force = aero_force(velocity, params)
    force[2] += wrench[0]
    torque = wrench[1:] + aero_moment(x[RATE], params)
    return force, torque


def specific_force(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """What an ideal body-mounted accelerometer reads: f^B / m = a^B - g^B (eq:load_factor · g)."""
    force, _ = body_wrench(x, u, params)
    return force / params.mass


def state_derivative(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """x_dot = f(x) + g(x) u of eq:x_dot_big (13-vector)."""
    q = x[QUAT]
    velocity = x[VEL]
    rates = x[RATE]
    rotation = quat_to_rotmat(q)
    force, torque = body_wrench(x, u, params)
    inertia = params.inertia_matrix
    out = np.empty(STATE_DIM)
    out[POS] = rotation @ velocity  # eq:trans_kin
    out[VEL] = rotation.T @ params.gravity_world - cross(rates, velocity) + force / params.mass
    w, qx, qy, qz = q
    p, r_q, r = rates
    out[QUAT] = 0.5 * np.array([  # eq:quat_kinematics, q ⊙ (0, omega)
        -qx * p - qy * r_q - qz * r,
        w * p + qy * r - qz * r_q,
        w * r_q - qx * r + qz * p,
        w * r + qx * r_q - qy * p,
    ])
    out[RATE] = params.inertia_inverse @ (-cross(rates, inertia @ rates) + torque)
    return out


def acceleration_rows(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """(v_dot^B, omega_dot^B): the rows of x_dot that INDI inverts (6-vector)."""
    derivative = state_derivative(x, u, params)
    return np.concatenate([derivative[VEL], derivative[RATE]])


def load_factor(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """n̄ = (T^B + f_aero^B) / (m g), the non-gravitational load in g (eq:load_factor)."""
    return specific_force(x, u, params) / params.gravity
