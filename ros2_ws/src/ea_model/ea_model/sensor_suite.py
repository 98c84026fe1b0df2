"""The sensor suite (schema section ``sensors.``): which sensors exist, their rates, outages and noise.

Shared by the simulated sensors (``ea_sim``, which draw the samples) and the estimator (which must
know which samples a step holds, see :mod:`ea_model.sensor_schedule`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from ea_model.config import ConfigError, section, spec

# sensor_msgs/Imu: orientation (x, y, z, w), orientation_covariance (9), angular_velocity, its covariance (9),
# linear_acceleration, its covariance (9). A covariance[0] of -1 marks a quantity not provided (REP-145).
IMU_ORIENTATION_XYZW = slice(0, 4)
IMU_ORIENTATION_COVARIANCE = slice(4, 13)
IMU_ANGULAR_VELOCITY = slice(13, 16)
IMU_ANGULAR_VELOCITY_COVARIANCE = slice(16, 25)
IMU_LINEAR_ACCELERATION = slice(25, 28)
IMU_LINEAR_ACCELERATION_COVARIANCE = slice(28, 37)
IMU_SIZE = 37

# geometry_msgs/PoseWithCovarianceStamped: position, orientation (x, y, z, w), covariance (6x6)
POSE_POSITION = slice(0, 3)
POSE_ORIENTATION_XYZW = slice(3, 7)
POSE_COVARIANCE = slice(7, 43)
POSE_SIZE = 43

# geometry_msgs/TwistWithCovarianceStamped: linear, angular, covariance (6x6)
TWIST_LINEAR = slice(0, 3)
TWIST_ANGULAR = slice(3, 6)
TWIST_COVARIANCE = slice(6, 42)
TWIST_SIZE = 42


NOT_PROVIDED = -1.0
"""REP-145: a covariance whose first element is -1 marks the quantity as not provided."""


class Sensor(StrEnum):
    """The simulated sensors (one noise source each; the IMU carries gyro and accelerometer)."""

    IMU = "imu"
    ATTITUDE = "attitude"
    POSITION = "position"
    VELOCITY = "velocity"


OUTAGES_HELP = "outage windows 'start:end[,start:end...]' in seconds ('' = none); no samples inside"


def parse_windows(text: str, name: str = "outages") -> tuple[tuple[float, float], ...]:
    """'2:4,10.5:12' → ((2, 4), (10.5, 12)); each window needs 0 <= start < end."""
    windows = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            start, end = (float(v) for v in part.split(":"))
        except ValueError:
            raise ConfigError(f"parameter '{name}' = {text!r}: '{part}' is not 'start:end' in seconds") from None
        if not (0.0 <= start < end and math.isfinite(end)):
            raise ConfigError(f"parameter '{name}' = {text!r}: window '{part}' needs 0 <= start < end")
        windows.append((start, end))
    return tuple(windows)


@dataclass(frozen=True)
class ImuConfig:
    """Gyro and accelerometer; white noise sigma_sample = density sqrt(rate), optional bias walk."""

    rate_hz: float = spec(1000.0, "IMU sample rate [Hz]", minimum=0.0, exclusive_minimum=True)
    outages: str = spec("", OUTAGES_HELP)
    gyro_enabled: bool = spec(True, "the IMU provides angular rates")
    accel_enabled: bool = spec(True, "the IMU provides specific force")
    gyro_noise_density: float = spec(0.001, "gyro noise density [rad/s/sqrt(Hz)]", minimum=0.0)
    accel_noise_density: float = spec(0.002, "accelerometer noise density [m/s^2/sqrt(Hz)]", minimum=0.0)
    gyro_bias_walk: float = spec(0.0, "gyro bias random walk [rad/s^2/sqrt(Hz)]", minimum=0.0)
    accel_bias_walk: float = spec(0.0, "accelerometer bias random walk [m/s^3/sqrt(Hz)]", minimum=0.0)

    @property
    def enabled(self) -> bool:
        """The IMU takes samples at all (gyro or accelerometer)."""
        return self.gyro_enabled or self.accel_enabled

    @property
    def gyro_std(self) -> float:
        """Per-sample gyro std [rad/s]."""
        return self.gyro_noise_density * math.sqrt(self.rate_hz)

    @property
    def accel_std(self) -> float:
        """Per-sample accelerometer std [m/s^2]."""
        return self.accel_noise_density * math.sqrt(self.rate_hz)


@dataclass(frozen=True)
class AttitudeSensorConfig:
    """AHRS attitude: body-frame rotation-vector noise of std ``noise_std`` per axis (carried on /imu)."""

    enabled: bool = spec(True, "the AHRS attitude is measured")
    rate_hz: float = spec(1000.0, "attitude sample rate [Hz]", minimum=0.0, exclusive_minimum=True)
    outages: str = spec("", OUTAGES_HELP)
    noise_std: float = spec(0.001, "attitude noise std per axis [rad]", minimum=0.0, exclusive_minimum=True)


@dataclass(frozen=True)
class PositionSensorConfig:
    """Position fixes in `world`."""

    enabled: bool = spec(True, "position fixes are available")
    rate_hz: float = spec(10.0, "fix rate [Hz]", minimum=0.0, exclusive_minimum=True)
    outages: str = spec("", OUTAGES_HELP)
    noise_std: float = spec(1.5, "fix std per axis [m]", minimum=0.0, exclusive_minimum=True)


@dataclass(frozen=True)
class VelocitySensorConfig:
    """Body-velocity measurements in `base_link` (off in paper_text, on in paper_code)."""

    enabled: bool = spec(False, "body velocity is measured")
    rate_hz: float = spec(1000.0, "velocity sample rate [Hz]", minimum=0.0, exclusive_minimum=True)
    outages: str = spec("", OUTAGES_HELP)
    noise_std: float = spec(0.01, "velocity std per axis [m/s]", minimum=0.0, exclusive_minimum=True)


@dataclass(frozen=True)
class SensorsConfig:
    """All sensor models of the plant."""

    imu: ImuConfig = section(ImuConfig, "imu.")
    attitude: AttitudeSensorConfig = section(AttitudeSensorConfig, "attitude.")
    position: PositionSensorConfig = section(PositionSensorConfig, "position.")
    velocity: VelocitySensorConfig = section(VelocitySensorConfig, "velocity.")

    def outage_windows(self) -> dict[Sensor, tuple[tuple[float, float], ...]]:
        """Parsed outage windows per sensor (validated)."""
        return {sensor: parse_windows(getattr(self, sensor.value).outages, f"sensors.{sensor.value}.outages")
                for sensor in Sensor}

    def enabled(self, sensor: Sensor) -> bool:
        """The sensor takes samples at all."""
        return bool(getattr(self, sensor.value).enabled)

    def rate_hz(self, sensor: Sensor) -> float:
        """The sample rate of ``sensor`` [Hz]."""
        return float(getattr(self, sensor.value).rate_hz)


