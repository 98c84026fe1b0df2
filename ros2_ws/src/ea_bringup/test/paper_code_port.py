"""Independent Python port of the paper's public MATLAB code, used as a test oracle.

Source read: GitHub ``ansfl/Estimation-Aware-Control``, folder ``code/`` (commit f3b69c1c…): ``main.m``,
``S_Init.m``, ``S_Solve.m``, ``sys_params.m``, ``S_Cov.m``, ``S_Bryson.m``, ``J_INDI.m``, ``f_x_u.m``,
``f_RK.m``, ``f_Trajectory.m``, ``u_INDI.m``, ``u_sat.m``, ``J_x_u.m``, ``Linearize_f_x.m`` and the generated
``calc_JA_fast.m`` / ``calc_JB_fast.m``. The quirks it reproduces (and the two files the repository lacks)
are listed in the docstrings below and in ``test_paper_code_literal.py``.

The module imports nothing from the project (``ea_*``) and needs numpy only, so it stays an independent
implementation to check the stack against. It is written from an understanding of the MATLAB files, not
translated line by line: the Jacobian is derived analytically here (the repository ships a symbolic-toolbox
dump), the continuous LQR is solved with a matrix-sign-function Riccati solver, and every run can be batched
(several seeds/modes advance together in one set of numpy calls; each run's numbers do not depend on the
batch it is in).

Conventions (those of the code):
* state x (12) = (ξ^I position [m], v^B body velocity [m/s], Θ = (φ, θ, ψ) ZYX Euler angles [rad],
  ω^B body rates [rad/s]); input u (4) = (collective thrust [N], τ_x, τ_y, τ_z [N m]);
* sample k of every array is time t_k = k dt, k = 0 … N-1, N = round(cycles·period/dt) + 1 (the MATLAB
  index is k + 1); step k (k ≥ 1) produces sample k from sample k-1;
* noise row k is the draw used by step k (row 0 is unused and zero).

Deviations that cannot be avoided (documented in the spec): the noise comes from numpy's PCG64, not from
MATLAB's randn; the missing ``KF_update.m`` and ``h_x.m`` are replaced by a standard linear Kalman update with
C = I; at exactly zero speed the drag Jacobian takes its limit (0) where the MATLAB dump evaluates 0·Inf = NaN.

Options that are not in the code (defaults reproduce it): a reference given as arrays
(``run_port_batch(reference=...)``, in place of f_Trajectory.m; ``test_paper_code_literal.py`` hands it the stack's
setpoints to isolate the filter), a measurement update at sample 0 (``PortSettings.update_at_start``) and a
wrapped yaw innovation (``PortSettings.yaw_innovation``). The last two compared the stack before its
``paper_code_literal`` preset did the code's first update and yaw residual (issue #24); they are kept, with their
tests, for diagnostics. ``test_paper_code_as_published.py`` runs the port with none of them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

STATE_DIM = 12
INPUT_DIM = 4
VIRTUAL_DIM = 6
ACCEL_ROWS = np.array([3, 4, 5, 9, 10, 11])  # rows (v̇^B, ω̇^B) that INDI inverts (u_INDI.m)
YAW = 8
INITIAL_COMMANDS = ("zero", "hover")
REFERENCES = ("lemniscate", "hover")
EA_CORRELATIONS = ("covariance", "identity")
YAW_INNOVATIONS = ("unwrapped", "wrapped")


@dataclass(frozen=True)
class PortSettings:
    """Every constant of the public code, with the code's value as default, plus run controls.

    Run controls: ``period_s`` (lemniscate period T, w_f = 2π/T), ``cycles`` (t_f = cycles·T), ``dt``,
    ``ea`` (EA-INDI line of u_INDI.m instead of the commented-out plain INDI line). Port-only options (not
    in the code, defaults reproduce the code): ``initial_command`` ("zero" = the code's u_out(:,1) = 0,
    "hover" = (m g, 0, 0, 0)) and ``ea_correlation`` ("covariance" = the code's normalized covariance,
    "identity" = force Σ̄ = I exactly, a test hook: EA must then equal baseline bit for bit) and
    ``reference`` ("lemniscate" = f_Trajectory.m, "hover" = the all-zero reference: at rest at the origin,
    level, yaw 0; zero amplitudes are *not* a clean hover in the code, because atan2(±0, ±0) flips the yaw
    reference between 0 and ±π wherever cos w t changes sign; a reference given as arrays to
    :func:`run_port_batch` replaces either), ``yaw_innovation`` ("unwrapped" = the code's residual y - x̂
    with the yaw not wrapped, quirk 2; "wrapped" = its yaw component taken as atan2(sin, cos), as a filter
    with a wrap-free attitude residual sees it) and ``update_at_start`` (False = the code: the first
    measurement update is at sample 1; True = also fuse measurement row 0 at sample 0, with P0, as a stack
    whose sensors sample at t = 0 does).
    """

    period_s: float = 20.0
    cycles: float = 1.0
    dt: float = 0.001  # main.m: dt
    ea: bool = False
    # sys_params.m
    mass: float = 0.9689
    gravity: float = 9.81
    inertia: tuple[float, float, float] = (0.01587, 0.01405, 0.02790)
    arm_length: float = 0.15
    rotor_radius: float = 0.125
    air_density: float = 1.225
    max_rotor_speed_rpm: float = 8000.0
    drag_area_xy: float = 0.010
    drag_area_z: float = 0.055
    translational_drag_z_factor: float = 1.5  # c_V = ½ρ (A_xy, A_xy, 1.5 A_z)
    rotational_drag_z_factor: float = 0.3  # c_W = ½ρ (A_xy, A_xy, 0.3 A_z) L²
    thrust_limit_rotor_factor: float = 8.0  # T_max = 4·2·k_T Ω_max²
    # u_sat.m
    min_thrust: float = 0.5
    yaw_torque_ratio: float = 0.15
    # main.m
    actuator_time_constant_steps: float = 5.0  # time_const = 5 dt, t_tau = dt / time_const
    update_every_steps: int = 1  # u_2_p
    # f_Trajectory.m
    amplitude: tuple[float, float, float] = (5.0, 2.0, 0.75)
    frequency_multiplier: tuple[float, float, float] = (1.0, 2.0, 1.0)
    # S_Cov.m: per-step variances per group (position, body velocity, Euler angles, body rates)
    process_noise_variance: tuple[float, float, float, float] = (1e-8, 1e-8, 1e-8, 5e-7)
    measurement_noise_variance: tuple[float, float, float, float] = (1e-8, 5e-8, 5e-8, 1e-9)
    # S_Init.m
    initial_covariance_scale: float = 0.1
    # S_Bryson.m
    position_tolerance: float = 0.75
    velocity_tolerance: float = 0.75
    angle_tolerance: float = 0.05
    rate_tolerance: float = 0.05
    linear_acceleration_budget: float = 25.0
    angular_acceleration_budget: tuple[float, float, float] = (10.0, 10.0, 150.0)
    # port-only options
    initial_command: str = "zero"
    ea_correlation: str = "covariance"
    reference: str = "lemniscate"
    yaw_innovation: str = "unwrapped"
    update_at_start: bool = False

    def __post_init__(self) -> None:
        """Reject values the code could not run with, naming the field, the value and what is allowed."""
        for name in ("period_s", "cycles", "dt", "mass", "arm_length", "actuator_time_constant_steps",
                     "initial_covariance_scale", "max_rotor_speed_rpm"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"PortSettings.{name} = {value!r}: must be a finite number > 0")
        if not all(j > 0.0 for j in self.inertia) or len(self.inertia) != 3:
            raise ValueError(f"PortSettings.inertia = {self.inertia!r}: must be 3 positive moments")
        if not isinstance(self.update_every_steps, int) or self.update_every_steps < 1:
            raise ValueError(f"PortSettings.update_every_steps = {self.update_every_steps!r}: must be an int >= 1")
        if self.initial_command not in INITIAL_COMMANDS:
            raise ValueError(f"PortSettings.initial_command = {self.initial_command!r}: allowed {INITIAL_COMMANDS}")
        if self.reference not in REFERENCES:
            raise ValueError(f"PortSettings.reference = {self.reference!r}: allowed {REFERENCES}")
        if self.ea_correlation not in EA_CORRELATIONS:
            raise ValueError(f"PortSettings.ea_correlation = {self.ea_correlation!r}: allowed {EA_CORRELATIONS}")
        if self.yaw_innovation not in YAW_INNOVATIONS:
            raise ValueError(f"PortSettings.yaw_innovation = {self.yaw_innovation!r}: allowed {YAW_INNOVATIONS}")
        if not isinstance(self.update_at_start, bool):
            raise ValueError(f"PortSettings.update_at_start = {self.update_at_start!r}: must be True or False")

    @property
    def final_time_s(self) -> float:
        """t_f = cycles · T (main.m's t_f; 25 s there)."""
        return self.cycles * self.period_s

    @property
    def sample_count(self) -> int:
        """N = length(0:dt:t_f)."""
        return round(self.final_time_s / self.dt) + 1

    @property
    def translational_drag(self) -> np.ndarray:
        """c_V [kg/m] per body axis (sys_params.m)."""
        return 0.5 * self.air_density * np.array(
            [self.drag_area_xy, self.drag_area_xy, self.translational_drag_z_factor * self.drag_area_z])

    @property
    def rotational_drag(self) -> np.ndarray:
        """c_W [kg m] per body axis (sys_params.m); the damping torque is c_W ‖v^B‖ ω (f_x_u.m)."""
        return 0.5 * self.air_density * np.array(
            [self.drag_area_xy, self.drag_area_xy, self.rotational_drag_z_factor * self.drag_area_z]
        ) * self.arm_length**2

    @property
    def max_thrust(self) -> float:
        """T_max of sys_params.m: C_T sized so that one rotor gives m g/4 at Ω_max, then 4·2·k_T Ω_max² (= 2 m g)."""
        omega_max = self.max_rotor_speed_rpm / 60.0 * 2.0 * math.pi
        thrust_coefficient = (self.mass * self.gravity / 4.0) / (
            self.air_density * math.pi * omega_max**2 * self.rotor_radius**4)
        thrust_constant = self.air_density * math.pi * thrust_coefficient * self.rotor_radius**4
        return self.thrust_limit_rotor_factor * thrust_constant * omega_max**2

    @property
    def lag_factor(self) -> float:
        """t_tau = dt / time_const of main.m (forward-Euler first-order lag; 0.2 at the defaults)."""
        return self.dt / (self.actuator_time_constant_steps * self.dt)


def wrench_limits(settings: PortSettings) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) of the per-component box of u_sat.m on (thrust, τ_x, τ_y, τ_z)."""
    t_max = settings.max_thrust
    roll_pitch = (t_max - settings.min_thrust) * (settings.arm_length / 2.0) * math.sin(math.pi / 4.0)
    yaw = roll_pitch * settings.yaw_torque_ratio
    return (np.array([settings.min_thrust, -roll_pitch, -roll_pitch, -yaw]),
            np.array([t_max, roll_pitch, roll_pitch, yaw]))


def saturate(u: np.ndarray, settings: PortSettings) -> np.ndarray:
    """u_sat.m: clip each wrench component to its box (no mixer, no rotor model)."""
    lower, upper = wrench_limits(settings)
    return np.maximum(lower, np.minimum(np.asarray(u, dtype=float), upper))


def wrap_to_pi(angle: np.ndarray) -> np.ndarray:
    """MATLAB wrapToPi: values already in [-π, π] pass untouched; others map to [-π, π] (odd +kπ → +π)."""
    a = np.asarray(angle, dtype=float)
    outside = (a < -math.pi) | (a > math.pi)
    shifted = a + math.pi
    wrapped = np.mod(shifted, 2.0 * math.pi)
    wrapped = np.where((wrapped == 0.0) & (shifted > 0.0), 2.0 * math.pi, wrapped) - math.pi
    return np.where(outside, wrapped, a)


def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b over the last two axes (broadcast), summed term by term in index order with element-wise ops.

    Used for every product in the loop instead of BLAS: numpy may route a stacked product through BLAS or
    through its own loop depending on strides and batch size, which changes the rounding; element-wise
    arithmetic in a fixed order makes each run's numbers independent of batching, layout and the BLAS build.
    """
    out = a[..., :, 0:1] * b[..., 0:1, :]
    for index in range(1, a.shape[-1]):
        out = out + a[..., :, index:index + 1] * b[..., index:index + 1, :]
    return out


