"""Sensor models: IMU (gyro, accelerometer), AHRS attitude, position fixes, body velocity.

Each sensor samples at its own rate (a whole number of steps), draws its noise from its own named
random stream, and reports the std it used. Noise is drawn only when a sensor is due, so the
ROS-free loop and the node graph consume identical streams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from ea_model.dynamics import specific_force
from ea_model.measurements import AttitudeSample, ImuSample, Measurement, PositionSample, VelocitySample
from ea_model.params import VehicleParams
from ea_model.randomness import stream
from ea_model.rotations import quat_exp, quat_multiply, quat_normalize
from ea_model.state import POS, QUAT, RATE, VEL

from ea_sim.config import SensorsConfig, in_windows, steps_per_sample


@dataclass
class SensorSuite:
    """Sensor configuration, sample periods, random streams and bias states."""

    config: SensorsConfig
    dt: float
    periods: dict[str, int]
    rngs: dict[str, np.random.Generator]
    outages: dict[str, tuple[tuple[float, float], ...]]
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))


def make_sensor_suite(config: SensorsConfig, dt: float, seed: int) -> SensorSuite:
    """Validate rates against dt and open one random stream per noise source."""
    periods = {
        "imu": steps_per_sample(config.imu.rate_hz, dt, "sensors.imu.rate_hz"),
        "attitude": steps_per_sample(config.attitude.rate_hz, dt, "sensors.attitude.rate_hz"),
        "position": steps_per_sample(config.position.rate_hz, dt, "sensors.position.rate_hz"),
        "velocity": steps_per_sample(config.velocity.rate_hz, dt, "sensors.velocity.rate_hz"),
    }
    names = ("gyro", "accel", "gyro_bias", "accel_bias", "attitude", "position", "velocity")
    rngs = {name: stream(seed, "sensor." + name) for name in names}
    return SensorSuite(config, dt, periods, rngs, config.outage_windows())


def _due(suite: SensorSuite, name: str, step: int) -> bool:
    return step % suite.periods[name] == 0 and not in_windows(step * suite.dt, suite.outages[name])


def sample_sensors(
    suite: SensorSuite, step: int, x: np.ndarray, u_act: np.ndarray, params: VehicleParams
) -> list[Measurement]:
    """The samples taken at step ``step`` (time step·dt) of true state x with delivered wrench u_act."""
    cfg = suite.config
    time = step * suite.dt
    samples: list[Measurement] = []
    imu = cfg.imu
    if _due(suite, "imu", step) and (imu.gyro_enabled or imu.accel_enabled):
        imu_dt = suite.periods["imu"] * suite.dt
        gyro = accel = None
        if imu.gyro_enabled:
            if imu.gyro_bias_walk > 0.0:
                suite.gyro_bias = suite.gyro_bias + imu.gyro_bias_walk * math.sqrt(imu_dt) * suite.rngs[
                    "gyro_bias"
                ].standard_normal(3)
            gyro = x[RATE] + suite.gyro_bias + imu.gyro_std * suite.rngs["gyro"].standard_normal(3)
        if imu.accel_enabled:
            if imu.accel_bias_walk > 0.0:
                suite.accel_bias = suite.accel_bias + imu.accel_bias_walk * math.sqrt(imu_dt) * suite.rngs[
                    "accel_bias"
                ].standard_normal(3)
            accel = (
                specific_force(x, u_act, params)
                + suite.accel_bias
                + imu.accel_std * suite.rngs["accel"].standard_normal(3)
            )
        samples.append(ImuSample(time, gyro, imu.gyro_std, accel, imu.accel_std))
    if cfg.attitude.enabled and _due(suite, "attitude", step):
        noise = cfg.attitude.noise_std * suite.rngs["attitude"].standard_normal(3)
        quaternion = quat_normalize(quat_multiply(x[QUAT], quat_exp(noise)))
        samples.append(AttitudeSample(time, quaternion, cfg.attitude.noise_std))
    if cfg.position.enabled and _due(suite, "position", step):
        noise = cfg.position.noise_std * suite.rngs["position"].standard_normal(3)
        samples.append(PositionSample(time, x[POS] + noise, cfg.position.noise_std))
    if cfg.velocity.enabled and _due(suite, "velocity", step):
        noise = cfg.velocity.noise_std * suite.rngs["velocity"].standard_normal(3)
        samples.append(VelocitySample(time, x[VEL] + noise, cfg.velocity.noise_std))
    return samples
