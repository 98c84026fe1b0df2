"""x-frame rotor allocation (appendix "Actuation Dynamics"): wrench u ↔ four rotor thrusts.

Rotors: 1 front-right, 2 rear-right, 3 rear-left, 4 front-left, each at distance l from the
centre, so at (±l/√2, ±l/√2) in the FLU body frame (REP-103). Thrust T_i = k_T Omega_i^2
(eq:thrust_single), reaction torque (-1)^i k_M Omega_i^2 (eq:drag_torque). The allocation matrix
M (u = M T) is :attr:`ea_model.params.VehicleParams.allocation`.

Sign note: the appendix writes tau_y = l/√2 ((T1+T4) - (T2+T3)) (front minus rear), which is the
forward-right-down convention. In FLU, thrust along +z at a front rotor pitches the nose *down*,
i.e. negative tau_y, so here tau_y = l/√2 ((T2+T3) - (T1+T4)). tau_x = l/√2 ((T3+T4) - (T1+T2))
is the same in both.

Kernels take the packed parameters (``VehicleParams.packed``) and the allocation matrices; the
``params``-taking functions at the end are the allocating Python API.
"""

from __future__ import annotations

import math

import numpy as np

from ea_model.jit import kernel
from ea_model.params import (
    P_BOX_THRUST,
    P_BOX_TORQUE,
    P_INDUCED_DRAG,
    P_MAX_ROTOR_THRUST,
    P_SATURATION,
    P_THRUST_CONSTANT,
    VehicleParams,
)

# geometry_msgs/WrenchStamped: force (x, y, z), torque (x, y, z); the collective thrust is force.z
WRENCH_SIZE = 6
WRENCH_THRUST = 2
WRENCH_TORQUE = slice(3, 6)


def wrench_vector(u: np.ndarray) -> np.ndarray:
    """The 6-float wrench message vector of a wrench u = (thrust, tau_x, tau_y, tau_z)."""
    out = np.zeros(WRENCH_SIZE)
    out[WRENCH_THRUST] = u[0]
    out[WRENCH_TORQUE] = u[1:4]
    return out


def wrench_from_vector(vector: np.ndarray) -> np.ndarray:
    """u = (thrust, tau_x, tau_y, tau_z) of wrench message vectors (6,) or (N, 6)."""
    vector = np.asarray(vector, dtype=float)
    return np.concatenate([vector[..., WRENCH_THRUST:WRENCH_THRUST + 1], vector[..., WRENCH_TORQUE]], axis=-1)


SATURATION_TOLERANCE = 1e-9


@kernel
def _largest_feasible_fraction(base: np.ndarray, step: np.ndarray, upper: float) -> float:
    """Largest s in [0, 1] with base + s step inside [0, upper] rotor by rotor (base is inside)."""
    fraction = 1.0
    for i in range(4):
        b, d = base[i], step[i]
        if d > 1e-15 and b + d > upper:
            fraction = min(fraction, (upper - b) / d)
        elif d < -1e-15 and b + d < 0.0:
            fraction = min(fraction, -b / d)
    return max(fraction, 0.0)


@kernel
def saturate_wrench_into(
    wrench: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray, out: np.ndarray
) -> bool:
    """out = the wrench the rotors can deliver, rotor thrusts kept in [0, k_T Omega_max^2]; True if it was cut.

    Feasible wrenches pass unchanged. Otherwise authority is shared by priority, as flight stacks
    do: collective thrust first (clipped to [0, 4 T_max]), then the roll/pitch torque (scaled along
    its direction), then yaw torque (scaled) with whatever margin is left, so a yaw demand never
    costs lift or attitude control. ``out`` may be ``wrench``.

    With ``vehicle.saturation = wrench_box`` (the public code's u_sat.m) each component is clipped on its
    own: thrust to box_thrust_range, each torque to ±box_torque_limit; no mixer, no priority.
    """
    if packed[P_SATURATION] != 0.0:
        return _box_into(wrench, packed, out)
    upper = packed[P_MAX_ROTOR_THRUST]
    thrusts = np.empty(4)
    feasible = True
    for i in range(4):
        total = 0.0
        for j in range(4):
            total += inverse[i, j] * wrench[j]
        thrusts[i] = total
        if total < 0.0 or total > upper:
            feasible = False
    if feasible:
        for i in range(4):
            out[i] = wrench[i]
        return False
    collective = min(max(wrench[0], 0.0), 4.0 * upper)
    tau_x, tau_y, tau_z = wrench[1], wrench[2], wrench[3]
    base = np.empty(4)
    roll_pitch = np.empty(4)
    yaw = np.empty(4)
    for i in range(4):
        base[i] = 0.25 * collective
        roll_pitch[i] = inverse[i, 1] * tau_x + inverse[i, 2] * tau_y
        yaw[i] = inverse[i, 3] * tau_z
    fraction = _largest_feasible_fraction(base, roll_pitch, upper)
    for i in range(4):
        base[i] += fraction * roll_pitch[i]
    fraction = _largest_feasible_fraction(base, yaw, upper)
    for i in range(4):
        base[i] = min(max(base[i] + fraction * yaw[i], 0.0), upper)
    for i in range(4):
        total = 0.0
        for j in range(4):
            total += allocation[i, j] * base[j]
        out[i] = total
    return True