def _matvec(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """a @ v for matrices a (..., n, m) and vectors v (..., m), term by term as :func:`_matmul`."""
    out = a[..., :, 0] * v[..., 0:1]
    for index in range(1, a.shape[-1]):
        out = out + a[..., :, index] * v[..., index:index + 1]
    return out


# ---------------------------------------------------------------------------------------------------------
# plant model (f_x_u.m) and its Jacobians


@dataclass(frozen=True)
class _Model:
    """Numbers derived once from the settings for the hot loop."""

    mass: float
    inverse_mass: float
    gravity: float
    inertia: np.ndarray  # (3,)
    inverse_inertia: np.ndarray  # (3,)
    c_v: np.ndarray  # (3,)
    c_w: np.ndarray  # (3,)


def _model(settings: PortSettings) -> _Model:
    inertia = np.asarray(settings.inertia, dtype=float)
    return _Model(settings.mass, 1.0 / settings.mass, settings.gravity, inertia, 1.0 / inertia,
                  settings.translational_drag, settings.rotational_drag)


def _derivative(x: np.ndarray, u: np.ndarray, model: _Model) -> np.ndarray:
    """ẋ = f(x, u) for rows of x (n, 12) and u (n, 4) (f_x_u.m)."""
    vx, vy, vz = x[:, 3], x[:, 4], x[:, 5]
    phi, theta, psi = x[:, 6], x[:, 7], x[:, 8]
    p, q, r = x[:, 9], x[:, 10], x[:, 11]
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    speed = np.sqrt(vx * vx + vy * vy + vz * vz)
    out = np.empty_like(x)
    # ξ̇ = R v, R = Rz(ψ) Ry(θ) Rx(φ)
    out[:, 0] = ct * cp * vx + (sf * st * cp - cf * sp) * vy + (cf * st * cp + sf * sp) * vz
    out[:, 1] = ct * sp * vx + (sf * st * sp + cf * cp) * vy + (cf * st * sp - sf * cp) * vz
    out[:, 2] = -st * vx + sf * ct * vy + cf * ct * vz
    # v̇ = -g Rᵀe_z - ω × v + (T e_z - c_V ‖v‖ v) / m
    im = model.inverse_mass
    out[:, 3] = model.gravity * st - (q * vz - r * vy) + im * (-(model.c_v[0] * speed * vx))
    out[:, 4] = -model.gravity * sf * ct - (r * vx - p * vz) + im * (-(model.c_v[1] * speed * vy))
    out[:, 5] = -model.gravity * cf * ct - (p * vy - q * vx) + im * (u[:, 0] - model.c_v[2] * speed * vz)
    # Θ̇ = W(φ, θ) ω
    tt = st / ct
    out[:, 6] = p + sf * tt * q + cf * tt * r
    out[:, 7] = cf * q - sf * r
    out[:, 8] = (sf * q + cf * r) / ct
    # ω̇ = J⁻¹(-ω × Jω + τ - c_W ‖v‖ ω)
    jx, jy, jz = model.inertia
    hx, hy, hz = jx * p, jy * q, jz * r
    ij = model.inverse_inertia
    out[:, 9] = ij[0] * (-(q * hz - r * hy) + u[:, 1] - model.c_w[0] * speed * p)
    out[:, 10] = ij[1] * (-(r * hx - p * hz) + u[:, 2] - model.c_w[1] * speed * q)
    out[:, 11] = ij[2] * (-(p * hy - q * hx) + u[:, 3] - model.c_w[2] * speed * r)
    return out


def _rk4(x: np.ndarray, u: np.ndarray, dt: float, model: _Model) -> np.ndarray:
    """Classical RK4 with u held over the step (f_RK.m)."""
    k1 = _derivative(x, u, model)
    k2 = _derivative(x + 0.5 * dt * k1, u, model)
    k3 = _derivative(x + 0.5 * dt * k2, u, model)
    k4 = _derivative(x + dt * k3, u, model)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def plant_derivative(x: np.ndarray, u: np.ndarray, settings: PortSettings) -> np.ndarray:
    """f(x, u) of f_x_u.m for one state (12,) or rows (n, 12); u (4,) or (n, 4)."""
    xs = np.atleast_2d(np.asarray(x, dtype=float))
    us = np.broadcast_to(np.asarray(u, dtype=float), (xs.shape[0], INPUT_DIM))
    out = _derivative(xs, us, _model(settings))
    return out[0] if np.ndim(x) == 1 else out


def rk4_step(x: np.ndarray, u: np.ndarray, settings: PortSettings, dt: float | None = None) -> np.ndarray:
    """One f_RK.m step of the plant from x (12,) or (n, 12) under the held input u."""
    xs = np.atleast_2d(np.asarray(x, dtype=float))
    us = np.broadcast_to(np.asarray(u, dtype=float), (xs.shape[0], INPUT_DIM))
    out = _rk4(xs, us, settings.dt if dt is None else dt, _model(settings))
    return out[0] if np.ndim(x) == 1 else out


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]× for rows v (n, 3) → (n, 3, 3)."""
    s = np.zeros((*v.shape[:-1], 3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


def _elementary_rotations(angles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Rx(φ), Ry(θ), Rz(ψ)) for rows of ZYX angles (n, 3)."""
    n = angles.shape[0]
    c, s = np.cos(angles), np.sin(angles)
    rx, ry, rz = np.zeros((n, 3, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3, 3))
    rx[:, 0, 0] = 1.0
    rx[:, 1, 1], rx[:, 1, 2], rx[:, 2, 1], rx[:, 2, 2] = c[:, 0], -s[:, 0], s[:, 0], c[:, 0]
    ry[:, 1, 1] = 1.0
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 2, 0], ry[:, 2, 2] = c[:, 1], s[:, 1], -s[:, 1], c[:, 1]
    rz[:, 2, 2] = 1.0
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1] = c[:, 2], -s[:, 2], s[:, 2], c[:, 2]
    return rx, ry, rz


