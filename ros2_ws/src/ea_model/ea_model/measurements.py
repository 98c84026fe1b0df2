"""Sensor samples as they travel from the plant to the estimator (and over /imu, /position, ...).

Each sample carries its stamp and the noise standard deviation the sensor model used, which is
what the estimator needs for R (and what the ROS messages carry as covariance). A quantity that
the sensor set does not provide is ``None`` (on /imu: covariance[0] = -1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImuSample:
    """Gyro omega^B [rad/s] and accelerometer specific force f^B/m [m/s^2], body frame."""

    time: float
    gyro: np.ndarray | None
    gyro_std: float
    accel: np.ndarray | None
    accel_std: float


@dataclass(frozen=True)
class AttitudeSample:
    """AHRS attitude: unit quaternion (w, x, y, z) body to world, per-axis std [rad]."""

    time: float
    quaternion: np.ndarray
    std: float


@dataclass(frozen=True)
class PositionSample:
    """Position fix xi^I [m] in `world`, per-axis std [m]."""

    time: float
    position: np.ndarray
    std: float


@dataclass(frozen=True)
class VelocitySample:
    """Body-velocity measurement v^B [m/s] in `base_link`, per-axis std [m/s]."""

    time: float
    velocity: np.ndarray
    std: float


Measurement = ImuSample | AttitudeSample | PositionSample | VelocitySample
