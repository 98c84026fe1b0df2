"""x-frame rotor allocation (appendix "Actuation Dynamics"): wrench u ↔ four rotor thrusts.

Rotors: 1 front-right, 2 rear-right, 3 rear-left, 4 front-left, each at distance l from the
centre, so at (±l/√2, ±l/√2) in the FLU body frame (REP-103). Thrust T_i = k_T Omega_i^2
(eq:thrust_single), reaction torque (-1)^i k_M Omega_i^2 (eq:drag_torque).

Sign note: the appendix writes tau_y = l/√2 ((T1+T4) - (T2+T3)) (front minus rear), which is the
forward-right-down convention. In FLU, thrust along +z at a front rotor pitches the nose *down*,
i.e. negative tau_y, so here tau_y = l/√2 ((T2+T3) - (T1+T4)). tau_x = l/√2 ((T3+T4) - (T1+T2))
is the same in both.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ea_model.params import VehicleParams


@lru_cache(maxsize=16)
def _allocation(params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    d = params.arm_length / math.sqrt(2.0)
    c = params.torque_constant / params.thrust_constant
    allocation = np.array([
        [1.0, 1.0, 1.0, 1.0],
        [-d, -d, d, d],
        [-d, d, d, -d],
        [-c, c, -c, c],
    ])
    return allocation, np.linalg.inv(allocation)


def allocation_matrix(params: VehicleParams) -> np.ndarray:
    """M with u = M T, u = (collective thrust, tau_x, tau_y, tau_z), T = rotor thrusts."""
    return _allocation(params)[0]


def wrench_to_rotor_thrusts(wrench: np.ndarray, params: VehicleParams) -> np.ndarray:
    """T = M^-1 u (may be negative or above the limit: no saturation here)."""
    return _allocation(params)[1] @ wrench


def rotor_thrusts_to_wrench(thrusts: np.ndarray, params: VehicleParams) -> np.ndarray:
    """u = M T."""
    return _allocation(params)[0] @ thrusts


def _largest_feasible_fraction(base: np.ndarray, step: np.ndarray, upper: float) -> float:
    """Largest s in [0, 1] with base + s step inside [0, upper] rotor by rotor (base is inside)."""
    fraction = 1.0
    for b, d in zip(base, step, strict=True):
        if d > 1e-15 and b + d > upper:
            fraction = min(fraction, (upper - b) / d)
        elif d < -1e-15 and b + d < 0.0:
            fraction = min(fraction, -b / d)
    return max(fraction, 0.0)


def saturate_wrench(wrench: np.ndarray, params: VehicleParams) -> np.ndarray:
    """The wrench the rotors can deliver, rotor thrusts kept in [0, k_T Omega_max^2].

    Feasible wrenches pass unchanged. Otherwise authority is shared by priority, as flight stacks
    do: collective thrust first (clipped to [0, 4 T_max]), then the roll/pitch torque (scaled along
    its direction), then yaw torque (scaled) with whatever margin is left, so a yaw demand never
    costs lift or attitude control.
    """
    allocation, inverse = _allocation(params)
    upper = params.max_rotor_thrust
    thrusts = inverse @ wrench
    if np.all(thrusts >= 0.0) and np.all(thrusts <= upper):
        return np.array(wrench, dtype=float)
    collective = min(max(float(wrench[0]), 0.0), 4.0 * upper)
    base = np.full(4, 0.25 * collective)
    roll_pitch = inverse @ np.array([0.0, wrench[1], wrench[2], 0.0])
    base = base + _largest_feasible_fraction(base, roll_pitch, upper) * roll_pitch
    yaw = inverse @ np.array([0.0, 0.0, 0.0, wrench[3]])
    base = base + _largest_feasible_fraction(base, yaw, upper) * yaw
    return allocation @ np.clip(base, 0.0, upper)


def is_saturated(wrench: np.ndarray, params: VehicleParams, tolerance: float = 1e-9) -> bool:
    """True when some rotor would leave [0, T_max] for this wrench."""
    thrusts = wrench_to_rotor_thrusts(wrench, params)
    return bool(np.any(thrusts < -tolerance) or np.any(thrusts > params.max_rotor_thrust + tolerance))


def rotor_speeds(wrench: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Omega_i = sqrt(T_i / k_T) [rad/s] of a deliverable wrench (negative thrusts read as 0)."""
    thrusts = np.maximum(wrench_to_rotor_thrusts(wrench, params), 0.0)
    return np.sqrt(thrusts / params.thrust_constant)


def effective_wrench(
    wrench: np.ndarray, body_velocity: np.ndarray, params: VehicleParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotor wrench after the induced-drag correction T̂_i = k_T Omega_i^2 - k_V V_in Omega_i.

    V_in is taken as the axial inflow speed through the disks, v^B_z. Returns the wrench and its
    derivatives with respect to v^B (4x3) and to the delivered wrench u (4x4). With k_V = 0 (the
    default) the correction is off and the wrench passes through unchanged.
    """
    k_v = params.induced_drag_coefficient
    if k_v == 0.0:
        return wrench, np.zeros((4, 3)), np.eye(4)
    allocation, inverse = _allocation(params)
    thrusts = np.maximum(inverse @ wrench, 1e-12)
    omega = np.sqrt(thrusts / params.thrust_constant)
    inflow = body_velocity[2]
    corrected = wrench - k_v * inflow * (allocation @ omega)
    d_velocity = np.zeros((4, 3))
    d_velocity[:, 2] = -k_v * (allocation @ omega)
    d_omega_d_thrust = 1.0 / (2.0 * params.thrust_constant * omega)
    d_wrench = np.eye(4) - k_v * inflow * allocation @ np.diag(d_omega_d_thrust) @ inverse
    return corrected, d_velocity, d_wrench