def _jacobian(x: np.ndarray, model: _Model) -> np.ndarray:
    """A = ∂f/∂x (n, 12, 12), derived here analytically (J_x_u.m / calc_JA_fast.m evaluate the same A).

    Blocks: ∂ξ̇/∂v = R; ∂ξ̇/∂Θ = (R (e_x × v), Rz Ry (e_y × Rx v), e_z × R v); ∂v̇/∂v = -[ω]× - diag(c_V)
    (‖v‖ I + v vᵀ/‖v‖)/m; ∂v̇/∂Θ = -g ∂(Rᵀe_z)/∂Θ; ∂v̇/∂ω = [v]×; ∂Θ̇/∂Θ = ∂(W ω)/∂(φ, θ); ∂Θ̇/∂ω = W;
    ∂ω̇/∂v = -J⁻¹ (c_W ∘ ω) vᵀ/‖v‖; ∂ω̇/∂ω = J⁻¹([Jω]× - [ω]× J - ‖v‖ diag(c_W)).
    At ‖v‖ = 0 the terms v vᵀ/‖v‖ and ω vᵀ/‖v‖ take their limit 0 (MATLAB's dump yields NaN there).
    """
    n = x.shape[0]
    v, angles, w = x[:, 3:6], x[:, 6:9], x[:, 9:12]
    phi, theta = angles[:, 0], angles[:, 1]
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    rx, ry, rz = _elementary_rotations(angles)
    rz_ry = _matmul(rz, ry)
    rot = _matmul(rz_ry, rx)
    speed = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1] + v[:, 2] * v[:, 2])  # as in _derivative
    safe = np.where(speed > 0.0, speed, 1.0)
    v_over_speed = np.where((speed > 0.0)[:, None], v / safe[:, None], 0.0)
    a = np.zeros((n, STATE_DIM, STATE_DIM))
    # kinematics of position
    a[:, 0:3, 3:6] = rot
    e_x_cross_v = np.stack([np.zeros(n), -v[:, 2], v[:, 1]], axis=1)
    rx_v = _matvec(rx, v)
    e_y_cross_rx_v = np.stack([rx_v[:, 2], np.zeros(n), -rx_v[:, 0]], axis=1)
    rot_v = _matvec(rot, v)
    a[:, 0:3, 6] = _matvec(rot, e_x_cross_v)
    a[:, 0:3, 7] = _matvec(rz_ry, e_y_cross_rx_v)
    a[:, 0:3, 8] = np.stack([-rot_v[:, 1], rot_v[:, 0], np.zeros(n)], axis=1)
    # translational dynamics
    drag = speed[:, None, None] * np.eye(3) + v[:, :, None] * v_over_speed[:, None, :]
    a[:, 3:6, 3:6] = -_skew(w) - model.inverse_mass * model.c_v[None, :, None] * drag
    g = model.gravity
    a[:, 3:6, 6] = -g * np.stack([np.zeros(n), cf * ct, -sf * ct], axis=1)
    a[:, 3:6, 7] = -g * np.stack([-ct, -sf * st, -cf * st], axis=1)
    a[:, 3:6, 9:12] = _skew(v)
    # Euler kinematics Θ̇ = W(φ, θ) ω
    q, r = w[:, 1], w[:, 2]
    tt, sec = st / ct, 1.0 / ct
    a[:, 6, 6] = cf * tt * q - sf * tt * r
    a[:, 7, 6] = -sf * q - cf * r
    a[:, 8, 6] = (cf * q - sf * r) * sec
    a[:, 6, 7] = (sf * q + cf * r) * sec * sec
    a[:, 8, 7] = (sf * q + cf * r) * st * sec * sec
    a[:, 6, 9:12] = np.stack([np.ones(n), sf * tt, cf * tt], axis=1)
    a[:, 7, 9:12] = np.stack([np.zeros(n), cf, -sf], axis=1)
    a[:, 8, 9:12] = np.stack([np.zeros(n), sf * sec, cf * sec], axis=1)
    # rotational dynamics
    ij = model.inverse_inertia[None, :, None]
    a[:, 9:12, 3:6] = -ij * (model.c_w[None, :] * w)[:, :, None] * v_over_speed[:, None, :]
    inertia = np.diag(model.inertia)
    gyro = _skew(w * model.inertia[None, :]) - _matmul(_skew(w), inertia)
    a[:, 9:12, 9:12] = ij * (gyro - speed[:, None, None] * np.diag(model.c_w)[None])
    return a


