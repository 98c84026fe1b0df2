"""The error-state EKF augmented with a body-frame force and torque random walk (``estimator.disturbance_states``).

A constant wrench that the model does not know (a steady wind, an unbalanced airframe; ``sim.disturbance`` in the
simulation) biases the plain EKF: its prediction (eq:state_space_est) lacks the force, so the accelerometer
disagrees with the model by d_F/m on every sample (innovations that the χ² gate rejects), and the estimate falls
behind the truth by however far the position fixes let it. This filter estimates the wrench instead:

* error state δ ∈ R¹⁸ = (δξ, δv^B, δθ, δω^B) of :mod:`ea_model.state` followed by the body force d_F^B [N] and
  torque d_τ^B [N m]; x = x̂ ⊕ δ[0:12], d = d̂ + δ[12:18];
* the nominal is propagated with the known command *and* d̂, which enters the dynamics exactly where the plant
  puts its disturbance: as the external wrench of the packed parameters, added to the body force and torque
  (eq:wrench, eq:x_dot_big; ea_sim.plant); d̂ is held over the step (random walk d_{k+1} = d_k + w_d);
* covariance: P ← Φ₁₈ P Φ₁₈ᵀ + Q with Φ₁₈ = exp(F₁₈ Δt) to third order, F₁₈ = [[F, B], [0, 0]], B = ∂δẋ/∂d
  (d_F/m in v̇^B, J⁻¹ d_τ in ω̇^B) and Q = diag(process_noise_std², force_std², torque_std²) per step
  (eq:error_space);
* corrections: the EKF's measurement set, order (gyro, accelerometer, attitude, position, velocity), χ² gate,
  statistics and attitude reset, in 18 dimensions; the accelerometer model is the plant IMU's: the specific force
  includes d_F/m (a torque does not enter it), so H has the block I/m on d_F.

A 0.5 N force thus appears at once in the accelerometer residual; a torque is seen through the gyro and the
attitude (the rates' model derivative). The state is kept in preallocated arrays updated in place (kernels in
:mod:`ea_estimator.disturbance_kernels`): ``x`` (13), ``disturbance`` (6: force [N], torque [N m]),
``full_covariance`` (18x18) and ``covariance``, the 12x12 marginal in the EKF's coordinates, refreshed by every
prediction and correction (a copy: write to ``full_covariance``), so ``odometry()``, ``nees()`` and the EA term
work unchanged. Not supported (ValueError): the public code's options ``covariance_propagation:
continuous_jacobian`` and ``attitude_residual: paper_code_unwrapped_yaw``; ``first_update_step`` is.
"""

from __future__ import annotations

import numpy as np
from ea_model.params import VehicleParams
from ea_model.settings import InitialConditions
from ea_model.state import difference

from ea_estimator.config import AttitudeResidual, CovariancePropagation, EstimatorConfig
from ea_estimator.disturbance_kernels import (
    AUGMENTED_DIM,
    BASE_DIM,
    BLOCK_FORCE,
    BLOCK_TORQUE,
    DISTURBANCE_DIM,
    WORK_LAYERS,
    accel_augmented_into,
    augmented_jacobian_into,
    augmented_transition_into,
    copy_marginal_into,
    disturbance_input_into,
    fuse_augmented_kernel,
    predict_augmented_kernel,
    update_augmented_kernel,
)
from ea_estimator.ekf import Estimator, group_variances
from ea_estimator.ekf_kernels import ACCEL

__all__ = ["AUGMENTED_DIM", "DisturbanceEstimator", "augmented_jacobian", "augmented_transition"]


def augmented_jacobian(x: np.ndarray, u_act: np.ndarray, params: VehicleParams) -> np.ndarray:
    """F₁₈ = ∂δ̇/∂δ (18x18) of the augmented error state at state x and delivered wrench u_act (allocating)."""
    jac_f, jac_g = np.empty((AUGMENTED_DIM, AUGMENTED_DIM)), np.empty((BASE_DIM, 4))
    augmented_jacobian_into(np.asarray(x, dtype=float), np.asarray(u_act, dtype=float), params.packed,
                            params.allocation, params.allocation_inverse, jac_f, jac_g)
    return jac_f


