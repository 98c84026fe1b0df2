"""Error-state EKF on the 12-dim error coordinates of :mod:`ea_model.state` (ROS-free).

The nominal estimate x̂ (13-state, quaternion attitude) is propagated along f and g with the
KNOWN command (eq:state_space_est): the filter keeps its own copy of the first-order actuator
state u_act and calls exactly the plant's integrator, ``propagate(x̂, u_act, sat(u_cmd), dt)``.
Because command, saturation and lag are known, u_act carries no uncertainty (ũ = 0 in the paper's
eq:jacobians) and is not part of the error state.

The covariance lives on the error δ with x = x̂ ⊕ δ (attitude error on the right, body frame) and
follows the linearized error system eq:error_space, δ̇ = F δ + w:

* prediction ``P <- Φ P Φᵀ + Q`` with Φ the 3rd-order Taylor series of exp(F Δt), F from
  ``error_state_jacobians`` at the start-of-step estimate, and Q = diag(process_noise_std²) *per
  step*: the plant disturbs the truth as x <- x ⊕ w after its integration step, so the true error
  is δ' = Φ δ + w to first order. The truncation error of Φ is bounded by ‖A‖⁴/24 · e^‖A‖ with
  A = FΔt (‖A‖₂ ≈ 0.01 at Δt = 1 ms: ~1e-9, about 1e-12 measured against scipy's expm), far below
  the EKF's own first-order error from freezing F over the step (~1e-5 at aggressive states).
  Unlike the public code's P = F P Fᵀ + W with the continuous F, this is the discrete transition.
* corrections: sequential 3-dim Joseph-form updates with a χ² innovation gate (fixed order gyro,
  accelerometer, attitude, position, velocity), the error mean injected with ``retract`` and the
  covariance carried to the new error coordinates with the attitude reset Jacobian
  G_att = I - [δθ̂/2]× (applied: BCH to first order, δθ⁺ ≈ δθ - μ - ½ μ × δθ).

:class:`Estimator` holds the state in preallocated arrays (``x``, ``covariance``, ``u_act``) that
its methods update in place (the kernels are in :mod:`ea_estimator.ekf_kernels`); measurements
arrive as the float vectors of their ROS messages (:mod:`ea_model.vectors`) or, for tests, one
quantity at a time with its variance. A measurement rejected by the gate leaves x and P untouched.

Two options reproduce the public code's filter, not recommended otherwise: ``estimator.first_update_step``
(the code fuses from its sample 1, t = dt; :meth:`Estimator.fuse` drops the samples of earlier steps) and
``estimator.attitude_residual: paper_code_unwrapped_yaw`` (the code's Euler yaw residual y - x̂ is not
wrapped, S_Solve.m 34; see :meth:`Estimator.unwrapped_yaw_offset`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from ea_model.params import VehicleParams
from ea_model.rotations import relative_rotation_vector_into
from ea_model.settings import InitialConditions
from ea_model.state import (
    ERROR_DIM,
    INPUT_DIM,
    ODOM_POSE_COVARIANCE,
    ODOM_SIZE,
    ODOM_TWIST_COVARIANCE,
    STATE_DIM,
    difference,
    retract,
)
from scipy.special import gammaincinv

from ea_estimator.config import AttitudeResidual, CovariancePropagation, EstimatorConfig
from ea_estimator.ekf_kernels import (
    ACCEL,
    ACCEPTED,
    ATTITUDE,
    BLOCK_ATTITUDE,
    BLOCK_POSITION,
    BLOCK_RATES,
    BLOCK_VELOCITY,
    GYRO,
    POSITION,
    REJECTED,
    SENSOR_COUNT,
    STALE,
    VELOCITY,
    accel_measurement_into,
    fuse_kernel,
    odometry_into,
    predict_kernel,
    transition_matrix_into,
    update_kernel,
)

SENSORS = ("gyro", "accel", "attitude", "position", "velocity")
"""Sensor names, in the fixed order in which the filter fuses them (rows of ``Estimator.stats``)."""

MEASUREMENT_DIM = 3
TWO_PI = 2.0 * math.pi


def quaternion_yaw(q: np.ndarray) -> float:
    """ZYX yaw ψ = atan2(R10, R00) in (-π, π] of a unit quaternion (w, x, y, z)."""
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))


def wrapped(angle: float) -> float:
    """An angle (difference) mapped to (-π, π]."""
    return math.atan2(math.sin(angle), math.cos(angle))


@lru_cache(maxsize=64)
def chi_square_gate(probability: float, dof: int) -> float:
    """χ² innovation gate: the quantile chi2.ppf(probability, dof), computed once per (probability, dof).

    Through the regularized incomplete gamma inverse, exactly as scipy.stats.chi2._ppf does
    (2 P⁻¹(dof/2, p)), without importing scipy.stats (~0.9 s of the estimator node's start-up).
    """
    return float(2.0 * gammaincinv(dof / 2.0, probability))


def gate_threshold(config: EstimatorConfig, dof: int = MEASUREMENT_DIM) -> float:
    """The threshold the config asks for: χ² quantile, or ``inf`` when gating is disabled."""
    return chi_square_gate(config.gate_probability, dof) if config.gating_enabled else math.inf


def group_variances(stds: tuple[float, ...]) -> np.ndarray:
    """12-vector of variances from 4 per-group stds (position, velocity, attitude, rates)."""
    return np.repeat(np.square(np.asarray(stds, dtype=float)), 3)


def transition_matrix(jac_f: np.ndarray, dt: float) -> np.ndarray:
    """Φ = I + A + A²/2 + A³/6 with A = F Δt: exp(F Δt) to third order."""
    phi = np.empty((ERROR_DIM, ERROR_DIM))
    transition_matrix_into(np.asarray(jac_f, dtype=float), dt, phi, np.empty((2, ERROR_DIM, ERROR_DIM)))
    return phi


def reset_jacobian_attitude(delta_attitude: np.ndarray) -> np.ndarray:
    """G_att = I - [δθ̂/2]×: the attitude block of d δ⁺ / d δ when the mean δθ̂ is injected."""
    h = 0.5 * np.asarray(delta_attitude, dtype=float)
    return np.array([[1.0, h[2], -h[1]], [-h[2], 1.0, h[0]], [h[1], -h[0], 1.0]])


class Estimator:
    """The EKF of one flight; see the module docstring.

    ``stats[sensor, ACCEPTED | REJECTED | STALE]`` count the gate decisions and the late samples
    per sensor (rows in :data:`SENSORS` order); ``last_nis[sensor]`` is the normalized innovation
    squared of its last sample (accepted or not).
    """

    def __init__(self, dt: float, params: VehicleParams, config: EstimatorConfig,
                 initial: InitialConditions | None = None, *, x0: np.ndarray | None = None,
                 u_act0: np.ndarray | None = None) -> None:
        """Start at the nominal x0 (``initial.state`` or ``x0``) with P0 = diag(initial_std²)."""
        initial = initial or InitialConditions()
        x_start = np.asarray(initial.state if x0 is None else x0, dtype=float)
        u_start = np.asarray(initial.command if u_act0 is None else u_act0, dtype=float)
        if x_start.shape != (STATE_DIM,) or u_start.shape != (INPUT_DIM,):
            raise ValueError(f"x0 must have shape ({STATE_DIM},) and u_act0 ({INPUT_DIM},); got {x_start.shape} "
                             f"and {u_start.shape}")
        self.dt = dt
        self.params = params
        self.config = config
        self.x = retract(x_start, np.zeros(ERROR_DIM))  # normalizes the quaternion
        self.covariance = np.diag(group_variances(config.initial_std))
        self.u_act = u_start.copy()
        self.step_index = 0
        self.gate = gate_threshold(config)
        self.stats = np.zeros((SENSOR_COUNT, 3), dtype=np.int64)
        self.last_nis = np.full(SENSOR_COUNT, math.nan)
        self._process_variances = group_variances(config.process_noise_std)
        self._continuous_jacobian = config.covariance_propagation == CovariancePropagation.CONTINUOUS_JACOBIAN
        self._work = np.empty((5, ERROR_DIM, ERROR_DIM))
        self._odometry = np.zeros(ODOM_SIZE)
        self._no_vector = np.zeros(43)
        self._jac_h = np.zeros((3, ERROR_DIM))
        self._residual = np.empty(3)
        self._first_update_step = config.first_update_step
        self._code_yaw = config.attitude_residual == AttitudeResidual.PAPER_CODE_UNWRAPPED_YAW
        start_yaw = quaternion_yaw(self.x[6:10])
        self._yaw_memory = [start_yaw, start_yaw]  # the code's yaw of measurement and estimate at the last step

    @property
    def fuses_in_kernel(self) -> bool:
        """True when :meth:`fuse` is exactly one ``fuse_kernel`` call at every step (no paper_code fusion option
        set), so that a caller batching steps (ea_estimator.catch_up) may call the kernel directly."""
        return self._first_update_step == 0 and not self._code_yaw

    @property
    def time(self) -> float:
        """t_k = k dt of the estimate."""
        return self.step_index * self.dt

    # ------------------------------------------------------------------ prediction and corrections

    def predict(self, u_cmd: np.ndarray) -> None:
        """Propagate over one step dt with the command held over it (call once per plant step: Q is per step)."""
        p = self.params
        predict_kernel(self.x, self.covariance, self.u_act, np.asarray(u_cmd, dtype=float), self.dt, p.packed,
                       p.allocation, p.allocation_inverse, self._process_variances, self._work,
                       self._continuous_jacobian)
        self.step_index += 1

    def fuse(self, imu: np.ndarray | None, position: np.ndarray | None = None,
             velocity: np.ndarray | None = None) -> None:
        """Fuse the step's messages (float vectors of /imu, /position, /velocity; None = not at this step).

        Before ``estimator.first_update_step`` the samples are dropped (not fused, not counted).
        """
        if self.step_index < self._first_update_step:
            return
        p = self.params
        none = self._no_vector
        if self._code_yaw and imu is not None and imu[4] >= 0.0:
            self._fuse_with_unwrapped_yaw(imu, position, velocity)
        else:
            fuse_kernel(self.x, self.covariance, self.u_act, none if imu is None else imu, imu is not None,
                        none if position is None else position, position is not None,
                        none if velocity is None else velocity, velocity is not None, self.gate, p.packed,
                        p.allocation, p.allocation_inverse, self.stats, self.last_nis, self._work)
        if self._code_yaw:
            self._yaw_memory[1] = quaternion_yaw(self.x[6:10])

    def _fuse_with_unwrapped_yaw(self, imu: np.ndarray, position: np.ndarray | None,
                                 velocity: np.ndarray | None) -> None:
        """fuse_kernel's sequence (gyro, accelerometer, attitude, position, velocity) with the attitude innovation
        plus :meth:`unwrapped_yaw_offset`; bit for bit fuse_kernel's result when the offset is zero."""
        p = self.params
        none = self._no_vector
        rest = imu.copy()
        rest[4] = -1.0  # the IMU's rates and specific force first: attitude marked not provided
        fuse_kernel(self.x, self.covariance, self.u_act, rest, True, none, False, none, False, self.gate, p.packed,
                    p.allocation, p.allocation_inverse, self.stats, self.last_nis, self._work)
        measured = np.array([imu[3], imu[0], imu[1], imu[2]])
        relative_rotation_vector_into(self.x[6:10], measured, self._residual)
        self._residual += self.unwrapped_yaw_offset(measured)
        update_kernel(self.x, self.covariance, self._residual, float(imu[4]), BLOCK_ATTITUDE, self._jac_h, self.gate,
                      ATTITUDE, self.stats, self.last_nis, self._work)
        fuse_kernel(self.x, self.covariance, self.u_act, none, False, none if position is None else position,
                    position is not None, none if velocity is None else velocity, velocity is not None, self.gate,
                    p.packed, p.allocation, p.allocation_inverse, self.stats, self.last_nis, self._work)

    def unwrapped_yaw_offset(self, measured: np.ndarray) -> np.ndarray:
        """The 2π the public code's unwrapped Euler yaw residual adds to the wrap-free one (its quirk), as a
        body-frame rotation vector; zero unless measurement and estimate straddle ±π. Records the measured yaw.

        The code keeps Euler angles wrapped to [-π, π] after every step (S_Solve.m 41), propagates them, and
        takes y - x̂ without wrapping (line 34): its yaw residual is ψ_y - ψ̂ with ψ_y = ψ_true(k-1) + Δψ_true
        and ψ̂ = ψ̂(k-1) + Δψ̂ (values wrapped at the previous step plus the step's change), so it exceeds the
        wrapped difference by 2π n when the two previous values lie on opposite sides of ±π. Here ψ̂(k-1) is
        this filter's previous posterior yaw, and ψ_true(k-1), which a filter cannot see, is taken as the
        previous measured yaw (equal to it without sensor noise). A yaw increment 2π n is the rotation about
        the world z axis, which in body coordinates is R̂ᵀ e_z (the ψ̇ column of the Euler-rate-to-body-rate map).
        """
        measured_yaw = quaternion_yaw(measured)
        previous_measured, previous_estimate = self._yaw_memory
        code_measured = previous_measured + wrapped(measured_yaw - previous_measured)
        code_estimate = previous_estimate + wrapped(quaternion_yaw(self.x[6:10]) - previous_estimate)
        self._yaw_memory[0] = measured_yaw
        turns = round((code_measured - code_estimate) / TWO_PI)
        if turns == 0:
            return np.zeros(3)
        w, x, y, z = (float(v) for v in self.x[6:10])
        world_z_in_body = np.array([2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)])
        return TWO_PI * turns * world_z_in_body

    def count_stale(self, topic: str, vector: np.ndarray) -> None:
        """A sample delivered after its step (``sensor_delay``): counted as stale per quantity, not fused.

        The filter keeps no history to roll back to the sample's stamp, so a delayed measurement is
        rejected rather than fused at the wrong time.
        """
        if topic.endswith("imu"):
            for row, index in ((GYRO, 16), (ACCEL, 28), (ATTITUDE, 4)):
                if vector[index] >= 0.0:
                    self.stats[row, STALE] += 1
        elif topic.endswith("position"):
            self.stats[POSITION, STALE] += 1
        elif topic.endswith("velocity"):
            self.stats[VELOCITY, STALE] += 1

    def _update(self, sensor: int, residual: np.ndarray, variance: float, block: int) -> bool:
        return bool(update_kernel(self.x, self.covariance, np.asarray(residual, dtype=float), float(variance), block,
                                  self._jac_h, self.gate, sensor, self.stats, self.last_nis, self._work))

    def update_gyro(self, rates: np.ndarray, variance: float) -> bool:
        """Gyro: h(x) = ω^B, H = [0 0 0 I]; True if accepted."""
        return self._update(GYRO, np.asarray(rates, dtype=float) - self.x[10:13], variance, BLOCK_RATES)

    def update_position(self, position: np.ndarray, variance: float) -> bool:
        """Position fix in `world`: h(x) = ξ^I, H = [I 0 0 0]."""
        return self._update(POSITION, np.asarray(position, dtype=float) - self.x[0:3], variance, BLOCK_POSITION)

    def update_velocity(self, body_velocity: np.ndarray, variance: float) -> bool:
        """Body velocity in `base_link`: h(x) = v^B, H = [0 I 0 0]."""
        return self._update(VELOCITY, np.asarray(body_velocity, dtype=float) - self.x[3:6], variance, BLOCK_VELOCITY)

    def update_attitude(self, quaternion: np.ndarray, variance: float) -> bool:
        """AHRS attitude (w, x, y, z) on SO(3): ỹ = log(q̂* ⊙ q_meas) (body frame), H = [0 0 I 0]."""
        relative_rotation_vector_into(self.x[6:10], np.asarray(quaternion, dtype=float), self._residual)
        return self._update(ATTITUDE, self._residual, variance, BLOCK_ATTITUDE)

    def update_accel(self, specific_force: np.ndarray, variance: float) -> bool:
        """Accelerometer: h(x) = ea_model.dynamics.specific_force(x, u_act) (eq:load_factor · g)."""
        predicted = np.empty(3)
        jac_h = np.zeros((3, ERROR_DIM))
        p = self.params
        accel_measurement_into(self.x, self.u_act, p.packed, p.allocation, p.allocation_inverse, predicted, jac_h)
        return bool(update_kernel(self.x, self.covariance, np.asarray(specific_force, dtype=float) - predicted,
                                  float(variance), -1, jac_h, self.gate, ACCEL, self.stats, self.last_nis,
                                  self._work))

    # ------------------------------------------------------------------ outputs

    def odometry(self) -> np.ndarray:
        """The nav_msgs/Odometry float vector (85) of the estimate (a reused array, valid until the next call)."""
        odometry_into(self.x, self.covariance, self._odometry)
        return self._odometry

    def twist_covariance(self) -> np.ndarray:
        """6x6 covariance of (v^B, ω^B), both in `base_link`: nav_msgs/Odometry twist.covariance."""
        return self.odometry()[ODOM_TWIST_COVARIANCE].reshape(6, 6).copy()

    def pose_covariance(self) -> np.ndarray:
        """6x6 covariance of (ξ^I, attitude about the *world* axes): Odometry pose.covariance."""
        return self.odometry()[ODOM_POSE_COVARIANCE].reshape(6, 6).copy()

    def nees(self, x_true: np.ndarray) -> float:
        """Normalized estimation error squared δᵀ P⁻¹ δ with δ = x_true ⊖ x̂ (χ²₁₂ if consistent)."""
        delta = difference(x_true, self.x)
        return float(delta @ np.linalg.solve(self.covariance, delta))

    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """``{sensor: {"accepted": n, "rejected": m, "stale": s}}`` (for records and the node's final log line)."""
        return {name: {"accepted": int(self.stats[i, ACCEPTED]), "rejected": int(self.stats[i, REJECTED]),
                       "stale": int(self.stats[i, STALE])} for i, name in enumerate(SENSORS)}