def dynamics_jacobian(x: np.ndarray, settings: PortSettings) -> np.ndarray:
    """A = ∂f/∂x at x (12,) → (12, 12), or rows (n, 12) → (n, 12, 12)."""
    out = _jacobian(np.atleast_2d(np.asarray(x, dtype=float)), _model(settings))
    return out[0] if np.ndim(x) == 1 else out


def input_jacobian(settings: PortSettings) -> np.ndarray:
    """B = ∂f/∂u (12, 4), constant (calc_JB_fast.m): 1/m on v̇_z, J⁻¹ on ω̇."""
    b = np.zeros((STATE_DIM, INPUT_DIM))
    b[5, 0] = 1.0 / settings.mass
    b[9:12, 1:4] = np.diag(1.0 / np.asarray(settings.inertia, dtype=float))
    return b


# ---------------------------------------------------------------------------------------------------------
# reference (f_Trajectory.m), LQR (S_Bryson.m, J_INDI.m, S_Init.m)


def _gradient(values: np.ndarray, spacing: float) -> np.ndarray:
    """MATLAB gradient(F, h) of a 1-D array: central differences inside, one-sided at both ends."""
    out = np.empty_like(values)
    out[1:-1] = (values[2:] - values[:-2]) / (2.0 * spacing)
    out[0] = (values[1] - values[0]) / spacing
    out[-1] = (values[-1] - values[-2]) / spacing
    return out


