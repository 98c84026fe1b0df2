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

from functools import lru_cache

import numpy as np
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState

from ea_controller.config import FlatnessConfig, LqrConfig
from ea_controller.control_kernels import (
    desired_rotation_into,
    flatness_virtual_input_into,
    limit_thrust_vector_into,
    lqr_virtual_input_into,
    perceived_error12_into,
)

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
    import control  # python-control (+ scipy.signal, matplotlib: ~2 s of CPU) only for the LQR law

    gain, _, _ = control.lqr(a, b, q, r)
    gain = np.array(gain, dtype=float)
    gain.setflags(write=False)
    return gain


def perceived_error12(x_hat: np.ndarray, ref: ReferenceState) -> np.ndarray:
    """ε̂ = x̂ - x_ref in (ξ, v^B, Θ, ω^B) with the Euler-angle differences wrapped to (-π, π] (eq:err_perc)."""
    out = np.empty(12)
    perceived_error12_into(np.asarray(x_hat, dtype=float), ref.setpoint(), out)
    return out


def virtual_input_lqr(gain: np.ndarray, x_hat: np.ndarray, ref: ReferenceState) -> np.ndarray:
    """ν = -K ε̂ (public code; no feed-forward, and ν_x, ν_y are unactuated downstream)."""
    out = np.empty(VIRTUAL_DIM)
    lqr_virtual_input_into(np.asarray(x_hat, dtype=float), ref.setpoint(), np.asarray(gain, dtype=float), out)
    return out


def desired_rotation(thrust_direction: np.ndarray, yaw: float, fallback: np.ndarray) -> np.ndarray:
    """R_des = [b1 b2 b3] from b3 and the yaw, ZYX-consistent (see the kernel desired_rotation_into)."""
    out = np.empty((3, 3))
    desired_rotation_into(np.asarray(thrust_direction, dtype=float), float(yaw), np.asarray(fallback, dtype=float),
                          out)
    return out


def limit_thrust_vector(thrust: np.ndarray, limit: float) -> np.ndarray:
    """The demanded thrust vector f_des [N, world] shortened to |f| <= ``limit`` with altitude first."""
    out = np.array(thrust, dtype=float)
    limit_thrust_vector_into(out, float(limit))
    return out


def virtual_input_flatness(x_hat: np.ndarray, ref: ReferenceState, cfg: FlatnessConfig, params: VehicleParams,
                           measured_acceleration: np.ndarray | None = None, thrust_base: float = 0.0) -> np.ndarray:
    """ν of eq:virtual_inp (cascade on the flat output ξ, geometric attitude inner law); with a measured body
    acceleration v̇^B and the thrust flown, the incremental (cascaded INDI) thrust vector sets the attitude."""
    out = np.empty(VIRTUAL_DIM)
    incremental = measured_acceleration is not None
    measured = np.zeros(3) if measured_acceleration is None else np.asarray(measured_acceleration, dtype=float)
    flatness_virtual_input_into(np.asarray(x_hat, dtype=float), ref.setpoint(), cfg.packed, params.packed, out,
                                incremental, measured, float(thrust_base))
    return out
