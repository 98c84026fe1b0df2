"""The public code's reference construction (``f_Trajectory.m``), the alternative to exact flatness.

``reference.construction: paper_code`` takes the flat outputs (ξ, ψ) and their derivatives from the same
generators as the flatness construction (eq:ref_diff; for the code's lemniscate ψ = unwrap(atan2(ẏ, ẋ)),
which the continuous tangent yaw of :mod:`ea_reference.trajectories` equals) and builds the attitude and
rates the way ``f_Trajectory.m`` of ``ansfl/Estimation-Aware-Control`` does:

* yaw-frame acceleration a^ψ = Rz(ψ)ᵀ ξ̈ (drag ignored), then
  φ = atan2(−a^ψ_y, a^ψ_z + g) and θ = atan2(a^ψ_x, √(a^ψ_y² + (a^ψ_z + g)²)).
  That split is exact for R = Rz Rx(φ) Ry(θ), but the code composes R = Rz(ψ) Ry(θ) Rx(φ) (its ZYX
  convention), so the body z axis is off the thrust direction (by up to 0.0082° at T = 20 s, 0.49° at
  T = 10 s on the code's lemniscate);
* v^B = Rᵀ ξ̇;
* Euler rates Θ̇ by MATLAB's ``gradient(Θ, h)`` of the continuous angles: central differences
  (Θ(t + h) − Θ(t − h)) / 2h, one-sided (Θ(h) − Θ(0)) / h at the first sample t = 0; body rates
  ω^B = T(φ, θ) Θ̇ with T the Euler-rate-to-body-rate matrix of the code;
* ω̇^B (not in the code, whose LQR law has no feed-forward; only the flatness virtual input reads it): the
  same difference rule applied to ω^B.

The differences are evaluated pointwise from the closed-form flat outputs, so the value at t_k = k h is
``gradient``'s on the code's grid without needing the whole grid. Not reproduced: the code's *last* sample
(one-sided backward difference at t_f), which drives no step (the code's step k reads x_ref at sample k − 1).
This reproduces the public code; it is not a recommended reference (use ``flatness``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ea_reference._ops import ARRAY, Num, Ops
from ea_reference.trajectories import PositionJet, YawJet

FlatFunction = Callable[[Num, Ops], tuple[PositionJet, YawJet]]


@dataclass(frozen=True)
class CodeAttitude:
    """The attitude part of the code's x_ref for N times: R (N, 3, 3), ZYX angles with ψ wrapped to [-π, π],
    v^B, ω^B and the numerical ω̇^B (N, 3 each)."""

    rotation: np.ndarray
    euler: np.ndarray
    body_velocity: np.ndarray
    body_rates: np.ndarray
    body_angular_acceleration: np.ndarray


def _column(value: Num, n: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(value, dtype=float), (n,))


def code_angles(flat: FlatFunction, times: np.ndarray, gravity: float) -> np.ndarray:
    """(N, 3) continuous (φ, θ, ψ) of f_Trajectory.m at ``times``: roll/pitch of the yaw-frame acceleration."""
    n = times.shape[0]
    (_, _, acceleration, _, _), (yaw, _, _) = flat(times, ARRAY)
    psi = _column(yaw, n)
    ax, ay, az = (_column(a, n) for a in acceleration)
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    ax_yaw = cos_psi * ax + sin_psi * ay
    ay_yaw = -sin_psi * ax + cos_psi * ay
    lift = az + gravity
    phi = np.arctan2(-ay_yaw, lift)
    theta = np.arctan2(ax_yaw, np.sqrt(ay_yaw**2 + lift**2))
    return np.column_stack([phi, theta, psi])


def _difference(values: Callable[[np.ndarray], np.ndarray], times: np.ndarray, step: float) -> np.ndarray:
    """MATLAB gradient's rule at each time: central (f(t+h) − f(t−h)) / 2h, forward (f(h) − f(0)) / h at t = 0."""
    first = times < 0.5 * step
    lower = np.where(first, times, times - step)
    span = np.where(first, step, 2.0 * step)[:, None]
    return (values(times + step) - values(lower)) / span


def _body_rates(angles: np.ndarray, euler_rates: np.ndarray) -> np.ndarray:
    """ω^B = T(φ, θ) Θ̇ (f_Trajectory.m's T_I_B)."""
    phi, theta = angles[:, 0], angles[:, 1]
    d_phi, d_theta, d_psi = euler_rates[:, 0], euler_rates[:, 1], euler_rates[:, 2]
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    return np.column_stack([d_phi - st * d_psi, cf * d_theta + sf * ct * d_psi, -sf * d_theta + cf * ct * d_psi])


def code_body_rates(flat: FlatFunction, times: np.ndarray, gravity: float, step: float) -> np.ndarray:
    """(N, 3) ω^B of f_Trajectory.m: T(φ, θ) times the numerical Euler rates (spacing ``step``)."""
    euler_rates = _difference(lambda t: code_angles(flat, t, gravity), times, step)
    return _body_rates(code_angles(flat, times, gravity), euler_rates)


def rotation_zyx(angles: np.ndarray) -> np.ndarray:
    """(N, 3, 3) R = Rz(ψ) Ry(θ) Rx(φ) of rows (φ, θ, ψ) (f_Trajectory.m's R_B_I)."""
    cf, sf = np.cos(angles[:, 0]), np.sin(angles[:, 0])
    ct, st = np.cos(angles[:, 1]), np.sin(angles[:, 1])
    cp, sp = np.cos(angles[:, 2]), np.sin(angles[:, 2])
    rotation = np.empty((angles.shape[0], 3, 3))
    rotation[:, 0, 0], rotation[:, 0, 1], rotation[:, 0, 2] = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
    rotation[:, 1, 0], rotation[:, 1, 1], rotation[:, 1, 2] = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
    rotation[:, 2, 0], rotation[:, 2, 1], rotation[:, 2, 2] = -st, sf * ct, cf * ct
    return rotation


def code_attitude(flat: FlatFunction, times: np.ndarray, gravity: float, step: float) -> CodeAttitude:
    """Attitude, body velocity and rates of f_Trajectory.m at ``times`` (see the module docstring)."""
    t = np.asarray(times, dtype=float).reshape(-1)
    n = t.shape[0]
    if not (math.isfinite(step) and step > 0.0):
        raise ValueError(f"reference.gradient_step_s = {step!r}: must be a finite number > 0")
    angles = code_angles(flat, t, gravity)
    rotation = rotation_zyx(angles)
    _, velocity, _, _, _ = flat(t, ARRAY)[0]
    world_velocity = np.column_stack([_column(v, n) for v in velocity])
    body_velocity = np.einsum("nji,nj->ni", rotation, world_velocity)  # v^B = Rᵀ ξ̇
    rates = code_body_rates(flat, t, gravity, step)
    angular_acceleration = _difference(lambda s: code_body_rates(flat, s, gravity, step), t, step)
    psi = angles[:, 2]  # wrapToPi: values in [-π, π] pass untouched
    wrapped = np.where(np.abs(psi) <= math.pi, psi, np.mod(psi + math.pi, 2.0 * math.pi) - math.pi)
    euler = np.column_stack([angles[:, 0], angles[:, 1], wrapped])
    return CodeAttitude(rotation, euler, body_velocity, rates, angular_acceleration)