def reference_trajectory(settings: PortSettings) -> np.ndarray:
    """x_ref (N, 12) of f_Trajectory.m on t_k = k dt.

    Lemniscate ξ = (A_x sin w t, A_y sin 2w t, A_z sin w t), w = 2π/T; yaw tangent to the horizontal
    velocity (unwrapped, then wrapped on output); roll/pitch of the thrust direction for the inertial
    acceleration (drag ignored); Euler rates by numerical differentiation of the *unwrapped* angles, mapped
    to body rates; v^B = Rᵀ ξ̇. ``settings.reference == "hover"`` gives the all-zero reference instead.
    """
    n = settings.sample_count
    if n < 2:
        raise ValueError(f"PortSettings: cycles·period_s/dt gives {n} samples; need at least 2")
    if settings.reference == "hover":
        return np.zeros((n, STATE_DIM))
    t = np.arange(n) * settings.dt
    w = 2.0 * math.pi / settings.period_s
    freq = w * np.asarray(settings.frequency_multiplier, dtype=float)
    amp = np.asarray(settings.amplitude, dtype=float)
    phase = freq[:, None] * t[None, :]
    position = amp[:, None] * np.sin(phase)
    velocity = (amp * freq)[:, None] * np.cos(phase)
    acceleration = -(amp * freq**2)[:, None] * np.sin(phase)
    psi = np.unwrap(np.arctan2(velocity[1], velocity[0]))
    ax_b = np.cos(psi) * acceleration[0] + np.sin(psi) * acceleration[1]
    ay_b = -np.sin(psi) * acceleration[0] + np.cos(psi) * acceleration[1]
    az_b = acceleration[2]
    g = settings.gravity
    phi = np.arctan2(-ay_b, az_b + g)
    theta = np.arctan2(ax_b, np.sqrt(ay_b**2 + (az_b + g) ** 2))
    euler = np.stack([phi, theta, psi], axis=1)
    euler_rates = np.stack([_gradient(a, settings.dt) for a in (phi, theta, psi)], axis=1)
    rx, ry, rz = _elementary_rotations(euler)
    rot = _matmul(_matmul(rz, ry), rx)
    body_velocity = _matvec(np.swapaxes(rot, 1, 2), velocity.T)
    cf, sf, ct, st = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    body_rates = np.stack([
        euler_rates[:, 0] - st * euler_rates[:, 2],
        cf * euler_rates[:, 1] + sf * ct * euler_rates[:, 2],
        -sf * euler_rates[:, 1] + cf * ct * euler_rates[:, 2],
    ], axis=1)
    return np.concatenate([position.T, body_velocity, wrap_to_pi(euler), body_rates], axis=1)


