"""The compiled catch-up kernel: several EKF steps in one call (see :mod:`ea_estimator.catch_up`)."""

from __future__ import annotations

import numpy as np
from ea_model.jit import kernel

from ea_estimator.ekf_kernels import fuse_kernel, predict_kernel


@kernel
def batch_kernel(
    x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray, commands: np.ndarray, predicts: np.ndarray,
    imu: np.ndarray, has_imu: np.ndarray, position: np.ndarray, has_position: np.ndarray, velocity: np.ndarray,
    has_velocity: np.ndarray, count: int, dt: float, packed: np.ndarray, allocation: np.ndarray,
    inverse: np.ndarray, process_variances: np.ndarray, continuous_jacobian: bool, gate: float, stats: np.ndarray,
    last_nis: np.ndarray, work: np.ndarray,
) -> int:
    """Steps 0..count-1 of the batch: predict (where ``predicts[j]``) with ``commands[j]``, then fuse; the number
    of predictions made."""
    predictions = 0
    for j in range(count):
        if predicts[j]:
            predict_kernel(x, covariance, u_act, commands[j], dt, packed, allocation, inverse, process_variances,
                           work, continuous_jacobian)
            predictions += 1
        fuse_kernel(x, covariance, u_act, imu[j], has_imu[j], position[j], has_position[j], velocity[j],
                    has_velocity[j], gate, packed, allocation, inverse, stats, last_nis, work)
    return predictions