@kernel
def _box_into(wrench: np.ndarray, packed: np.ndarray, out: np.ndarray) -> bool:
    """The wrench box of the public code: every component clipped to its own range; True if one was cut."""
    low, high = packed[P_BOX_THRUST], packed[P_BOX_THRUST + 1]
    cut = False
    value = min(max(wrench[0], low), high)
    cut = cut or value != wrench[0]
    out[0] = value
    for i in range(3):
        limit = packed[P_BOX_TORQUE + i]
        value = min(max(wrench[1 + i], -limit), limit)
        cut = cut or value != wrench[1 + i]
        out[1 + i] = value
    return cut


@kernel
def is_saturated_kernel(wrench: np.ndarray, packed: np.ndarray, inverse: np.ndarray) -> bool:
    """True when the wrench leaves what the actuators deliver: some rotor outside [0, T_max] (tolerance
    SATURATION_TOLERANCE), or, with the wrench box, some component outside its range."""
    if packed[P_SATURATION] != 0.0:
        scratch = np.empty(4)
        return _box_into(wrench, packed, scratch)
    upper = packed[P_MAX_ROTOR_THRUST]
    for i in range(4):
        total = 0.0
        for j in range(4):
            total += inverse[i, j] * wrench[j]
        if total < -SATURATION_TOLERANCE or total > upper + SATURATION_TOLERANCE:
            return True
    return False


@kernel
def effective_wrench_into(
    wrench: np.ndarray, body_velocity_z: float, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    out: np.ndarray, d_velocity_z: np.ndarray, d_wrench: np.ndarray,
) -> None:
    """Rotor wrench after the induced-drag correction T̂_i = k_T Omega_i^2 - k_V V_in Omega_i.

    V_in is the axial inflow speed through the disks, v^B_z. Writes the wrench to ``out``, its
    derivative with respect to v^B_z to ``d_velocity_z`` (4,) and with respect to the delivered
    wrench to ``d_wrench`` (4x4). With k_V = 0 (the default) the wrench passes through unchanged.
    """
    k_v = packed[P_INDUCED_DRAG]
    if k_v == 0.0:
        for i in range(4):
            out[i] = wrench[i]
            d_velocity_z[i] = 0.0
            for j in range(4):
                d_wrench[i, j] = 1.0 if i == j else 0.0
        return
    k_t = packed[P_THRUST_CONSTANT]
    omega = np.empty(4)
    for i in range(4):
        total = 0.0
        for j in range(4):
            total += inverse[i, j] * wrench[j]
        omega[i] = math.sqrt(max(total, 1e-12) / k_t)
    for i in range(4):
        inflow_term = 0.0
        for j in range(4):
            inflow_term += allocation[i, j] * omega[j]
        out[i] = wrench[i] - k_v * body_velocity_z * inflow_term
        d_velocity_z[i] = -k_v * inflow_term
    for i in range(4):
        for j in range(4):
            total = 0.0
            for m in range(4):
                total += allocation[i, m] * inverse[m, j] / (2.0 * k_t * omega[m])
            d_wrench[i, j] = (1.0 if i == j else 0.0) - k_v * body_velocity_z * total


# ------------------------------------------------------------------------------------------------
# Python API (allocating)


def allocation_matrix(params: VehicleParams) -> np.ndarray:
    """M with u = M T, u = (collective thrust, tau_x, tau_y, tau_z), T = rotor thrusts."""
    return params.allocation


def wrench_to_rotor_thrusts(wrench: np.ndarray, params: VehicleParams) -> np.ndarray:
    """T = M^-1 u (may be negative or above the limit: no saturation here)."""
    return params.allocation_inverse @ np.asarray(wrench, dtype=float)


def rotor_thrusts_to_wrench(thrusts: np.ndarray, params: VehicleParams) -> np.ndarray:
    """u = M T."""
    return params.allocation @ np.asarray(thrusts, dtype=float)


def saturate_wrench(wrench: np.ndarray, params: VehicleParams) -> np.ndarray:
    """The deliverable wrench (see :func:`saturate_wrench_into`)."""
    out = np.empty(4)
    saturate_wrench_into(np.asarray(wrench, dtype=float), params.packed, params.allocation,
                         params.allocation_inverse, out)
    return out


def is_saturated(wrench: np.ndarray, params: VehicleParams) -> bool:
    """True when some rotor would leave [0, T_max] for this wrench."""
    return bool(is_saturated_kernel(np.asarray(wrench, dtype=float), params.packed, params.allocation_inverse))


def rotor_speeds(wrench: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Omega_i = sqrt(T_i / k_T) [rad/s] of a deliverable wrench (negative thrusts read as 0)."""
    thrusts = np.maximum(wrench_to_rotor_thrusts(wrench, params), 0.0)
    return np.sqrt(thrusts / params.thrust_constant)


def effective_wrench(
    wrench: np.ndarray, body_velocity: np.ndarray, params: VehicleParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(corrected wrench, d wrench / d v^B (4x3), d wrench / d u (4x4)) of the induced-drag correction."""
    out, d_vz, d_wrench = np.empty(4), np.empty(4), np.empty((4, 4))
    effective_wrench_into(np.asarray(wrench, dtype=float), float(body_velocity[2]), params.packed,
                          params.allocation, params.allocation_inverse, out, d_vz, d_wrench)
    d_velocity = np.zeros((4, 3))
    d_velocity[:, 2] = d_vz
    return out, d_velocity, d_wrench