def virtual_model(settings: PortSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(A_v, B_v, Q, R): the 12-state double integrator of J_INDI.m and the Bryson weights of S_Bryson.m."""
    a = np.zeros((STATE_DIM, STATE_DIM))
    a[0:3, 3:6] = np.eye(3)
    a[6:9, 9:12] = np.eye(3)
    b = np.zeros((STATE_DIM, VIRTUAL_DIM))
    b[3:6, 0:3] = np.eye(3)
    b[9:12, 3:6] = np.eye(3)
    tolerances = np.repeat([settings.position_tolerance, settings.velocity_tolerance,
                            settings.angle_tolerance, settings.rate_tolerance], 3)
    budgets = np.array([settings.linear_acceleration_budget] * 3 + list(settings.angular_acceleration_budget))
    return a, b, np.diag(tolerances**-2.0), np.diag(budgets**-2.0)


def solve_care(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Stabilizing X of Aᵀ X + X A - X B R⁻¹ Bᵀ X + Q = 0, by the matrix sign function of the Hamiltonian.

    sign(H) by the scaled Newton iteration Z ← (Z/c + c Z⁻¹)/2, c = |det Z|^(1/2n); X solves
    [Z12; Z22 + I] X = -[Z11 + I; Z21] (least squares). Numpy only.
    """
    n = a.shape[0]
    g = b @ np.linalg.solve(r, b.T)
    z = np.block([[a, -g], [-q, -a.T]])
    for _ in range(100):
        _, logdet = np.linalg.slogdet(z)
        c = math.exp(logdet / (2 * n))
        z_next = 0.5 * (z / c + c * np.linalg.inv(z))
        change = np.linalg.norm(z_next - z, 1)
        z = z_next
        if change <= 1e-14 * np.linalg.norm(z, 1):
            break
    eye = np.eye(n)
    lhs = np.vstack([z[:n, n:], z[n:, n:] + eye])
    rhs = -np.vstack([z[:n, :n] + eye, z[n:, :n]])
    x = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return 0.5 * (x + x.T)


def lqr_gain(settings: PortSettings) -> tuple[np.ndarray, np.ndarray]:
    """(K (6, 12), X (12, 12)) of MATLAB's continuous lqr(F_v, G_v, Q, R): K = R⁻¹ Bᵀ X."""
    a, b, q, r = virtual_model(settings)
    x = solve_care(a, b, q, r)
    return np.linalg.solve(r, b.T @ x), x


# ---------------------------------------------------------------------------------------------------------
# noise, results


@dataclass(frozen=True)
class PortNoise:
    """Explicit noise sequences, so that another implementation can be fed the same draws.

    ``process`` (N, 12): added to the true state right after its RK4 step (S_Solve.m line 23), in the
    code's own coordinates (ξ, v^B, Euler angles, ω^B), per step; row k belongs to step k, row 0 unused.
    ``measurement`` (N, 12): added to the full true state to form the measurement of step k (line 32); row 0
    is used only with ``PortSettings.update_at_start``.
    ``initial_state_error`` (12,): added to the true start x_ref(0) (zeros: the code starts exactly on the
    reference, and the estimate starts there too).
    """

    process: np.ndarray
    measurement: np.ndarray
    initial_state_error: np.ndarray

    def check(self, sample_count: int) -> None:
        """Raise ValueError naming the field whose shape does not fit a run of ``sample_count`` samples."""
        for name, shape in (("process", (sample_count, STATE_DIM)), ("measurement", (sample_count, STATE_DIM)),
                            ("initial_state_error", (STATE_DIM,))):
            actual = np.shape(getattr(self, name))
            if actual != shape:
                raise ValueError(f"PortNoise.{name} has shape {actual}; the settings need {shape}")


def noise_variances(settings: PortSettings) -> tuple[np.ndarray, np.ndarray]:
    """(diag W, diag V) of S_Cov.m as 12-vectors (per-step variances)."""
    return (np.repeat(np.asarray(settings.process_noise_variance, dtype=float), 3),
            np.repeat(np.asarray(settings.measurement_noise_variance, dtype=float), 3))


def draw_noise(settings: PortSettings, seed: int) -> PortNoise:
    """The code's draws w = randn(12)∘√diag(W), v = randn(12)∘√diag(V) for every step, from PCG64(seed).

    Per step the process draw comes before the measurement draw, as in S_Solve.m (w_k() on line 23, v_k()
    on line 32); the standard normals are numpy's, not MATLAB's.
    """
    n = settings.sample_count
    w_var, v_var = noise_variances(settings)
    normals = np.random.Generator(np.random.PCG64(seed)).standard_normal((n - 1, 2, STATE_DIM))
    process = np.zeros((n, STATE_DIM))
    measurement = np.zeros((n, STATE_DIM))
    process[1:] = normals[:, 0, :] * np.sqrt(w_var)
    measurement[1:] = normals[:, 1, :] * np.sqrt(v_var)
    return PortNoise(process, measurement, np.zeros(STATE_DIM))


def zero_noise(settings: PortSettings) -> PortNoise:
    """All-zero noise of the right shapes (deterministic runs)."""
    n = settings.sample_count
    return PortNoise(np.zeros((n, STATE_DIM)), np.zeros((n, STATE_DIM)), np.zeros(STATE_DIM))


@dataclass
class PortResult:
    """Per-sample histories of one run (sample k ↔ t_k = k dt).

    ``x_hat`` is the posterior estimate, ``covariance_diagonal`` the posterior P diagonal (sample 0: P0);
    ``u_cmd`` is the saturated command u_cmd_k, ``u_unsaturated`` the INDI output before u_sat,
    ``u_applied`` the lagged actuator output u_out_k that drives step k (sample 0: the initial command);
    ``saturated_channels`` flags the clipped components; ``yaw_innovation`` the unwrapped yaw residual of
    the update; ``twist_covariance`` the (v^B, ω^B) block of P after the update, when recorded.
    """

    settings: PortSettings
    time: np.ndarray
    x_true: np.ndarray
    x_hat: np.ndarray
    x_ref: np.ndarray
    u_cmd: np.ndarray
    u_unsaturated: np.ndarray
    u_applied: np.ndarray
    saturated_channels: np.ndarray
    covariance_diagonal: np.ndarray
    yaw_innovation: np.ndarray
    twist_covariance: np.ndarray | None
    first_nonfinite_step: int | None

    @property
    def saturated(self) -> np.ndarray:
        """(N,) bool: some wrench component was clipped by u_sat.m at this step."""
        return np.any(self.saturated_channels, axis=1)


def _same_except_mode(settings_list: Sequence[PortSettings]) -> PortSettings:
    """The shared settings of a batch (ea=False); ValueError naming the fields if runs differ elsewhere."""
    base = replace(settings_list[0], ea=False)
    for i, s in enumerate(settings_list):
        if replace(s, ea=False) != base:
            differing = [f.name for f in fields(PortSettings)
                         if f.name != "ea" and getattr(s, f.name) != getattr(base, f.name)]
            raise ValueError(
                f"run_port_batch: settings[{i}] differs from settings[0] in {differing}; only 'ea' may differ")
    return base


def run_port(settings: PortSettings, noise: PortNoise, record_twist_covariance: bool = False,
             reference: np.ndarray | None = None) -> PortResult:
    """One run of S_Init.m + S_Solve.m with the given noise (and reference, see :func:`run_port_batch`)."""
    return run_port_batch([settings], [noise], record_twist_covariance, reference)[0]


def check_reference(reference: np.ndarray, sample_count: int) -> np.ndarray:
    """A reference given as arrays: (N, 12) finite floats in the code's coordinates; ValueError otherwise."""
    ref = np.array(reference, dtype=float)
    if ref.shape != (sample_count, STATE_DIM):
        raise ValueError(f"reference has shape {ref.shape}; the settings need ({sample_count}, {STATE_DIM})")
    if not np.all(np.isfinite(ref)):
        row = int(np.argwhere(~np.isfinite(ref))[0, 0])
        raise ValueError(f"reference row {row} is not finite: {ref[row].tolist()}")
    return ref


def run_port_batch(
    settings_list: Sequence[PortSettings], noise_list: Sequence[PortNoise], record_twist_covariance: bool = False,
    reference: np.ndarray | None = None,
) -> list[PortResult]:
    """Several runs advanced together (same settings except ``ea``; each its own noise).

    ``reference`` (N, 12), optional: x_ref given as arrays in the code's coordinates (ξ, v^B, Θ, ω^B) in
    place of f_Trajectory.m, shared by the batch; it also sets the start x_k(:,1) = x_e(:,1) = x_ref(:,1).
    Every product is computed term by term with element-wise operations (:func:`_matmul`) and the Kalman
    gain by a stacked LAPACK solve (one slice per run), so a run's numbers do not depend on the batch.
    """
    if len(settings_list) == 0 or len(settings_list) != len(noise_list):
        raise ValueError(f"run_port_batch: got {len(settings_list)} settings and {len(noise_list)} noises; "
                         "need the same non-zero number")
    base = _same_except_mode(settings_list)
    n = base.sample_count
    for noise in noise_list:
        noise.check(n)
    runs = len(settings_list)
    ea = np.array([s.ea for s in settings_list], dtype=bool)
    model = _model(base)
    dt = base.dt
    ref = reference_trajectory(base) if reference is None else check_reference(reference, n)
    gain, _ = lqr_gain(base)
    neg_gain = -gain  # ν = (-K) ε
    pinv = np.linalg.pinv(input_jacobian(base)[ACCEL_ROWS, :])  # (4, 6)
    lower, upper = wrench_limits(base)
    alpha = base.lag_factor
    w_var, v_var = noise_variances(base)
    w_mat, v_mat = np.diag(w_var), np.diag(v_var)
    eye12, eye6 = np.eye(STATE_DIM), np.eye(VIRTUAL_DIM)
    process = np.stack([np.asarray(nz.process, dtype=float) for nz in noise_list])
    measurement = np.stack([np.asarray(nz.measurement, dtype=float) for nz in noise_list])

    x_true = np.zeros((runs, n, STATE_DIM))
    x_hat = np.zeros((runs, n, STATE_DIM))
    u_cmd = np.zeros((runs, n, INPUT_DIM))
    u_unsat = np.zeros((runs, n, INPUT_DIM))
    u_out = np.zeros((runs, n, INPUT_DIM))
    sat = np.zeros((runs, n, INPUT_DIM), dtype=bool)
    p_diag = np.zeros((runs, n, STATE_DIM))
    yaw_innov = np.zeros((runs, n))
    twist = np.zeros((runs, n, VIRTUAL_DIM, VIRTUAL_DIM)) if record_twist_covariance else None
    first_bad: list[int | None] = [None] * runs

    x_true[:, 0] = ref[0] + np.stack([np.asarray(nz.initial_state_error, dtype=float) for nz in noise_list])
    x_hat[:, 0] = ref[0]
    if base.initial_command == "hover":
        u_out[:, 0, 0] = base.mass * base.gravity
        u_cmd[:, 0, 0] = base.mass * base.gravity
    p = np.broadcast_to(base.initial_covariance_scale * eye12, (runs, STATE_DIM, STATE_DIM)).copy()
    p_diag[:, 0] = np.diagonal(p, axis1=1, axis2=2)
    if twist is not None:
        twist[:, 0] = p[:, ACCEL_ROWS][:, :, ACCEL_ROWS]
    identity_corr = base.ea_correlation == "identity"
    wrap_innovation = base.yaw_innovation == "wrapped"

    def kalman_update(x_pred: np.ndarray, p_pred: np.ndarray, y_meas: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """KF_update.m as assumed (C = I): K = P (P + V)⁻¹, x̂ + K (y - x̂), (I - K) P; also the yaw residual."""
        innov = y_meas - x_pred  # the code: not wrapped
        raw_yaw = innov[:, YAW].copy()
        if wrap_innovation:
            innov[:, YAW] = np.arctan2(np.sin(raw_yaw), np.cos(raw_yaw))
        s_mat = p_pred + v_mat
        gain_kf = np.swapaxes(np.linalg.solve(np.swapaxes(s_mat, 1, 2), np.swapaxes(p_pred, 1, 2)), 1, 2)
        return x_pred + _matvec(gain_kf, innov), _matmul(eye12 - gain_kf, p_pred), raw_yaw

    if base.update_at_start:  # a stack that also samples at t = 0 (port-only option)
        x_hat[:, 0], p, yaw_innov[:, 0] = kalman_update(x_hat[:, 0], p, x_true[:, 0] + measurement[:, 0])
        x_hat[:, 0, YAW] = wrap_to_pi(x_hat[:, 0, YAW])
        p_diag[:, 0] = np.diagonal(p, axis1=1, axis2=2)
        if twist is not None:
            twist[:, 0] = p[:, ACCEL_ROWS][:, :, ACCEL_ROWS]

    for k in range(1, n):
        xe_prev, xt_prev, u_prev = x_hat[:, k - 1], x_true[:, k - 1], u_out[:, k - 1]
        # error module: ε̂ = x̂ - x_ref, yaw difference wrapped (S_Solve.m 11-12)
        err = xe_prev - ref[k - 1]
        yaw_diff = xe_prev[:, YAW] - ref[k - 1, YAW]
        err[:, YAW] = np.arctan2(np.sin(yaw_diff), np.cos(yaw_diff))
        # Jacobian at the previous posterior (S_Solve.m 15), used for P below
        jac = _jacobian(xe_prev, model)
        # control module (u_INDI.m)
        nu = _matvec(neg_gain, err)
        xdot = _derivative(xe_prev, u_prev, model)[:, ACCEL_ROWS]
        increment = nu - xdot
        if ea.any():
            p_acc = p[:, ACCEL_ROWS][:, :, ACCEL_ROWS]
            if identity_corr:
                corr = np.broadcast_to(eye6, p_acc.shape)
            else:
                inv_std = 1.0 / np.sqrt(np.diagonal(p_acc, axis1=1, axis2=2))
                corr = inv_std[:, :, None] * p_acc * inv_std[:, None, :]
            d_eta = _matvec(eye6 - corr, xdot)
            increment = np.where(ea[:, None], increment + d_eta, increment)
        d_u = _matvec(pinv, increment)
        u_ind = u_prev + d_u
        u_c = np.maximum(lower, np.minimum(u_ind, upper))  # u_sat.m
        u_new = u_prev + alpha * (u_c - u_prev)  # S_Solve.m 20
        # truth and estimate propagate with the same applied input (lines 23, 26), in one RK4 call
        stacked = _rk4(np.concatenate([xt_prev, xe_prev]), np.concatenate([u_new, u_new]), dt, model)
        xt_new = stacked[:runs] + process[:, k]
        xe_new = stacked[runs:]
        p = _matmul(_matmul(jac, p), np.swapaxes(jac, 1, 2)) + w_mat  # line 27: continuous A used as the transition
        innovation_yaw = np.full(runs, np.nan)
        if (k + 1) % base.update_every_steps == 0:  # MATLAB k = k + 1
            xe_new, p, innovation_yaw = kalman_update(xe_new, p, xt_new + measurement[:, k])  # C = I
        xt_new[:, YAW] = wrap_to_pi(xt_new[:, YAW])
        xe_new[:, YAW] = wrap_to_pi(xe_new[:, YAW])
        x_true[:, k], x_hat[:, k] = xt_new, xe_new
        u_unsat[:, k], u_cmd[:, k], u_out[:, k] = u_ind, u_c, u_new
        sat[:, k] = u_c != u_ind
        p_diag[:, k] = np.diagonal(p, axis1=1, axis2=2)
        yaw_innov[:, k] = innovation_yaw
        if twist is not None:
            twist[:, k] = p[:, ACCEL_ROWS][:, :, ACCEL_ROWS]
        for i in range(runs):
            if first_bad[i] is None and not (np.all(np.isfinite(xt_new[i])) and np.all(np.isfinite(xe_new[i]))):
                first_bad[i] = k
        if all(b is not None for b in first_bad):
            break

    time = np.arange(n) * dt
    return [
        PortResult(settings_list[i], time, x_true[i], x_hat[i], ref, u_cmd[i], u_unsat[i], u_out[i], sat[i],
                   p_diag[i], yaw_innov[i], None if twist is None else twist[i], first_bad[i])
        for i in range(runs)
    ]


# ---------------------------------------------------------------------------------------------------------
# metrics (main.m section 6, plus the paper's RMSE)


def _rms_norm(diff: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(diff * diff, axis=1))))


