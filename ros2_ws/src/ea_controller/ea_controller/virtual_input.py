"""Virtual inputs ν = demanded (v̇^B, ω̇^B) for the INDI inversion (eq:u_EA).

Two laws, selected by ``controller.virtual_input``:

``lqr`` (the public code): ν = -K ε̂ with ε̂ = x̂ - x_ref in the paper's 12 coordinates
(ξ, v^B, Θ, ω^B) (eq:err_perc) and K the continuous LQR gain of a 12-state double integrator
(ξ̇ = v, v̇ = a, Θ̇ = ω, ω̇ = α; inputs a, α) with Bryson weights. There is no feed-forward, and, as
in the public code, the world-frame position error is paired with the *body*-frame velocity error.
K couples ξ_i and v_i into a_i and Θ_i and ω_i into α_i, but the rows v̇_x, v̇_y of the plant are
unactuated (thrust acts along body z only), so the pseudo-inverse in INDI drops ν_x and ν_y:
this law has *no lateral position or velocity feedback*. The vehicle follows the reference
laterally only through tracking the reference attitude Θ_ref (and ω_ref), i.e. open loop in
position. That is the public code's behaviour and is kept deliberately.

``flatness`` (the paper's text, eq:virtual_inp with eq:error_dot_y): an output-tracking cascade
on the flat output ξ: a_des = a_ref + K_p (ξ_ref - ξ̂) + K_v (ξ̇_ref - R̂ v̂^B); the thrust vector
f_des = m (a_des - g^I) sets the desired body z axis and, with the reference yaw, the desired
attitude R_des; ν_v = R̂^T a_des - ω̂ × v̂^B (only its z row is actuated and yields the collective
thrust f_des · b̂_3 minus the modelled drag); ν_ω is a geometric SO(3) attitude law toward R_des.
Attitude law (Lee-type): e_R = vee(½(R_des^T R̂ - R̂^T R_des)), ω_d = R̂^T R_des ω_ref,
ν_ω = -K_R e_R - K_ω (ω̂ - ω_d) + ω̇_ff with ω̇_ff = R̂^T R_des ω̇_ref - ω̂ × ω_d (the exact derivative
of ω_d if R_des turned at ω_ref). Simplifications: (i) the desired angular rate and acceleration
are the reference's ω_ref and ω̇_ref transported into the current body frame, not the derivatives
of R_des (which would need the estimated jerk); at zero tracking error R_des = R_ref and they
coincide, so ν is then pure feed-forward. (ii) f_des ignores
the lateral drag (as the reference's own attitude does); it is left to the position feedback,
which gives a steady position lag of about |f_aero,xy| / (m K_p). (iii) |f_des| is capped at
``max_thrust_fraction`` of the rotors' total thrust, altitude first (see :func:`limit_thrust_vector`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import control
import numpy as np
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState
from ea_model.rotations import cross, quat_to_rotmat, wrap_angle
from ea_model.state import ERR_ATT, POS, QUAT, RATE, VEL, to_euler_state

from ea_controller.config import FlatnessConfig, LqrConfig

VIRTUAL_DIM = 6


def virtual_model(cfg: LqrConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, Q, R) of the 12-state double-integrator virtual model with Bryson weights."""
    a = np.zeros((12, 12))
    a[0:3, 3:6] = np.eye(3)  # ξ̇ = v
    a[6:9, 9:12] = np.eye(3)  # Θ̇ = ω
    b = np.zeros((12, 6))
    b[3:6, 0:3] = np.eye(3)  # v̇ = a
    b[9:12, 3:6] = np.eye(3)  # ω̇ = α
    tolerances = np.repeat(
        [cfg.position_tolerance, cfg.velocity_tolerance, cfg.angle_tolerance, cfg.rate_tolerance], 3
    )
    budgets = np.array([cfg.linear_acceleration_budget] * 3 + list(cfg.angular_acceleration_budget))
    q = np.diag(1.0 / tolerances**2)
    r = np.diag(1.0 / budgets**2)
    return a, b, q, r


@lru_cache(maxsize=8)
def lqr_gain(cfg: LqrConfig) -> np.ndarray:
    """K (6x12) of the continuous LQR on the virtual model; read-only (cached per config)."""
    a, b, q, r = virtual_model(cfg)
    gain, _, _ = control.lqr(a, b, q, r)
    gain = np.array(gain, dtype=float)
    gain.setflags(write=False)
    return gain


def perceived_error12(x_hat: np.ndarray, ref: ReferenceState) -> np.ndarray:
    """ε̂ = x̂ - x_ref in (ξ, v^B, Θ, ω^B) with the Euler-angle differences wrapped to (-π, π]."""
    err = to_euler_state(x_hat) - ref.state12()  # eq:err_perc
    err[ERR_ATT] = wrap_angle(err[ERR_ATT])
    return err


