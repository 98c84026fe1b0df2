"""Scaled unscented Kalman filter on the EKF's 12-dim error coordinates (``estimator.kind: ukf``; ROS-free).

The paper's EA law needs an estimate and its covariance from *a* filter (filtering-agnostic, sec:prob); this
is the second one. It shares everything with the error-state EKF (:mod:`ea_estimator.ekf`) except how means
and covariances are carried through the nonlinear maps:

* the same state: nominal x̂ (13, quaternion), covariance P (12x12) on the error δ with x = x̂ ⊕ δ (attitude
  error on the right, :mod:`ea_model.state`), the modelled actuator state u_act (known command, saturation and
  lag: no uncertainty), all in the inherited preallocated arrays ``x``, ``covariance``, ``u_act``;
* sigma points in the error coordinates, on the manifold: χ_i = x̂ ⊕ (0, ±columns of L), L Lᵀ = (n + λ) P,
  n = 12, λ = α²(n + κ) - n (``estimator.ukf``; weights Wm, Wc of van der Merwe's scaled set);
* prediction (eq:state_space_est): each χ_i propagated with the plant's integrator exactly as the EKF's
  ``predict_kernel`` propagates its nominal (``propagate(χ_i, u_act, sat(u_cmd), dt)``); the new x̂ is the
  weighted mean on the manifold, *iterated* (Gauss-Newton / weighted Karcher mean: x̂ ← x̂ ⊕ Σ Wm (χ'_i ⊖ x̂)
  from x̂ = χ'_0 until the attitude step is below 1e-12 rad, at most 10 iterations; the vector parts are
  exact after one); P = Σ Wc (χ'_i ⊖ x̂)(χ'_i ⊖ x̂)ᵀ + Q with the EKF's per-step Q = diag(process_noise_std²);
* corrections: the EKF's measurements in its fixed order (gyro, accelerometer, attitude, position, velocity),
  each a sequential 3-dim unscented update from fresh sigma points of the current (x̂, P): residuals
  z ⊖ h(χ_i) through the EKF's models (the accelerometer's specific force ``ea_model.dynamics`` with u_act,
  the attitude's log(q̂_i* ⊙ q_meas) per sigma point), the EKF's χ² gate on the UT innovation covariance S
  (``Estimator.gate``, 3 dof) and its ``stats`` / ``last_nis`` bookkeeping; an accepted update injects δ̂ = K ỹ
  with ``retract`` and carries P = P - K S Kᵀ to the new error coordinates with the EKF's attitude reset
  Jacobian G_att = I - [δθ̂/2]×. A rejected measurement leaves x̂ and P untouched.

The unscented transform itself (weights, sigma offsets, weighted mean and covariance, update) is written
once in :mod:`ea_estimator.ukf_kernels`; :class:`VectorUnscentedFilter` runs the same kernels on a plain
vector space (the oracle test compares it with filterpy's ``UnscentedKalmanFilter``).

The UKF's step is more than the EKF's kernels (``fuses_in_kernel`` is False), so a real-time catch-up
(ea_estimator.catch_up) steps it one step at a time through :meth:`UnscentedEstimator.predict` and
:meth:`UnscentedEstimator.fuse`. Outputs (``odometry``, ``nees``, ``counters``, ...) are the EKF's.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from ea_model.params import VehicleParams
from ea_model.settings import InitialConditions
from ea_model.state import ERROR_DIM, STATE_DIM

from ea_estimator.config import EstimatorConfig
from ea_estimator.ekf import MEASUREMENT_DIM, Estimator
from ea_estimator.ekf_kernels import ACCEL, ATTITUDE, GYRO, POSITION, VELOCITY
from ea_estimator.ukf_kernels import (
    DIAG_CLAMPED_PIVOTS,
    DIAG_MEAN_ITERATIONS,
    DIAG_PREDICTIONS,
    DIAGNOSTICS_SIZE,
    FACTOR_FAILED,
    merwe_weights,
    sigma_offsets_into,
    ukf_fuse_kernel,
    ukf_predict_kernel,
    ukf_update_kernel,
    unscented_correction_into,
    weighted_covariance_into,
    weighted_mean_into,
)


class UnscentedEstimator(Estimator):
    """The UKF of one flight (see the module docstring): the :class:`Estimator` API with unscented steps."""

    def __init__(self, dt: float, params: VehicleParams, config: EstimatorConfig,
                 initial: InitialConditions | None = None, *, x0: np.ndarray | None = None,
                 u_act0: np.ndarray | None = None) -> None:
        """Start at the nominal x0 (``initial.state`` or ``x0``) with P0 = diag(initial_std²), as the EKF."""
        super().__init__(dt, params, config, initial, x0=x0, u_act0=u_act0)
        ukf = config.ukf
        self.sigma_scale, self.weights_mean, self.weights_covariance = merwe_weights(
            ERROR_DIM, ukf.alpha, ukf.beta, ukf.kappa)
        count = 2 * ERROR_DIM + 1
        self._sigmas = np.empty((count, STATE_DIM))
        self._offsets = np.empty((count, ERROR_DIM))
        self._deviations = np.empty((count, ERROR_DIM))
        self._residuals = np.empty((count, MEASUREMENT_DIM))
        self._factor = np.empty((ERROR_DIM, ERROR_DIM))
        self._vectors = np.zeros((4, STATE_DIM))
        self._noise = np.empty((MEASUREMENT_DIM, MEASUREMENT_DIM))
        self._gain_work = np.empty((2, ERROR_DIM, MEASUREMENT_DIM))
        self._square_work = np.empty((2, MEASUREMENT_DIM, MEASUREMENT_DIM))
        self._vector_work = np.empty((2, MEASUREMENT_DIM))
        self._measured = np.zeros(4)
        self.diagnostics = np.zeros(DIAGNOSTICS_SIZE, dtype=np.int64)
        """int64 counters: clamped Cholesky pivots (a semi-definite P), manifold-mean iterations, predictions."""

    @property
    def fuses_in_kernel(self) -> bool:
        """False: the UKF's step is not the EKF's kernel, so a batching caller steps it one step at a time."""
        return False

    @property
    def mean_iterations(self) -> float:
        """Average manifold-mean iterations per prediction (NaN before the first)."""
        predictions = int(self.diagnostics[DIAG_PREDICTIONS])
        return int(self.diagnostics[DIAG_MEAN_ITERATIONS]) / predictions if predictions else float("nan")

    @property
    def clamped_pivots(self) -> int:
        """Cholesky pivots <= 0 met so far (P semi-definite by rounding; 0 in a healthy flight)."""
        return int(self.diagnostics[DIAG_CLAMPED_PIVOTS])

    # ------------------------------------------------------------------ prediction and corrections

    def predict(self, u_cmd: np.ndarray) -> None:
        """Propagate over one step dt with the command held over it (call once per plant step: Q is per step)."""
        p = self.params
        ukf_predict_kernel(self.x, self.covariance, self.u_act, np.asarray(u_cmd, dtype=float), self.dt, p.packed,
                           p.allocation, p.allocation_inverse, self._process_variances, self.sigma_scale,
                           self.weights_mean, self.weights_covariance, self._sigmas, self._offsets,
                           self._deviations, self._factor, self._vectors, self.diagnostics)
        self.step_index += 1

    def fuse(self, imu: np.ndarray | None, position: np.ndarray | None = None,
             velocity: np.ndarray | None = None) -> None:
        """Fuse the step's messages (float vectors of /imu, /position, /velocity; None = not at this step)."""
        if self.step_index < self._first_update_step:
            return
        p = self.params
        none = self._no_vector
        ukf_fuse_kernel(self.x, self.covariance, self.u_act, none if imu is None else imu, imu is not None,
                        none if position is None else position, position is not None,
                        none if velocity is None else velocity, velocity is not None, self.gate, p.packed,
                        p.allocation, p.allocation_inverse, self.stats, self.last_nis, self.sigma_scale,
                        self.weights_mean, self.weights_covariance, self._sigmas, self._offsets, self._residuals,
                        self._factor, self._vectors, self._noise, self._gain_work, self._square_work,
                        self._vector_work, self.diagnostics)

    def _unscented_update(self, sensor: int, measured: np.ndarray, variance: float) -> bool:
        values = np.asarray(measured, dtype=float)
        self._measured[:values.shape[0]] = values
        p = self.params
        return bool(ukf_update_kernel(
            self.x, self.covariance, self.u_act, sensor, self._measured, float(variance), self.gate, self.stats,
            self.last_nis, self.sigma_scale, self.weights_mean, self.weights_covariance, p.packed, p.allocation,
            p.allocation_inverse, self._sigmas, self._offsets, self._residuals, self._factor, self._vectors,
            self._noise, self._gain_work, self._square_work, self._vector_work, self.diagnostics))

    def update_gyro(self, rates: np.ndarray, variance: float) -> bool:
        """Gyro: h(x) = ω^B; True if accepted."""
        return self._unscented_update(GYRO, rates, variance)

    def update_position(self, position: np.ndarray, variance: float) -> bool:
        """Position fix in `world`: h(x) = ξ^I."""
        return self._unscented_update(POSITION, position, variance)

    def update_velocity(self, body_velocity: np.ndarray, variance: float) -> bool:
        """Body velocity in `base_link`: h(x) = v^B."""
        return self._unscented_update(VELOCITY, body_velocity, variance)

    def update_attitude(self, quaternion: np.ndarray, variance: float) -> bool:
        """AHRS attitude (w, x, y, z) on SO(3): residual log(q̂_i* ⊙ q_meas) per sigma point (body frame)."""
        return self._unscented_update(ATTITUDE, quaternion, variance)

    def update_accel(self, specific_force: np.ndarray, variance: float) -> bool:
        """Accelerometer: h(x) = ea_model.dynamics.specific_force(x, u_act) (eq:load_factor · g)."""
        return self._unscented_update(ACCEL, specific_force, variance)