def augmented_transition(x: np.ndarray, u_act: np.ndarray, params: VehicleParams, dt: float) -> np.ndarray:
    """Φ₁₈ (18x18) = [[Φ, Γ], [0, I]]: the third-order exp(F₁₈ Δt) the prediction uses (allocating)."""
    jac_f = augmented_jacobian(x, u_act, params)[0:BASE_DIM, 0:BASE_DIM].copy()
    input_matrix = np.empty((BASE_DIM, DISTURBANCE_DIM))
    disturbance_input_into(params.packed, input_matrix)
    phi, gamma = np.empty((BASE_DIM, BASE_DIM)), np.empty((BASE_DIM, DISTURBANCE_DIM))
    augmented_transition_into(jac_f, input_matrix, dt, phi, gamma, np.empty((3, BASE_DIM, BASE_DIM)))
    out = np.eye(AUGMENTED_DIM)
    out[0:BASE_DIM, 0:BASE_DIM] = phi
    out[0:BASE_DIM, BASE_DIM:] = gamma
    return out


class DisturbanceEstimator(Estimator):
    """The disturbance-augmented EKF of one flight; see the module docstring.

    Inherits from :class:`Estimator` the outputs (``odometry``, ``twist_covariance``, ``pose_covariance``,
    ``nees`` of the 12-dim marginal), ``count_stale``, ``counters``, ``stats`` and ``last_nis``.
    """

    def __init__(self, dt: float, params: VehicleParams, config: EstimatorConfig,
                 initial: InitialConditions | None = None, *, x0: np.ndarray | None = None,
                 u_act0: np.ndarray | None = None) -> None:
        """Start at the EKF's x0, P0 with d̂ = 0 and P0_d = diag(initial_force_std², initial_torque_std²)."""
        if config.covariance_propagation != CovariancePropagation.DISCRETE:
            raise ValueError(f"estimator.covariance_propagation = {config.covariance_propagation!s} with "
                             "estimator.disturbance_states = true: only 'discrete' is supported (the continuous F "
                             "used as a transition would zero the disturbance rows every step)")
        if config.attitude_residual != AttitudeResidual.ROTATION_VECTOR:
            raise ValueError(f"estimator.attitude_residual = {config.attitude_residual!s} with "
                             "estimator.disturbance_states = true: only 'rotation_vector' is supported")
        super().__init__(dt, params, config, initial, x0=x0, u_act0=u_act0)
        walk = config.disturbance
        self.disturbance = np.zeros(DISTURBANCE_DIM)
        """d̂ = (d_F^B [N], d_τ^B [N m]): the body-frame wrench estimate (updated in place)."""
        disturbance_variances = np.array([walk.initial_force_std] * 3 + [walk.initial_torque_std] * 3) ** 2
        self.full_covariance = np.zeros((AUGMENTED_DIM, AUGMENTED_DIM))
        """P₁₈: covariance of the 18-dim error (δξ, δv^B, δθ, δω^B, δd_F, δd_τ) (updated in place)."""
        self.full_covariance[0:BASE_DIM, 0:BASE_DIM] = self.covariance
        self.full_covariance[BASE_DIM:, BASE_DIM:] = np.diag(disturbance_variances)
        self._augmented_variances = np.concatenate([
            group_variances(config.process_noise_std),
            np.array([walk.force_std] * 3 + [walk.torque_std] * 3) ** 2])
        self._packed = params.packed.copy()  # the model's parameters with d̂ in the external-wrench slots
        self._augmented_work = np.zeros((WORK_LAYERS, AUGMENTED_DIM, AUGMENTED_DIM))
        self._jac_h18 = np.zeros((3, AUGMENTED_DIM))
        self._jac_base = np.zeros((3, BASE_DIM))

    @property
    def fuses_in_kernel(self) -> bool:
        """False: the catch-up batch kernel (ea_estimator.ekf_batch) is the 12-state EKF's; this filter is stepped
        one step at a time through :meth:`predict` and :meth:`fuse`."""
        return False

    @property
    def force(self) -> np.ndarray:
        """d̂_F^B: the estimated body force [N] (a view of ``disturbance``)."""
        return self.disturbance[0:3]

    @property
    def torque(self) -> np.ndarray:
        """d̂_τ^B: the estimated body torque [N m] (a view of ``disturbance``)."""
        return self.disturbance[3:6]

    def disturbance_std(self) -> np.ndarray:
        """The 1σ of d̂ (6: force [N], torque [N m]) from the diagonal of P₁₈."""
        return np.sqrt(np.diag(self.full_covariance)[BASE_DIM:])

    # ------------------------------------------------------------------ prediction and corrections

    def predict(self, u_cmd: np.ndarray) -> None:
        """Propagate x̂, d̂, P₁₈ over one step dt with the command held over it (call once per plant step)."""
        p = self.params
        predict_augmented_kernel(self.x, self.disturbance, self.full_covariance, self.covariance, self.u_act,
                                 np.asarray(u_cmd, dtype=float), self.dt, self._packed, p.allocation,
                                 p.allocation_inverse, self._augmented_variances, self._augmented_work)
        self.step_index += 1

    def fuse(self, imu: np.ndarray | None, position: np.ndarray | None = None,
             velocity: np.ndarray | None = None) -> None:
        """Fuse the step's messages (float vectors of /imu, /position, /velocity; None = not at this step).

        Before ``estimator.first_update_step`` the samples are dropped (not fused, not counted), as in the EKF.
        """
        if self.step_index < self._first_update_step:
            return
        p = self.params
        none = self._no_vector
        fuse_augmented_kernel(self.x, self.disturbance, self.full_covariance, self.covariance, self.u_act,
                              none if imu is None else imu, imu is not None,
                              none if position is None else position, position is not None,
                              none if velocity is None else velocity, velocity is not None, self.gate,
                              self._packed, p.allocation, p.allocation_inverse, self.stats, self.last_nis,
                              self._augmented_work)

    def _update(self, sensor: int, residual: np.ndarray, variance: float, block: int) -> bool:
        """One selector update of the 18-state (the EKF's ``update_gyro`` ... ``update_attitude`` call this)."""
        accepted = update_augmented_kernel(self.x, self.disturbance, self.full_covariance,
                                           np.asarray(residual, dtype=float), float(variance), block,
                                           self._jac_h18, self.gate, sensor, self.stats, self.last_nis,
                                           self._augmented_work)
        copy_marginal_into(self.full_covariance, self.covariance)
        return bool(accepted)

    def accel_model(self) -> tuple[np.ndarray, np.ndarray]:
        """(h, H): the predicted specific force with d̂_F (3) and its Jacobian on the 18-dim error (3x18)."""
        predicted, jac_h = np.empty(3), np.zeros((3, AUGMENTED_DIM))
        p = self.params
        accel_augmented_into(self.x, self.disturbance, self.u_act, self._packed, p.allocation, p.allocation_inverse,
                             predicted, jac_h, self._jac_base)
        return predicted, jac_h

    def update_accel(self, specific_force: np.ndarray, variance: float) -> bool:
        """Accelerometer: h(x, d) = specific force (eq:load_factor · g) including d̂_F / m; True if accepted."""
        predicted, jac_h = self.accel_model()
        accepted = update_augmented_kernel(self.x, self.disturbance, self.full_covariance,
                                           np.asarray(specific_force, dtype=float) - predicted, float(variance),
                                           -1, jac_h, self.gate, ACCEL, self.stats, self.last_nis,
                                           self._augmented_work)
        copy_marginal_into(self.full_covariance, self.covariance)
        return bool(accepted)

    # ------------------------------------------------------------------ outputs

    def full_error(self, x_true: np.ndarray, disturbance_true: np.ndarray) -> np.ndarray:
        """δ (18) with x_true = x̂ ⊕ δ[0:12] and disturbance_true = d̂ + δ[12:18]."""
        out = np.empty(AUGMENTED_DIM)
        out[0:BASE_DIM] = difference(x_true, self.x)
        out[BLOCK_FORCE:BLOCK_TORQUE] = np.asarray(disturbance_true, dtype=float)[0:3] - self.disturbance[0:3]
        out[BLOCK_TORQUE:] = np.asarray(disturbance_true, dtype=float)[3:6] - self.disturbance[3:6]
        return out

    def full_nees(self, x_true: np.ndarray, disturbance_true: np.ndarray) -> float:
        """δᵀ P₁₈⁻¹ δ of the 18-dim error (χ²₁₈ if consistent)."""
        delta = self.full_error(x_true, disturbance_true)
        return float(delta @ np.linalg.solve(self.full_covariance, delta))
