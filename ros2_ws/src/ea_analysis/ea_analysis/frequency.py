"""Frozen-time frequency-domain analysis of the closed loop at coordinated-turn trims (ROS-free).

Paper: "Frozen-Time Snapshot" (eq:OL_TF, eq:F_CL, eq:sensitivity) and Table t:err_2.

Pipeline per forward speed V (= |ξ̇|, the paper's v_x) and turn rate Ω:

1. :func:`plant_trim`: level coordinated turn of the *plant* model (drag and gyroscopic terms
   included): heading ψ = 0 along the velocity, unknowns (φ, θ, u) solve v̇^B = 0, ω̇^B = 0 of
   ``ea_model.dynamics.acceleration_rows``; ω^B = Rᵀ(0, 0, Ω), v^B = Rᵀ(V, 0, 0).
2. The reference handed to the controller is that trim trajectory (:func:`turn_reference`).
   The closed loop's own steady turn (:func:`closed_loop_equilibrium`) is the fixed point of the
   nonlinear one-step map in *turn coordinates* (position error rotated by Rz(Ωt)ᵀ, so the map is
   time invariant). The map runs the shipped controller (``ea_controller.indi.Controller``: ν,
   (EA-)INDI, rotor saturation) and the plant's RK4 ``ea_model.integrator.propagate``. For LQR the
   fixed point is the plant trim; for the flatness law it is offset (its desired attitude ignores
   drag, so position feedback carries the drag: a steady lag).
3. :func:`linearize_closed_loop`: discrete model at the controller's sample period
   (``settings.dt`` × ``controller.period_steps``), composed of
   - the plant error dynamics (analytic F, G + turn-frame term) with the actuator lag state,
     discretized exactly (zero-order hold on the command, exponential lag, matrix exponential);
   - INDI u_k = u_{k-1} + ĝ†(ν − S ẋ̂) with S = I (baseline) or S = Σ̄ (EA), ẋ̂ linearized with the
     acceleration rows of F, G;
   - ν: LQR −K ε̂ (analytic Euler-angle Jacobian) or flatness (central differences of
     ``virtual_input_flatness``).
   Perfect state feedback x̂ = x is assumed (frozen time): EA enters only through Σ̄.
4. :func:`steady_state_twist_covariance`: Σ from the discrete algebraic Riccati equation of the
   linearized EKF at the same operating point (posterior covariance, i.e. after the fusion that
   precedes the control step), slow sensors replaced by an equivalent per-step measurement.
5. Loop-at-a-time margins at the plant input and the complementary sensitivity at the plant
   input, with python-control.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import control
import numpy as np
import scipy.linalg
import scipy.optimize
from ea_controller.awareness import correlation_matrix
from ea_controller.config import ControllerConfig, Mode, VirtualInputLaw
from ea_controller.indi import Controller, constant_input_pinv
from ea_controller.virtual_input import lqr_gain, virtual_input_flatness, virtual_input_lqr
from ea_estimator.ekf import group_variances
from ea_estimator.ekf_kernels import accel_measurement_into
from ea_flight.flight_config import FlightConfig
from ea_model.dynamics import acceleration_rows, state_derivative
from ea_model.integrator import propagate
from ea_model.jacobians import acceleration_input_jacobian, error_state_jacobians
from ea_model.mixer import is_saturated
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState
from ea_model.rotations import (
    euler_zyx_from_rotmat,
    quat_conjugate,
    quat_exp,
    quat_from_euler_zyx,
    quat_log,
    quat_multiply,
    quat_normalize,
    quat_to_rotmat,
    skew,
)
from ea_model.sensor_suite import SensorsConfig
from ea_model.state import ACCEL_ROWS, ERROR_DIM, INPUT_DIM, POS, QUAT, RATE, VEL, make_state

__all__ = [
    "CHANNELS",
    "CHANNEL_LABELS",
    "DEFAULT_TURN_RATE",
    "MARGIN_OMEGA_MIN",
    "PAPER_VELOCITIES",
    "Z_DIM",
    "ChannelMetrics",
    "LinearClosedLoop",
    "PointResult",
    "Turn",
    "analyze_point",
    "bandwidth",
    "channel_metrics",
    "closed_loop_equilibrium",
    "closed_loop_step",
    "control_period",
    "correlation_matrix",
    "default_omega",
    "discrete_plant",
    "euler_rate_matrix",
    "finite_difference_step_jacobian",
    "from_turn_coords",
    "input_pinv",
    "linearize_closed_loop",
    "margins",
    "mimo_bode",
    "plant_error_jacobians",
    "plant_trim",
    "sensor_models",
    "steady_state_twist_covariance",
    "to_turn_coords",
    "trim_residual",
    "turn_reference",
    "virtual_input",
    "virtual_input_jacobian",
]

Z_DIM = ERROR_DIM + INPUT_DIM  # closed-loop state: error δ (12) and actuator-lag deviation (4)
CHANNELS = ("heave", "roll", "pitch", "yaw")
CHANNEL_LABELS = {"heave": "T→z", "roll": "τx→φ", "pitch": "τy→θ", "yaw": "τz→ψ"}
PAPER_VELOCITIES = (2.0, 6.67, 11.3, 16.0)
DEFAULT_TURN_RATE = 0.3

VectorMap = Callable[[np.ndarray], np.ndarray]


def _rz(angle: float) -> np.ndarray:
    """Rotation by ``angle`` about world z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _qz(angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` about world z."""
    return np.array([math.cos(0.5 * angle), 0.0, 0.0, math.sin(0.5 * angle)])


def control_period(dt: float, controller: ControllerConfig) -> float:
    """The controller's sample period [s]: physics step × controller.period_steps (the command is held over it)."""
    return dt * controller.period_steps


# ------------------------------------------------------------------------------------------
# 1. trim


@dataclass(frozen=True)
class Turn:
    """A steady level turn: state at t = 0, constant wrench, turn centre and rate (world z)."""

    x0: np.ndarray  # 13-state at t = 0
    u: np.ndarray  # constant delivered wrench
    center: np.ndarray  # turn centre (world)
    turn_rate: float  # Ω [rad/s]
    speed: float  # V = |ξ̇| of the reference trim [m/s]

    def state(self, t: float) -> np.ndarray:
        """x(t): position and attitude rotated by Rz(Ωt) about the centre; v^B, ω^B constant."""
        angle = self.turn_rate * t
        x = self.x0.copy()
        x[POS] = self.center + _rz(angle) @ (self.x0[POS] - self.center)
        x[QUAT] = quat_normalize(quat_multiply(_qz(angle), self.x0[QUAT]))
        return x


def _turn_state(phi: float, theta: float, speed: float, turn_rate: float) -> np.ndarray:
    """The 13-state at the origin with attitude (φ, θ, ψ = 0), world velocity (V, 0, 0), world rate (0, 0, Ω)."""
    q = quat_from_euler_zyx(np.array([phi, theta, 0.0]))
    rotation = quat_to_rotmat(q)
    return make_state(np.zeros(3), rotation.T @ np.array([speed, 0.0, 0.0]), q,
                      rotation.T @ np.array([0.0, 0.0, turn_rate]))


def _trim_residual(unknowns: np.ndarray, speed: float, turn_rate: float, params: VehicleParams) -> np.ndarray:
    """(v̇^B, ω̇^B) of the model at the turn state of (φ, θ) = unknowns[0:2] under the wrench unknowns[2:6]."""
    x = _turn_state(float(unknowns[0]), float(unknowns[1]), speed, turn_rate)
    return acceleration_rows(x, unknowns[2:6], params)


def plant_trim(speed: float, turn_rate: float, params: VehicleParams) -> Turn:
    """Level coordinated turn at speed V, rate Ω (left turn for Ω > 0), heading along ξ̇ at t = 0."""
    g = params.gravity
    guess = np.array([math.atan2(speed * turn_rate, g), 0.0, params.mass * math.hypot(g, speed * turn_rate),
                      0.0, 0.0, 0.0])
    sol = scipy.optimize.least_squares(
        _trim_residual, guess, args=(speed, turn_rate, params), xtol=1e-15, ftol=1e-15, gtol=1e-15
    )
    unknowns = sol.x
    for _ in range(5):  # Newton polish to machine precision
        res = _trim_residual(unknowns, speed, turn_rate, params)
        jac = np.empty((6, 6))
        for i in range(6):
            e = np.zeros(6)
            e[i] = 1e-7
            jac[:, i] = (_trim_residual(unknowns + e, speed, turn_rate, params)
                         - _trim_residual(unknowns - e, speed, turn_rate, params)) / 2e-7
        unknowns = unknowns - np.linalg.solve(jac, res)
    x0 = _turn_state(float(unknowns[0]), float(unknowns[1]), speed, turn_rate)
    center = np.array([0.0, speed / turn_rate, 0.0]) if turn_rate != 0.0 else np.array([0.0, np.inf, 0.0])
    return Turn(x0=x0, u=unknowns[2:6].copy(), center=center, turn_rate=turn_rate, speed=speed)


def trim_residual(turn: Turn, params: VehicleParams) -> float:
    """max |(v̇^B, ω̇^B)| of the nonlinear model, and the quaternion-rate mismatch with the turn."""
    derivative = state_derivative(turn.x0, turn.u, params)
    q_rate_turn = 0.5 * quat_multiply(np.array([0.0, 0.0, 0.0, turn.turn_rate]), turn.x0[QUAT])
    return float(max(np.max(np.abs(acceleration_rows(turn.x0, turn.u, params))),
                     np.max(np.abs(derivative[QUAT] - q_rate_turn))))


def turn_reference(turn: Turn, t: float, params: VehicleParams) -> ReferenceState:
    """The trim trajectory as a ReferenceState (what a perfect reference generator would hand over)."""
    x = turn.state(t)
    rotation = quat_to_rotmat(x[QUAT])
    omega_z = np.array([0.0, 0.0, turn.turn_rate])
    velocity = rotation @ x[VEL]
    acceleration = np.cross(omega_z, velocity)
    jerk = np.cross(omega_z, acceleration)
    euler = euler_zyx_from_rotmat(rotation)
    return ReferenceState(
        time=t, position=x[POS], velocity=velocity, acceleration=acceleration, jerk=jerk,
        snap=np.cross(omega_z, jerk), yaw=float(euler[2]), yaw_rate=turn.turn_rate, yaw_acceleration=0.0,
        rotation=rotation, euler=euler, body_velocity=x[VEL].copy(), body_rates=x[RATE].copy(),
        body_angular_acceleration=np.zeros(3),
        thrust=float(params.mass * np.linalg.norm(acceleration - params.gravity_world)),
    )


# ------------------------------------------------------------------------------------------
# 2. nonlinear closed-loop one-step map in turn coordinates


def to_turn_coords(x: np.ndarray, u_act: np.ndarray, op: Turn, t: float) -> np.ndarray:
    """z = (Rz(Ωt)ᵀ(ξ − ξ_op(t)), v − v_op, log(q_op(t)* q), ω − ω_op, u_act − u_op)."""
    x_op = op.state(t)
    z = np.empty(Z_DIM)
    z[0:3] = _rz(op.turn_rate * t).T @ (x[POS] - x_op[POS])
    z[3:6] = x[VEL] - x_op[VEL]
    z[6:9] = quat_log(quat_multiply(quat_conjugate(x_op[QUAT]), x[QUAT]))
    z[9:12] = x[RATE] - x_op[RATE]
    z[12:16] = u_act - op.u
    return z


def from_turn_coords(z: np.ndarray, op: Turn) -> tuple[np.ndarray, np.ndarray]:
    """(x, u_act) at t = 0 for turn coordinates z (the inverse of :func:`to_turn_coords` at t = 0)."""
    x = op.x0.copy()
    x[POS] += z[0:3]
    x[VEL] += z[3:6]
    x[QUAT] = quat_normalize(quat_multiply(op.x0[QUAT], quat_exp(z[6:9])))
    x[RATE] += z[9:12]
    return x, op.u + z[12:16]


def virtual_input(x: np.ndarray, ref: ReferenceState, controller: ControllerConfig,
                  params: VehicleParams) -> np.ndarray:
    """ν of the configured law (the controller's own functions)."""
    if controller.virtual_input == VirtualInputLaw.LQR:
        return virtual_input_lqr(lqr_gain(controller.lqr), x, ref)
    return virtual_input_flatness(x, ref, controller.flatness, params)


def closed_loop_step(z: np.ndarray, op: Turn, ref_turn: Turn, controller: ControllerConfig,
                     sigma: np.ndarray | None, params: VehicleParams, dt: float) -> np.ndarray:
    """Nonlinear one-step map z_k -> z_{k+1} over one control period (``controller.period_steps`` steps of dt).

    The shipped controller (``ea_controller.indi.Controller.step_from_state``: ν, (EA-)INDI, rotor
    saturation) computes the command from x̂ = x (perfect state feedback) with its actuator model
    equal to the plant's lag state (both are the same deterministic map of the same commands); the
    plant integrates it with RK4 and the lag (``ea_model.integrator.propagate``). ``sigma`` is the
    6x6 twist covariance Σ (EA mode) or None (baseline).
    """
    x, u_act = from_turn_coords(z, op)
    ref = turn_reference(ref_turn, 0.0, params)
    loop = Controller(dt, params, controller, u_act0=u_act)
    loop.mode = Mode.BASELINE if sigma is None else Mode.EA
    u_cmd = loop.step_from_state(x, sigma, ref).copy()
    for _ in range(controller.period_steps):
        x, u_act = propagate(x, u_act, u_cmd, dt, params)
    return to_turn_coords(x, u_act, op, control_period(dt, controller))


def _central_jacobian(fun: VectorMap, z0: np.ndarray, h: float) -> np.ndarray:
    """Central finite differences of ``fun`` at ``z0`` with step ``h`` (one column per entry of z0)."""
    f0 = fun(z0)
    jac = np.empty((f0.size, z0.size))
    for i in range(z0.size):
        e = np.zeros(z0.size)
        e[i] = h
        jac[:, i] = (fun(z0 + e) - fun(z0 - e)) / (2.0 * h)
    return jac


def closed_loop_equilibrium(ref_turn: Turn, controller: ControllerConfig, params: VehicleParams,
                            dt: float) -> tuple[Turn, float]:
    """The closed loop's steady turn (fixed point of the baseline step map) and its map residual."""
    period = control_period(dt, controller)

    def residual(z: np.ndarray) -> np.ndarray:
        return (closed_loop_step(z, ref_turn, ref_turn, controller, None, params, dt) - z) / period

    with warnings.catch_warnings():  # fsolve may stop at its tolerance floor; Newton polishes below
        warnings.simplefilter("ignore", RuntimeWarning)
        z_star = scipy.optimize.fsolve(residual, np.zeros(Z_DIM), xtol=1e-14)
    for _ in range(3):  # Newton polish
        res = residual(z_star)
        jac = _central_jacobian(residual, z_star, 1e-7)
        z_star = z_star - np.linalg.solve(jac, res)
    x_star, u_star = from_turn_coords(z_star, ref_turn)
    op = Turn(x0=x_star, u=u_star, center=ref_turn.center, turn_rate=ref_turn.turn_rate, speed=ref_turn.speed)
    res = closed_loop_step(np.zeros(Z_DIM), op, ref_turn, controller, None, params, dt)
    return op, float(np.max(np.abs(res)))


def finite_difference_step_jacobian(op: Turn, ref_turn: Turn, controller: ControllerConfig,
                                    sigma: np.ndarray | None, params: VehicleParams, dt: float,
                                    h: float = 1e-6) -> np.ndarray:
    """Central finite differences of :func:`closed_loop_step` at z = 0 (an independent check of the linear model)."""
    return _central_jacobian(
        lambda z: closed_loop_step(z, op, ref_turn, controller, sigma, params, dt), np.zeros(Z_DIM), h
    )


# ------------------------------------------------------------------------------------------
# 3. compositional linearization


def euler_rate_matrix(phi: float, theta: float) -> np.ndarray:
    """W with Θ̇ = W ω^B (ZYX); also dΘ/dδθ for the right (body-frame) attitude error."""
    sf, cf, tt, ct = math.sin(phi), math.cos(phi), math.tan(theta), math.cos(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def virtual_input_jacobian(op: Turn, ref_turn: Turn, controller: ControllerConfig, params: VehicleParams,
                           h: float = 1e-6) -> np.ndarray:
    """N = dν/dδ (6x12) at the operating state, δ in error coordinates (t = 0: world = turn frame).

    LQR: −K diag(I, I, W(φ, θ), I) (analytic). Flatness: central differences of the law.
    """
    x0 = op.x0
    if controller.virtual_input == VirtualInputLaw.LQR:
        euler = euler_zyx_from_rotmat(quat_to_rotmat(x0[QUAT]))
        jac = np.eye(ERROR_DIM)
        jac[6:9, 6:9] = euler_rate_matrix(float(euler[0]), float(euler[1]))
        return -np.asarray(lqr_gain(controller.lqr)) @ jac
    ref = turn_reference(ref_turn, 0.0, params)
    return _central_jacobian(
        lambda d: virtual_input_flatness(from_turn_coords(np.r_[d, np.zeros(INPUT_DIM)], op)[0], ref,
                                         controller.flatness, params),
        np.zeros(ERROR_DIM), h,
    )


def input_pinv(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """ĝ^† (4x6) at (x, u), as the controller's kernel forms it: constant when k_V = 0, else pinv(ĝ(x, u))."""
    if params.induced_drag_coefficient == 0.0:
        return np.asarray(constant_input_pinv(params))
    return np.linalg.pinv(acceleration_input_jacobian(x, u, params))


def plant_error_jacobians(op: Turn, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(F, G) in turn coordinates: ea_model's analytic Jacobians plus −[Ω e_z]× on the position."""
    jac_f, jac_g = error_state_jacobians(op.x0, op.u, params)
    jac_f = jac_f.copy()
    jac_f[0:3, 0:3] -= skew(np.array([0.0, 0.0, op.turn_rate]))
    return jac_f, jac_g


def discrete_plant(op: Turn, params: VehicleParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization (Ad 16x16, Bd 16x4) of (δ, u_act) with u_act' = (u_cmd − u_act)/τ, ZOH u_cmd over dt."""
    jac_f, jac_g = plant_error_jacobians(op, params)
    tau = params.actuator_time_constant
    n = Z_DIM + INPUT_DIM
    big = np.zeros((n, n))
    big[0:12, 0:12] = jac_f
    big[0:12, 12:16] = jac_g
    big[12:16, 12:16] = -np.eye(INPUT_DIM) / tau
    big[12:16, 16:20] = np.eye(INPUT_DIM) / tau
    expm = scipy.linalg.expm(big * dt)
    return expm[0:Z_DIM, 0:Z_DIM], expm[0:Z_DIM, Z_DIM:n]


@dataclass
class LinearClosedLoop:
    """z_{k+1} = A_cl z_k; the plant-input command is u_cmd = C z_k (perturbations), Ad/Bd the plant."""

    a_cl: np.ndarray
    ad: np.ndarray
    bd: np.ndarray
    c: np.ndarray
    dt: float  # the controller's sample period [s]

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of A_cl (discrete z-plane)."""
        return np.linalg.eigvals(self.a_cl)

    @property
    def continuous_poles(self) -> np.ndarray:
        """s = log(z)/dt (continuous equivalents, for plotting)."""
        return np.log(self.poles.astype(complex)) / self.dt

    def input_complementary_sensitivity(self) -> control.StateSpace:
        """T_i = (I + L)^-1 L at the plant input, L = −C (zI − Ad)^-1 Bd (4x4, discrete)."""
        return control.ss(self.a_cl, self.bd, -self.c, np.zeros((INPUT_DIM, INPUT_DIM)), self.dt)

    def loop_at_a_time(self, channel: int) -> control.StateSpace:
        """L_j: loop broken at plant input j, the other three input loops closed."""
        others = [i for i in range(INPUT_DIM) if i != channel]
        a_j = self.ad + self.bd[:, others] @ self.c[others, :]
        return control.ss(a_j, self.bd[:, [channel]], -self.c[[channel], :], np.zeros((1, 1)), self.dt)


def linearize_closed_loop(op: Turn, ref_turn: Turn, controller: ControllerConfig, correlation: np.ndarray | None,
                          params: VehicleParams, dt: float) -> LinearClosedLoop:
    """Compose the discrete closed loop at the operating turn; ``correlation`` Σ̄ (EA) or None (baseline).

    ``dt`` is the physics step; the loop is discrete at the control period dt × controller.period_steps.
    """
    jac_f, jac_g = error_state_jacobians(op.x0, op.u, params)
    f_acc = jac_f[ACCEL_ROWS, :]
    g_acc = jac_g[ACCEL_ROWS, :]
    gate = np.eye(6) if correlation is None else np.asarray(correlation)
    pinv = input_pinv(op.x0, op.u, params)
    nu_jac = virtual_input_jacobian(op, ref_turn, controller, params)
    c = np.zeros((INPUT_DIM, Z_DIM))
    c[:, 0:12] = pinv @ (nu_jac - gate @ f_acc)
    c[:, 12:16] = np.eye(INPUT_DIM) - pinv @ gate @ g_acc
    period = control_period(dt, controller)
    ad, bd = discrete_plant(op, params, period)
    return LinearClosedLoop(a_cl=ad + bd @ c, ad=ad, bd=bd, c=c, dt=period)


# ------------------------------------------------------------------------------------------
# 4. steady-state estimator covariance


@dataclass(frozen=True)
class SensorModel:
    """One measured quantity of the linearized EKF: its 3x12 H and the per-step equivalent variance."""

    name: str
    jacobian: np.ndarray  # H (3x12)
    per_step_variance: float  # n σ² for a sensor sampled every n steps
    period_steps: int  # n


def _accel_jacobian(x: np.ndarray, u_act: np.ndarray, params: VehicleParams) -> np.ndarray:
    """H of the accelerometer (3x12) as the estimator forms it (ea_estimator.ekf_kernels.accel_measurement_into)."""
    predicted, jac_h = np.empty(3), np.empty((3, ERROR_DIM))
    accel_measurement_into(np.asarray(x, dtype=float), np.asarray(u_act, dtype=float), params.packed,
                           params.allocation, params.allocation_inverse, predicted, jac_h)
    return jac_h


def sensor_models(op: Turn, sensors: SensorsConfig, params: VehicleParams, dt: float) -> list[SensorModel]:
    """The enabled sensors of the preset as per-step measurements of the error state (at physics step dt)."""
    def selector(block: int) -> np.ndarray:
        h = np.zeros((3, ERROR_DIM))
        h[:, 3 * block:3 * block + 3] = np.eye(3)
        return h

    def model(name: str, jacobian: np.ndarray, std: float, rate_hz: float) -> SensorModel:
        steps = max(1, round(1.0 / (rate_hz * dt)))
        return SensorModel(name, jacobian, std**2 * steps, steps)

    rows = []
    imu = sensors.imu
    if imu.gyro_enabled:
        rows.append(model("gyro", selector(3), imu.gyro_std, imu.rate_hz))
    if imu.accel_enabled:
        rows.append(model("accel", _accel_jacobian(op.x0, op.u, params), imu.accel_std, imu.rate_hz))
    if sensors.attitude.enabled:
        rows.append(model("attitude", selector(2), sensors.attitude.noise_std, sensors.attitude.rate_hz))
    if sensors.position.enabled:
        rows.append(model("position", selector(0), sensors.position.noise_std, sensors.position.rate_hz))
    if sensors.velocity.enabled:
        rows.append(model("velocity", selector(1), sensors.velocity.noise_std, sensors.velocity.rate_hz))
    return rows


def steady_state_twist_covariance(op: Turn, sensors: SensorsConfig, process_noise_std: tuple[float, ...],
                                  params: VehicleParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(Σ 6x6 of (v^B, ω^B), full posterior P 12x12) from the DARE of the linearized EKF.

    Φ = expm(F dt) in turn coordinates (the twist block is the same in the EKF's world-position
    coordinates), Q = diag(process_noise_std²) per step, R per step: a sensor sampled every n steps
    with std σ is replaced by a per-step measurement of variance n σ² (same information rate).
    P⁻ solves the filter DARE (control.dare on the dual); the controller sees the posterior
    P⁺ = P⁻ − P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹HP⁻. ``dt`` is the physics step (the EKF predicts every step).
    """
    jac_f, _ = plant_error_jacobians(op, params)
    phi = scipy.linalg.expm(jac_f * dt)
    models = sensor_models(op, sensors, params, dt)
    h = np.vstack([m.jacobian for m in models])
    r = np.diag(np.repeat([m.per_step_variance for m in models], 3))
    q = np.diag(group_variances(tuple(process_noise_std)))
    prior, _, _ = control.dare(phi.T, h.T, q, r, method="scipy")
    prior = 0.5 * (prior + prior.T)
    s = h @ prior @ h.T + r
    post = prior - prior @ h.T @ np.linalg.solve(s, h @ prior)
    post = 0.5 * (post + post.T)
    twist = np.r_[3:6, 9:12]
    return post[np.ix_(twist, twist)], post


# ------------------------------------------------------------------------------------------
# 5. frequency-domain metrics


def default_omega(dt: float, n: int = 1500) -> np.ndarray:
    """n log-spaced frequencies from 1e-3 rad/s to just below the Nyquist frequency π/dt."""
    return np.logspace(-3, math.log10(0.999 * math.pi / dt), n)


@dataclass
class ChannelMetrics:
    """The paper's Table t:err_2 columns for one input channel."""

    dc_gain_db: float
    cutoff_rad_s: float
    time_constant_s: float
    gain_crossover_rad_s: float
    phase_margin_deg: float
    phase_crossover_rad_s: float
    gain_margin_db: float

    def as_dict(self) -> dict[str, float]:
        """{column: value}."""
        return dict(self.__dict__)


MARGIN_OMEGA_MIN = 1.0
"""Margins are searched above this frequency [rad/s]: below it the slow outer position loop and the
turn-frame modes at ±jΩ (near pole-zero cancellations) give notch crossings that are not the
channel's inner-loop margins."""


def margins(loop: control.LTI, omega: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """(gain margin [dB], phase crossover [rad/s], phase margin [deg], gain crossover [rad/s]).

    ``omega`` None: python-control's exact margins of the model; else margins of its frequency
    response sampled on ``omega`` (control.frd), i.e. crossings inside that band only.
    """
    data = loop if omega is None else control.frd(loop, omega)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(data)
    gm_db = 20.0 * math.log10(gm) if np.isfinite(gm) and gm > 0 else math.inf
    return gm_db, float(wpc), float(pm), float(wgc)


def bandwidth(magnitude: np.ndarray, omega: np.ndarray, reference: float) -> float:
    """First frequency at which |T| falls 3 dB below ``reference`` (log-interpolated); NaN if never."""
    target = reference / math.sqrt(2.0)
    below = np.nonzero(magnitude < target)[0]
    if below.size == 0:
        return math.nan
    i = below[0]
    if i == 0:
        return float(omega[0])
    m0, m1 = math.log(magnitude[i - 1]), math.log(magnitude[i])
    w0, w1 = math.log(omega[i - 1]), math.log(omega[i])
    return float(math.exp(w0 + (math.log(target) - m0) * (w1 - w0) / (m1 - m0)))


def channel_metrics(lin: LinearClosedLoop, channel: int, omega: np.ndarray) -> ChannelMetrics:
    """Paper's columns for one input channel.

    DC gain and −3 dB cutoff of T_jj (input complementary sensitivity, the (j, j) entry of
    (I + L)^-1 L; "DC" = the lowest grid frequency), margins of the loop-at-a-time L_j.
    """
    t_ii = lin.input_complementary_sensitivity()[channel, channel]
    mag = np.abs(control.frequency_response(t_ii, omega).complex).ravel()
    dc = float(mag[0])
    cutoff = bandwidth(mag, omega, dc)
    band = omega[omega >= MARGIN_OMEGA_MIN]
    gm_db, wpc, pm, wgc = margins(lin.loop_at_a_time(channel), band)
    return ChannelMetrics(
        dc_gain_db=20.0 * math.log10(dc), cutoff_rad_s=cutoff,
        time_constant_s=1.0 / cutoff if cutoff and np.isfinite(cutoff) else math.nan,
        gain_crossover_rad_s=wgc, phase_margin_deg=pm, phase_crossover_rad_s=wpc, gain_margin_db=gm_db,
    )


def mimo_bode(lin: LinearClosedLoop, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(σ_max(T_i(e^{jωdt})), principal phase [deg]) with T_i the 4x4 input complementary sensitivity.

    Principal phase: the phase of the eigenvalue of largest modulus of T_i at each frequency.
    """
    resp = control.frequency_response(lin.input_complementary_sensitivity(), omega).complex  # (4, 4, n)
    smax = np.empty(omega.size)
    phase = np.empty(omega.size)
    for k in range(omega.size):
        mat = resp[:, :, k]
        smax[k] = np.linalg.svd(mat, compute_uv=False)[0]
        eig = np.linalg.eigvals(mat)
        phase[k] = np.degrees(np.angle(eig[np.argmax(np.abs(eig))]))
    return smax, np.degrees(np.unwrap(np.radians(phase)))


# ------------------------------------------------------------------------------------------
# one operating point


@dataclass
class PointResult:
    """Everything computed at one (preset, law, speed): trims, Σ̄, linear loops (baseline, ea), metrics."""

    preset: str
    law: str
    speed: float
    turn_rate: float
    trim_residual: float
    equilibrium_residual: float
    bank_deg: float
    pitch_deg: float
    equilibrium_offset: np.ndarray  # z* of the CL steady turn relative to the plant trim
    saturated: bool
    correlation: np.ndarray
    max_offdiag_correlation: float
    systems: dict[str, LinearClosedLoop] = field(default_factory=dict)
    metrics: dict[str, dict[str, ChannelMetrics]] = field(default_factory=dict)


def analyze_point(flight: FlightConfig, law: VirtualInputLaw | str, speed: float, turn_rate: float,
                  omega: np.ndarray) -> PointResult:
    """Everything at one (preset, law, speed): trims, Σ̄, baseline and EA linear loops, metrics on ``omega``."""
    params = flight.vehicle
    dt = flight.settings.dt
    controller = dataclasses.replace(flight.controller, virtual_input=VirtualInputLaw(law))
    ref_turn = plant_trim(speed, turn_rate, params)
    op, eq_res = closed_loop_equilibrium(ref_turn, controller, params, dt)
    sigma, _ = steady_state_twist_covariance(op, flight.sensors, flight.estimator.process_noise_std, params, dt)
    corr = correlation_matrix(sigma)
    euler = euler_zyx_from_rotmat(quat_to_rotmat(op.x0[QUAT]))
    result = PointResult(
        preset=flight.preset, law=str(VirtualInputLaw(law)), speed=speed, turn_rate=turn_rate,
        trim_residual=trim_residual(ref_turn, params), equilibrium_residual=eq_res,
        bank_deg=math.degrees(euler[0]), pitch_deg=math.degrees(euler[1]),
        equilibrium_offset=to_turn_coords(op.x0, op.u, ref_turn, 0.0),
        saturated=is_saturated(op.u, params), correlation=corr,
        max_offdiag_correlation=float(np.max(np.abs(corr - np.eye(6)))),
    )
    for mode, gate in ((Mode.BASELINE, None), (Mode.EA, corr)):
        lin = linearize_closed_loop(op, ref_turn, controller, gate, params, dt)
        result.systems[mode.value] = lin
        result.metrics[mode.value] = {name: channel_metrics(lin, j, omega) for j, name in enumerate(CHANNELS)}
    return result