class VectorUnscentedFilter:
    """The unscented core of :mod:`ea_estimator.ukf_kernels` on a plain vector space R^n (not the manifold).

    Sigma points m + offset_i, deviations p - m; the filter the oracle test compares with filterpy 2.0.0's
    ``UnscentedKalmanFilter(MerweScaledSigmaPoints(n, alpha, beta, kappa))``: :meth:`predict` adds Q after the
    transform and :meth:`update` draws its sigma points from the current (m, P) (filterpy reuses the points
    of its predict, drawn from the predicted (m, P): the same points, unless two updates follow each other).
    Python callables for the models: for sub-problems and tests, not for the hot path.
    """

    def __init__(self, mean: np.ndarray, covariance: np.ndarray, alpha: float, beta: float, kappa: float) -> None:
        self.mean = np.array(mean, dtype=float)
        n = self.mean.shape[0]
        self.covariance = np.array(covariance, dtype=float)
        if self.covariance.shape != (n, n):
            raise ValueError(f"covariance must have shape ({n}, {n}) for a mean of {n}; got {self.covariance.shape}")
        self.scale, self.weights_mean, self.weights_covariance = merwe_weights(n, alpha, beta, kappa)
        self._factor = np.empty((n, n))
        self._offsets = np.empty((2 * n + 1, n))
        self._mean_deviation = np.empty(n)
        self.correction = np.zeros(n)

    def sigma_points(self) -> np.ndarray:
        """(2n+1, n): m, m + columns of L, m - columns of L, L Lᵀ = (n + λ) P."""
        if sigma_offsets_into(self.covariance, self.scale, self._factor, self._offsets) == FACTOR_FAILED:
            raise ValueError("VectorUnscentedFilter: the covariance has a NaN or infinite entry")
        return self.mean + self._offsets

    def predict(self, transition: Callable[[np.ndarray], np.ndarray], process_covariance: np.ndarray) -> None:
        """m, P ← the unscented transform of ``transition`` (R^n -> R^n), plus Q after the transform."""
        propagated = np.array([transition(point) for point in self.sigma_points()], dtype=float)
        deviations = propagated - propagated[0]
        weighted_mean_into(deviations, self.weights_mean, self._mean_deviation)
        self.mean = propagated[0] + self._mean_deviation
        weighted_covariance_into(deviations, self._mean_deviation, self.weights_covariance, self.covariance)
        self.covariance += np.asarray(process_covariance, dtype=float)

    def update(self, residual: Callable[[np.ndarray], np.ndarray], noise_covariance: np.ndarray,
               gate: float = float("inf")) -> float:
        """One update from the residuals z - h(point) of the sigma points; returns the NIS (applied if <= gate)."""
        residuals = np.array([residual(point) for point in self.sigma_points()], dtype=float)
        m = residuals.shape[1]
        n = self.mean.shape[0]
        nis = float(unscented_correction_into(self._offsets, residuals, self.weights_mean, self.weights_covariance,
                                              np.asarray(noise_covariance, dtype=float), gate, self.covariance,
                                              self.correction, np.empty((2, n, m)), np.empty((2, m, m)),
                                              np.empty((2, m))))
        if nis <= gate:
            self.mean = self.mean + self.correction
        return nis
