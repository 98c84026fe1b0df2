"""Sensor message vectors for the EKF tests (fixture ``messages``), written from the ``ea_model.vectors`` layout.

They are laid out as ``ea_sim.sensors.SensorSuite`` writes them (the ROS message float order:
quaternions x, y, z, w; σ² I₃ covariances; covariance[0] = -1 for a quantity not provided, REP-145;
a large variance for a carried-but-unmeasured quantity), but built independently of the sim so the
estimator tests do not depend on ``ea_sim``. They are handed to the tests as the ``messages`` fixture
(a conftest module cannot be imported by name under ``--import-mode=importlib``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from ea_model.sensor_suite import (
    IMU_ANGULAR_VELOCITY,
    IMU_ANGULAR_VELOCITY_COVARIANCE,
    IMU_LINEAR_ACCELERATION,
    IMU_LINEAR_ACCELERATION_COVARIANCE,
    IMU_ORIENTATION_COVARIANCE,
    IMU_ORIENTATION_XYZW,
    IMU_SIZE,
    NOT_PROVIDED,
    POSE_COVARIANCE,
    POSE_ORIENTATION_XYZW,
    POSE_POSITION,
    POSE_SIZE,
    TWIST_COVARIANCE,
    TWIST_LINEAR,
    TWIST_SIZE,
)

UNMEASURED_VARIANCE = 1.0e12


def _covariance(variances: list[float]) -> np.ndarray:
    return np.diag(variances).reshape(-1)


def imu_message(gyro: np.ndarray | None = None, gyro_variance: float = 0.0, accel: np.ndarray | None = None,
                accel_variance: float = 0.0, quaternion_wxyz: np.ndarray | None = None,
                attitude_variance: float = 0.0) -> np.ndarray:
    """The /imu vector (37): orientation (x, y, z, w) + cov, angular velocity + cov, linear acceleration + cov."""
    out = np.zeros(IMU_SIZE)
    out[IMU_ORIENTATION_XYZW] = (0.0, 0.0, 0.0, 1.0)
    for values, variance, value_slice, covariance_slice in (
        (quaternion_wxyz, attitude_variance, IMU_ORIENTATION_XYZW, IMU_ORIENTATION_COVARIANCE),
        (gyro, gyro_variance, IMU_ANGULAR_VELOCITY, IMU_ANGULAR_VELOCITY_COVARIANCE),
        (accel, accel_variance, IMU_LINEAR_ACCELERATION, IMU_LINEAR_ACCELERATION_COVARIANCE),
    ):
        if values is None:
            out[covariance_slice.start] = NOT_PROVIDED
            continue
        if value_slice == IMU_ORIENTATION_XYZW:
            out[value_slice] = (values[1], values[2], values[3], values[0])
        else:
            out[value_slice] = values
        out[covariance_slice] = _covariance([variance] * 3)
    return out


def position_message(position: np.ndarray, variance: float) -> np.ndarray:
    """The /position vector (43): position, orientation (unmeasured), 6x6 covariance."""
    out = np.zeros(POSE_SIZE)
    out[POSE_POSITION] = position
    out[POSE_ORIENTATION_XYZW] = (0.0, 0.0, 0.0, 1.0)
    out[POSE_COVARIANCE] = _covariance([variance] * 3 + [UNMEASURED_VARIANCE] * 3)
    return out


def velocity_message(body_velocity: np.ndarray, variance: float) -> np.ndarray:
    """The /velocity vector (42): linear (body frame), angular (unmeasured), 6x6 covariance."""
    out = np.zeros(TWIST_SIZE)
    out[TWIST_LINEAR] = body_velocity
    out[TWIST_COVARIANCE] = _covariance([variance] * 3 + [UNMEASURED_VARIANCE] * 3)
    return out


@pytest.fixture(scope="session")
def messages() -> SimpleNamespace:
    """The builders: ``messages.imu_message``, ``messages.position_message``, ``messages.velocity_message``.

    (Not ``sys.modules[__name__]``: without importlib mode every conftest.py is module ``conftest``.)
    """
    return SimpleNamespace(imu_message=imu_message, position_message=position_message,
                           velocity_message=velocity_message)
