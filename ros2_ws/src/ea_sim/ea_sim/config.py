"""Plant and sensor parameters (sections ``sim`` and ``sensors.*`` of config/*.yaml)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ea_model.config import ConfigError, from_params, spec

from ea_sim.faults import FAULTS_HELP, parse_faults


@dataclass(frozen=True)
class PlantConfig:
    """Run length, process disturbance and start-up error of the simulated vehicle."""

    duration_s: float = spec(20.0, "simulated flight time [s]", minimum=0.0, exclusive_minimum=True)
    process_noise_std: tuple[float, ...] = spec(
        (1.0e-6, 1.0e-4, 1.0e-6, 1.0e-4),
        "per-step std of the true-state disturbance for (position, velocity, attitude, rates)",
        minimum=0.0, length=4,
    )
    initial_error_std: tuple[float, ...] = spec(
        (0.05, 0.02, 0.005, 0.005),
        "std of the true start about the nominal start for (position, velocity, attitude, rates)",
        minimum=0.0, length=4,
    )
    divergence_bound_m: float = spec(
        10.0, "stop the run when the true or perceived position error exceeds this [m]",
        minimum=0.0, exclusive_minimum=True,
    )
    faults: str = spec("", FAULTS_HELP)

    def __post_init__(self) -> None:
        parse_faults(self.faults, "sim.faults")  # ConfigError naming the field, value and syntax

    def fault_schedule(self):
        """The parsed faults (ea_sim.faults.FaultSchedule)."""
        from ea_sim.faults import FaultSchedule

        return FaultSchedule(parse_faults(self.faults, "sim.faults"))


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


def in_windows(time: float, windows: tuple[tuple[float, float], ...]) -> bool:
    """True when ``time`` lies in [start, end) of a window."""
    return any(start <= time < end for start, end in windows)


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
    def gyro_std(self) -> float:
        """Per-sample gyro std [rad/s]."""
        return self.gyro_noise_density * math.sqrt(self.rate_hz)

    @property
    def accel_std(self) -> float:
        """Per-sample accelerometer std [m/s^2]."""
        return self.accel_noise_density * math.sqrt(self.rate_hz)


@dataclass(frozen=True)
class AttitudeSensorConfig:
    """AHRS attitude: body-frame rotation-vector noise of std ``noise_std`` per axis."""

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

    imu: ImuConfig
    attitude: AttitudeSensorConfig
    position: PositionSensorConfig
    velocity: VelocitySensorConfig

    def outage_windows(self) -> dict[str, tuple[tuple[float, float], ...]]:
        """Parsed outage windows per sensor (validated)."""
        return {
            name: parse_windows(getattr(self, name).outages, f"sensors.{name}.outages")
            for name in ("imu", "attitude", "position", "velocity")
        }


def sensors_config_from_params(flat: Mapping[str, Any], source: str = "parameters") -> SensorsConfig:
    """Build the sensor set from flat dotted parameters (``sensors.imu.rate_hz``, ...)."""
    return SensorsConfig(
        imu=from_params(ImuConfig, flat, "sensors.imu.", source),
        attitude=from_params(AttitudeSensorConfig, flat, "sensors.attitude.", source),
        position=from_params(PositionSensorConfig, flat, "sensors.position.", source),
        velocity=from_params(VelocitySensorConfig, flat, "sensors.velocity.", source),
    )


def steps_per_sample(rate_hz: float, dt: float, name: str) -> int:
    """The sample period in steps; the rate must divide the step rate 1/dt exactly."""
    ratio = 1.0 / (rate_hz * dt)
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-6 * ratio:
        raise ConfigError(
            f"parameter '{name}' = {rate_hz!r} Hz: the sample period must be a whole number of steps "
            f"of dt = {dt} s (allowed: 1/(n dt) for n = 1, 2, ..., at most {1.0 / dt:g} Hz)"
        )
    return steps
