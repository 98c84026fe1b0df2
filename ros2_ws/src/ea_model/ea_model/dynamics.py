"""Control-affine rigid-body dynamics of eq:x_dot_big with the appendix aerodynamics.

Input u = (collective thrust u_z [N], tau_x, tau_y, tau_z [N m]) is the wrench the rotors deliver
(after saturation and actuator lag); the induced-drag correction, when enabled, is applied here.
The kernels (``*_into``) take the packed parameters and allocation of
:class:`ea_model.params.VehicleParams`; the functions taking ``params`` are the allocating API.
"""

from __future__ import annotations

import math

import numpy as np

from ea_model.jit import kernel
from ea_model.mixer import effective_wrench_into
from ea_model.params import (
    P_DAMPING,
    P_DAMPING_SPEED_SCALED,
    P_DRAG,
    P_EXTERNAL_FORCE,
    P_EXTERNAL_TORQUE,
    P_GRAVITY,
    P_INERTIA,
    P_INERTIA_INV,
    P_MASS,
    DampingLaw,
    VehicleParams,
)
from ea_model.state import STATE_DIM


@kernel
def body_force_torque_into(
    x: np.ndarray, u: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    force: np.ndarray, torque: np.ndarray,
) -> None:
    """Total body force f^B and torque tau^B (eq:wrench): rotor wrench + drag + rotational damping, plus the
    external wrench of the packed parameters (zero except in the plant's own copy: sim.disturbance)."""
    wrench = np.empty(4)
    d_vz = np.empty(4)
    d_wrench = np.empty((4, 4))
    effective_wrench_into(u, x[5], packed, allocation, inverse, wrench, d_vz, d_wrench)
    vx, vy, vz = x[3], x[4], x[5]
    speed = math.sqrt(vx * vx + vy * vy + vz * vz)
    force[0] = -packed[P_DRAG] * speed * vx + packed[P_EXTERNAL_FORCE]  # eq:aero_thrust
    force[1] = -packed[P_DRAG + 1] * speed * vy + packed[P_EXTERNAL_FORCE + 1]
    force[2] = -packed[P_DRAG + 2] * speed * vz + wrench[0] + packed[P_EXTERNAL_FORCE + 2]
    scale = speed if packed[P_DAMPING_SPEED_SCALED] != 0.0 else 1.0  # public code: c_W |v| omega
    for i in range(3):
        torque[i] = (wrench[1 + i] - packed[P_DAMPING + i] * scale * x[10 + i]  # eq:aero_moment
                     + packed[P_EXTERNAL_TORQUE + i])