def _rms_angle_deg(diff: np.ndarray) -> float:
    wrapped = np.arctan2(np.sin(diff), np.cos(diff))
    return float(np.degrees(np.sqrt(np.mean(wrapped * wrapped))))


def summary(result: PortResult, skip_s: float = 0.0) -> dict[str, float]:
    """The code's error signals as RMSEs over the samples with t ≥ skip_s.

    Estimation x - x̂ (main.m err_est), tracking true x - x_ref and perceived x̂ - x_ref (main.m err_trk,
    the code's own tracking error), yaw differences wrapped to (-π, π]; saturation fraction over the steps
    (samples 1 … N-1); yaw-innovation wraps = steps whose unwrapped yaw residual exceeded π.
    """
    keep = result.time >= skip_s - 1e-12
    steps = keep.copy()
    steps[0] = False
    xt, xh, xr = result.x_true[keep], result.x_hat[keep], result.x_ref[keep]
    trk = np.linalg.norm(xt[:, 0:3] - xr[:, 0:3], axis=1)
    return {
        "samples": int(keep.sum()),
        "est_pos_rmse_m": _rms_norm(xt[:, 0:3] - xh[:, 0:3]),
        "est_yaw_rmse_deg": _rms_angle_deg(xt[:, YAW] - xh[:, YAW]),
        "trk_pos_rmse_m": _rms_norm(xt[:, 0:3] - xr[:, 0:3]),
        "perceived_trk_pos_rmse_m": _rms_norm(xh[:, 0:3] - xr[:, 0:3]),
        "trk_yaw_rmse_deg": _rms_angle_deg(xt[:, YAW] - xr[:, YAW]),
        "perceived_trk_yaw_rmse_deg": _rms_angle_deg(xh[:, YAW] - xr[:, YAW]),
        "final_trk_pos_m": float(trk[-1]),
        "max_trk_pos_m": float(trk.max()),
        "saturation_fraction": float(np.mean(result.saturated[steps])),
        "saturation_fraction_thrust": float(np.mean(result.saturated_channels[steps, 0])),
        "saturation_fraction_roll_pitch": float(np.mean(np.any(result.saturated_channels[steps, 1:3], axis=1))),
        "saturation_fraction_yaw": float(np.mean(result.saturated_channels[steps, 3])),
        "yaw_innovation_wraps": int(np.sum(np.abs(np.nan_to_num(result.yaw_innovation[steps])) > math.pi)),
        "nonfinite": float(result.first_nonfinite_step is not None),
    }
