"""Right-invariant EKF on SE_2(3) driven by the IMU (``estimator.kind: iekf``; ROS-free).

Barrau & Bonnabel 2017 ("The invariant extended Kalman filter as a stable observer") with the IMU form of
Hartley et al. 2020 ("Contact-aided invariant extended Kalman filtering for robot state estimation"). It is
the *perfect* IEKF: no IMU bias states. The simulated IMU can have bias random walks (``sensors.imu.*_bias_walk``,
ea_sim.sensors) but they are 0 in every preset, and the estimator's parameters carry no bias model; with bias
states the filter would be the "imperfect" IEKF (the bias columns break the exact log-linearity below).

State and error. X = [[R, v, p], [0, 1, 0], [0, 0, 1]] ∈ SE_2(3): attitude (body → world), *world* velocity,
world position. The covariance P (9x9) is that of the right-invariant error ζ = (θ, ν, ρ) with X = exp(ζ) X̂
(X the truth; equivalently Hartley's η = X̂ X⁻¹ = exp(-ζ)). The exponential is
exp(ζ) = [[Exp(θ), Γ₁(θ) ν, Γ₁(θ) ρ], [0, 1, 0], [0, 0, 1]], Γ₁ the SO(3) left Jacobian.

Propagation (the IMU is the input, not a measurement). Ṙ = R [ω_m]×, v̇ = R f_m + g, ṗ = v, with the newest
gyro ω_m and accelerometer f_m sample at or before the step held over it (zero-order hold; fused at step k,
used by the predict k → k+1). Its exact solution over dt is X⁺ = Γ f₀(X) Υ with Γ = (I, g dt, g dt²/2),
f₀(R, v, p) = (R, v, p + v dt) and the body increment Υ = (Exp(ω dt), Γ₁(ω dt) f dt, Γ₂(ω dt) f dt²)
(ea_estimator.iekf_kernels.propagate_group_into). f₀ is a group automorphism, so for two solutions under the
same IMU input the error η = X' X⁻¹ obeys η⁺ = Γ f₀(η) Γ⁻¹ exactly: log η⁺ = Φ log η with the constant
Φ = exp(A dt) = [[I, 0, 0], [dt [g]×, I, 0], [dt²/2 [g]×, dt I, I]] for *any* error size (the log-linear
property; test_iekf.py checks it to rounding at a 30° / 5 m error and that the EKF's linearization does not
have it). The noise enters through Υ at the end of the step: ζ⁺ = Φ ζ + Ad_X̂⁺ ε with ε ≈ (n_g dt, n_a dt,
n_a dt²/2), so P ← Φ P Φᵀ + Ad Cov(ε) Adᵀ + M⁻¹ Q_plant M⁻ᵀ, where Ad_X = [[R, 0, 0], [[v]× R, R, 0],
[[p]× R, 0, R]], Cov(ε) uses the per-sample variances the /imu message carries (σ² dt T per step, T the IMU
period, so that a held sample's error sums to σ² T² over its hold), and Q_plant = diag(process_noise_std²)
of the position, velocity and attitude groups is the plant's per-step disturbance x ← x ⊕ w (which the IMU
does not see; the rate disturbance it does see, so the rate group is not used).

What the IMU input changes against the EKF (ea_estimator.ekf):

* the body rates are not states: ω̂ = ω_m (the held gyro sample), its covariance is the gyro noise variance
  σ_g² I, and, since that sample's noise has not entered the state yet, its cross-covariance with p, v, θ is
  zero. The twist covariance's v^B-ω^B block (which the EA term's correlation Σ̄ reads, eq:corr) is zero;
* the command no longer informs the estimate: ``predict(u_cmd)`` ignores u_cmd (no rigid-body model, drag,
  actuator lag, saturation; ``u_act`` stays at its initial value), and the accelerometer is an input, not a
  measurement (the EKF fuses both gyro and accelerometer). The gyro and accelerometer rows of ``stats`` count
  the samples taken as input (accepted; NIS NaN);
* an IMU outage leaves the last sample held (dead reckoning on it, with the nominal per-step noise).

Corrections: the EKF's measurement vectors, variances, χ² gate (``Estimator.gate``), stats/last_nis and fixed
order (attitude, position, velocity after the IMU inputs), each a 3-dim Joseph update of ζ with the first-order
H of X = exp(ζ) X̂: AHRS attitude ỹ = log(q̂* q_m) ≈ R̂ᵀ θ; position fix ỹ = y - p̂ ≈ ρ - [p̂]× θ; body
velocity ỹ = y - R̂ᵀ v̂ ≈ R̂ᵀ ν. The mean is injected on the group, X̂ ← exp(μ) X̂ (μ = K ỹ), and P carried
to the new error with G = I + ad_μ/2 (BCH), the analogue of the EKF's attitude reset Jacobian.

Outputs in the EKF's coordinates (ea_model.state: x = x̂ ⊕ δ, δ = (δp, δv^B, δθ, δω), attitude on the right).
After every predict and fuse, ``x`` = (p̂, v̂^B = R̂ᵀ v̂, q(R̂), ω̂) and ``covariance`` = M P Mᵀ (12x12 with the ω
block above), M = ∂δ/∂ζ at ζ = 0 at the current estimate. Derivation, to first order in ζ, from
exp(ζ) X̂ ≈ (I + ζ^) X̂: R = Exp(θ) R̂, v = v̂ + θ × v̂ + ν, p = p̂ + θ × p̂ + ρ. Then
  δθ: R̂ Exp(δθ) = Exp(θ) R̂ = R̂ Exp(R̂ᵀ θ)  ⇒  δθ = R̂ᵀ θ (exactly);
  δp = p - p̂ = ρ + θ × p̂ = ρ - [p̂]× θ;
  δv^B = Rᵀ v - R̂ᵀ v̂ = R̂ᵀ (I - [θ]×)(v̂ + [θ]× v̂ + ν) - R̂ᵀ v̂ = R̂ᵀ ν (the θ × v̂ terms cancel);
so M = [[-[p̂]×, 0, I], [0, R̂ᵀ, 0], [R̂ᵀ, 0, 0]] (rows δp, δv^B, δθ; columns θ, ν, ρ), and M⁻¹ maps P0 =
diag(initial_std²) (and Q_plant) into ζ. ``odometry()``, ``nees()`` and the EA term then work unchanged.

The group estimate itself is ``group`` (5x5) and its covariance ``invariant_covariance`` (9x9); the kernels are
in :mod:`ea_estimator.iekf_kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from ea_model.dynamics import specific_force
from ea_model.params import VehicleParams
from ea_model.sensor_suite import IMU_SIZE, NOT_PROVIDED, POSE_SIZE, TWIST_SIZE
from ea_model.settings import InitialConditions

from ea_estimator.config import EstimatorConfig
from ea_estimator.ekf import Estimator
from ea_estimator.ekf_kernels import ACCEPTED, ATTITUDE, POSITION, VELOCITY
from ea_estimator.iekf_kernels import (
    DIM,
    IN_ACCEL,
    IN_ACCEL_VARIANCE,
    IN_GYRO,
    IN_GYRO_VARIANCE,
    IN_HOLD_STEPS,
    IN_LAST_STEP,
    INPUTS_SIZE,
    NOISE_SOURCES,
    fuse_kernel,
    group_from_state_into,
    invariant_covariance_into,
    outputs_into,
    predict_kernel,
    reorthonormalize_into,
    transition_into,
)


class InvariantEstimator(Estimator):
    """The right-invariant EKF of one flight (see the module docstring); the Estimator interface and outputs.

    Public state besides the inherited ``x``, ``covariance``, ``stats``, ``last_nis``: ``group`` (X̂, 5x5),
    ``invariant_covariance`` (P of ζ = (θ, ν, ρ), 9x9), ``inputs`` (the held IMU sample and its variances,
    layout in ea_estimator.iekf_kernels) and ``transition`` (the constant Φ(dt)).
    """

    def __init__(self, dt: float, params: VehicleParams, config: EstimatorConfig,
                 initial: InitialConditions | None = None, *, x0: np.ndarray | None = None,
                 u_act0: np.ndarray | None = None) -> None:
        """Start at the nominal x0 (``initial.state`` or ``x0``) with P0 = diag(initial_std²) mapped into ζ.

        Until the first IMU sample the held input is the start's body rates (variance initial_std[3]²) and the
        specific force of the start under the initial command (``initial.command`` or ``u_act0``).
        """
        super().__init__(dt, params, config, initial, x0=x0, u_act0=u_act0)
        self.gravity = float(params.gravity)
        self.group = np.empty((5, 5))
        group_from_state_into(self.x, self.group)
        reorthonormalize_into(self.group, self.x[6:10])
        self._work9 = np.empty((5, DIM, DIM))
        self._small = np.empty((6, 3, 3))
        self._panels = np.empty((3, DIM, 3))
        self._vectors = np.empty((2, DIM))
        self._jac_h9 = np.zeros((3, DIM))
        self._noise_map = np.empty((DIM, NOISE_SOURCES))
        self.invariant_covariance = np.empty((DIM, DIM))
        invariant_covariance_into(self.group, self.covariance, self.invariant_covariance, self._work9)
        self.transition = np.empty((DIM, DIM))
        transition_into(dt, self.gravity, self.transition)
        self.inputs = np.zeros(INPUTS_SIZE)
        self.inputs[IN_GYRO:IN_GYRO + 3] = self.x[10:13]
        self.inputs[IN_ACCEL:IN_ACCEL + 3] = specific_force(self.x, self.u_act, params)
        self.inputs[IN_GYRO_VARIANCE] = config.initial_std[3] ** 2
        self.inputs[IN_ACCEL_VARIANCE] = 0.0
        self.inputs[IN_LAST_STEP] = -1.0
        self.inputs[IN_HOLD_STEPS] = 1.0
        self._plant_stds = np.array(config.process_noise_std[0:3], dtype=float)
        self._refresh_outputs()

    @property
    def fuses_in_kernel(self) -> bool:
        """False: the catch-up batch kernel is the EKF's; this filter is stepped with predict and fuse."""
        return False

    def _refresh_outputs(self) -> None:
        outputs_into(self.group, self.invariant_covariance, self.inputs, self.x, self.covariance, self._work9)

    def predict(self, u_cmd: np.ndarray) -> None:
        """Propagate over one step dt with the held IMU sample; ``u_cmd`` is not used (see the module docstring)."""
        predict_kernel(self.group, self.invariant_covariance, self.transition, self.inputs, self._plant_stds,
                       self.dt, self.gravity, self.x, self.covariance, self._work9, self._small, self._noise_map)
        self.step_index += 1

    def fuse(self, imu: np.ndarray | None, position: np.ndarray | None = None,
             velocity: np.ndarray | None = None) -> None:
        """Take the step's IMU sample as the input and fuse attitude, position and velocity (None = no message)."""
        none = self._no_vector
        fuse_kernel(self.group, self.invariant_covariance, self.inputs, self.step_index,
                    none if imu is None else imu, imu is not None, none if position is None else position,
                    position is not None, none if velocity is None else velocity, velocity is not None, self.gate,
                    self.stats, self.last_nis, self.x, self.covariance, self._work9, self._small, self._panels,
                    self._vectors, self._jac_h9)

    # ------------------------------------------------------------------ one quantity at a time (tests, tools)

    def _fuse_counted(self, sensor: int, imu: np.ndarray | None, position: np.ndarray | None,
                      velocity: np.ndarray | None) -> bool:
        before = int(self.stats[sensor, ACCEPTED])
        self.fuse(imu, position, velocity)
        return int(self.stats[sensor, ACCEPTED]) > before

    @staticmethod
    def _imu_vector() -> np.ndarray:
        imu = np.zeros(IMU_SIZE)
        imu[3] = 1.0
        imu[4] = imu[16] = imu[28] = NOT_PROVIDED
        return imu

    def update_gyro(self, rates: np.ndarray, variance: float) -> bool:
        """Gyro: taken as the input held over the next step (not a correction); always True."""
        imu = self._imu_vector()
        imu[13:16] = rates
        imu[16] = imu[20] = imu[24] = variance
        self.fuse(imu)
        return True

    def update_accel(self, specific_force: np.ndarray, variance: float) -> bool:
        """Accelerometer: taken as the input held over the next step (not a correction); always True."""
        imu = self._imu_vector()
        imu[25:28] = specific_force
        imu[28] = imu[32] = imu[36] = variance
        self.fuse(imu)
        return True

    def update_attitude(self, quaternion: np.ndarray, variance: float) -> bool:
        """AHRS attitude (w, x, y, z): ỹ = log(q̂* q_m), H = [R̂ᵀ, 0, 0]; True if accepted."""
        q = np.asarray(quaternion, dtype=float)
        imu = self._imu_vector()
        imu[0:4] = (q[1], q[2], q[3], q[0])
        imu[4] = imu[8] = imu[12] = variance
        return self._fuse_counted(ATTITUDE, imu, None, None)

    def update_position(self, position: np.ndarray, variance: float) -> bool:
        """Position fix in `world`: ỹ = y - p̂, H = [-[p̂]×, 0, I]; True if accepted."""
        message = np.zeros(POSE_SIZE)
        message[0:3] = position
        message[6] = 1.0
        message[7] = message[14] = message[21] = variance
        message[28] = message[35] = message[42] = math.inf
        return self._fuse_counted(POSITION, None, message, None)

    def update_velocity(self, body_velocity: np.ndarray, variance: float) -> bool:
        """Body velocity in `base_link`: ỹ = y - R̂ᵀ v̂, H = [0, R̂ᵀ, 0]; True if accepted."""
        message = np.zeros(TWIST_SIZE)
        message[0:3] = body_velocity
        message[6] = message[13] = message[20] = variance
        message[27] = message[34] = message[41] = math.inf
        return self._fuse_counted(VELOCITY, None, None, message)