def virtual_input_lqr(gain: np.ndarray, x_hat: np.ndarray, ref: ReferenceState) -> np.ndarray:
    """ν = -K ε̂ (public code; no feed-forward, and ν_x, ν_y are unactuated downstream)."""
    return -gain @ perceived_error12(x_hat, ref)


def _vee(m: np.ndarray) -> np.ndarray:
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def desired_rotation(thrust_direction: np.ndarray, yaw: float, fallback: np.ndarray) -> np.ndarray:
    """R_des = [b1 b2 b3] from b3 and the yaw, ZYX-consistent (its ZYX yaw equals ``yaw``).

    y_c = (-sin ψ, cos ψ, 0), b1 = y_c × b3 / |y_c × b3|, b2 = b3 × b1. ``fallback`` (the current
    attitude) supplies b3 when the thrust vector vanishes (free fall) and b1 when b3 ∥ y_c.
    """
    norm = math.sqrt(float(thrust_direction @ thrust_direction))
    b3 = thrust_direction / norm if norm > 1e-9 else fallback[:, 2]
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    b1 = cross(y_c, b3)
    b1_norm = math.sqrt(float(b1 @ b1))
    if b1_norm < 1e-9:
        b1 = fallback[:, 0] - (fallback[:, 0] @ b3) * b3
        b1_norm = math.sqrt(float(b1 @ b1))
    b1 = b1 / b1_norm
    b2 = cross(b3, b1)
    return np.column_stack([b1, b2, b3])


def limit_thrust_vector(thrust: np.ndarray, limit: float) -> np.ndarray:
    """The demanded thrust vector f_des [N, world] shortened to |f| <= ``limit`` with altitude first.

    Inside the limit f is returned unchanged (the same array). Beyond it the vertical component is kept
    (clipped to the limit) and the horizontal one scaled to the remaining sqrt(limit^2 - f_z^2), so a
    saturated maneuver costs lateral acceleration, never lift.
    """
    magnitude_sq = float(thrust @ thrust)
    if magnitude_sq <= limit * limit:
        return thrust
    vertical = min(max(float(thrust[2]), -limit), limit)
    horizontal = thrust[0:2]
    horizontal_norm = math.sqrt(float(horizontal @ horizontal))
    room = math.sqrt(max(limit * limit - vertical * vertical, 0.0))
    scale = room / horizontal_norm if horizontal_norm > 0.0 else 0.0
    return np.array([horizontal[0] * scale, horizontal[1] * scale, vertical])


def virtual_input_flatness(
    x_hat: np.ndarray, ref: ReferenceState, cfg: FlatnessConfig, params: VehicleParams
) -> np.ndarray:
    """ν of eq:virtual_inp (cascade on the flat output ξ, geometric attitude inner law)."""
    rotation = quat_to_rotmat(x_hat[QUAT])
    velocity_body = x_hat[VEL]
    rates = x_hat[RATE]

    # eq:error_dot_y, r = 2 on ξ: ξ̈ = a_ref - K_v ε̇ - K_p ε
    a_des = (
        ref.acceleration
        + np.asarray(cfg.position_gain) * (ref.position - x_hat[POS])
        + np.asarray(cfg.velocity_gain) * (ref.velocity - rotation @ velocity_body)
    )
    f_des = params.mass * (a_des - params.gravity_world)
    limited = limit_thrust_vector(f_des, cfg.max_thrust_fraction * params.max_collective_thrust)
    if limited is not f_des:  # saturated: demand only what the rotors can give
        f_des = limited
        a_des = f_des / params.mass + params.gravity_world
    r_des = desired_rotation(f_des, ref.yaw, rotation)

    nu = np.empty(VIRTUAL_DIM)
    # ξ̈ = R (v̇^B + ω × v^B)  =>  demanded v̇^B (eq:virtual_inp, translational rows)
    nu[0:3] = rotation.T @ a_des - cross(rates, velocity_body)

    # Attitude: ω̇ = -K_R e_R - K_ω (ω - ω_d) + ω̇_ff (eq:error_dot_y on SO(3), r = 2)
    relative = rotation.T @ r_des  # R̂^T R_des
    e_rot = 0.5 * _vee(r_des.T @ rotation - relative)
    omega_d = relative @ ref.body_rates
    omega_dot_ff = relative @ ref.body_angular_acceleration - cross(rates, omega_d)
    nu[3:6] = (
        -np.asarray(cfg.attitude_gain) * e_rot
        - np.asarray(cfg.rate_gain) * (rates - omega_d)
        + omega_dot_ff
    )
    return nu