@kernel
def state_derivative_into(
    x: np.ndarray, u: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    out: np.ndarray,
) -> None:
    """out = x_dot = f(x) + g(x) u of eq:x_dot_big (13-vector)."""
    force = np.empty(3)
    torque = np.empty(3)
    body_force_torque_into(x, u, packed, allocation, inverse, force, torque)
    w, qx, qy, qz = x[6], x[7], x[8], x[9]
    vx, vy, vz = x[3], x[4], x[5]
    p, q, r = x[10], x[11], x[12]
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - w * qz)
    r02 = 2.0 * (qx * qz + w * qy)
    r10 = 2.0 * (qx * qy + w * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - w * qx)
    r20 = 2.0 * (qx * qz - w * qy)
    r21 = 2.0 * (qy * qz + w * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    out[0] = r00 * vx + r01 * vy + r02 * vz  # eq:trans_kin
    out[1] = r10 * vx + r11 * vy + r12 * vz
    out[2] = r20 * vx + r21 * vy + r22 * vz
    g = -packed[P_GRAVITY]  # g^I = (0, 0, -g): R^T g^I = g * (third row of R)
    mass = packed[P_MASS]
    out[3] = r20 * g - (q * vz - r * vy) + force[0] / mass
    out[4] = r21 * g - (r * vx - p * vz) + force[1] / mass
    out[5] = r22 * g - (p * vy - q * vx) + force[2] / mass
    out[6] = 0.5 * (-qx * p - qy * q - qz * r)  # eq:quat_kinematics, q ⊙ (0, omega)
    out[7] = 0.5 * (w * p + qy * r - qz * q)
    out[8] = 0.5 * (w * q - qx * r + qz * p)
    out[9] = 0.5 * (w * r + qx * q - qy * p)
    jx, jy, jz = packed[P_INERTIA], packed[P_INERTIA + 1], packed[P_INERTIA + 2]
    hx, hy, hz = jx * p, jy * q, jz * r  # J omega
    out[10] = packed[P_INERTIA_INV] * (-(q * hz - r * hy) + torque[0])
    out[11] = packed[P_INERTIA_INV + 1] * (-(r * hx - p * hz) + torque[1])
    out[12] = packed[P_INERTIA_INV + 2] * (-(p * hy - q * hx) + torque[2])


@kernel
def specific_force_into(
    x: np.ndarray, u: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray, out: np.ndarray
) -> None:
    """out = f^B / m = a^B - g^B: what an ideal body-mounted accelerometer reads (eq:load_factor · g)."""
    torque = np.empty(3)
    body_force_torque_into(x, u, packed, allocation, inverse, out, torque)
    mass = packed[P_MASS]
    for i in range(3):
        out[i] = out[i] / mass


# ------------------------------------------------------------------------------------------------
# Python API (allocating)


def state_derivative(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """x_dot = f(x) + g(x) u of eq:x_dot_big (13-vector)."""
    out = np.empty(STATE_DIM)
    state_derivative_into(np.asarray(x, dtype=float), np.asarray(u, dtype=float), params.packed, params.allocation,
                          params.allocation_inverse, out)
    return out


def body_wrench(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """Total body force f^B and torque tau^B (eq:wrench)."""
    force, torque = np.empty(3), np.empty(3)
    body_force_torque_into(np.asarray(x, dtype=float), np.asarray(u, dtype=float), params.packed, params.allocation,
                           params.allocation_inverse, force, torque)
    return force, torque


def specific_force(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """f^B / m = a^B - g^B (eq:load_factor · g)."""
    out = np.empty(3)
    specific_force_into(np.asarray(x, dtype=float), np.asarray(u, dtype=float), params.packed, params.allocation,
                        params.allocation_inverse, out)
    return out


def aero_force(body_velocity: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Parasitic drag f_aero^B = -c_V ∘ (|v^B| v^B)."""  # eq:aero_thrust
    velocity = np.asarray(body_velocity, dtype=float)
    return -params.translational_drag * math.sqrt(float(velocity @ velocity)) * velocity


def aero_force_jacobian(body_velocity: np.ndarray, params: VehicleParams) -> np.ndarray:
    """d f_aero^B / d v^B = -diag(c_V) (|v| I + v v^T / |v|)."""
    velocity = np.asarray(body_velocity, dtype=float)
    speed = math.sqrt(float(velocity @ velocity))
    if speed == 0.0:
        return np.zeros((3, 3))
    return -params.translational_drag[:, None] * (speed * np.eye(3) + np.outer(velocity, velocity) / speed)


def aero_moment(body_rates: np.ndarray, params: VehicleParams, body_velocity: np.ndarray | None = None) -> np.ndarray:
    """Rotational damping tau_aero^B = -D_omega omega^B (× |v^B| with rotational_damping_law = speed_scaled)."""
    scale = 1.0
    if params.rotational_damping_law == DampingLaw.SPEED_SCALED:
        scale = float(np.linalg.norm(np.zeros(3) if body_velocity is None else body_velocity))
    return -params.rotational_damping * scale * np.asarray(body_rates, dtype=float)  # eq:aero_moment


def acceleration_rows(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """(v_dot^B, omega_dot^B): the rows of x_dot that INDI inverts (6-vector)."""
    derivative = state_derivative(x, u, params)
    return np.concatenate([derivative[3:6], derivative[10:13]])


def load_factor(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """n̄ = (T^B + f_aero^B) / (m g), the non-gravitational load in g (eq:load_factor)."""
    return specific_force(x, u, params) / params.gravity
