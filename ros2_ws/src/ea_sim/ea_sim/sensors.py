"""Sensor models: IMU (gyro, accelerometer), AHRS attitude, position fixes, body velocity.

Each sensor samples at its own rate (a whole number of steps), draws its noise from its own named
random stream, and reports the std it used. Noise is drawn only when a sensor is due, so the
ROS-free loop and the node graph consume identical streams. The fault schedule (``sim.faults``,
:mod:`ea_sim.faults`) is applied here too — dropouts, outliers, noise scaling and delays — so the
core loop and the graph see identical samples under faults. A delayed sample keeps its true
stamp (``time``) and is returned at the step it is delivered.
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
from ea_sim.faults import FaultSchedule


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
    faults: FaultSchedule = field(default_factory=FaultSchedule)
    pending: dict[int, list[Measurement]] = field(default_factory=dict)  # delivery step -> late samples


def make_sensor_suite(
    config: SensorsConfig, dt: float, seed: int, faults: FaultSchedule | None = None
) -> SensorSuite:
    """Validate rates (and fault delays) against dt and open one random stream per noise source."""
    periods = {
        "imu": steps_per_sample(config.imu.rate_hz, dt, "sensors.imu.rate_hz"),
        "attitude": steps_per_sample(config.attitude.rate_hz, dt, "sensors.attitude.rate_hz"),
        "position": steps_per_sample(config.position.rate_hz, dt, "sensors.position.rate_hz"),
        "velocity": steps_per_sample(config.velocity.rate_hz, dt, "sensors.velocity.rate_hz"),
    }
    names = ("gyro", "accel", "gyro_bias", "accel_bias", "attitude", "position", "velocity")
    rngs = {name: stream(seed, "sensor." + name) for name in names}
    rngs["fault.position_outlier"] = stream(seed, "fault.position_outlier")  # only drawn inside outlier windows
    faults = faults or FaultSchedule()
    for fault in faults.faults:
        if fault.kind == "sensor_delay":
            faults.delay(fault.sensor, fault.start_s, dt)  # ConfigError unless a whole number of steps
    return SensorSuite(config, dt, periods, rngs, config.outage_windows(), faults=faults)


def _due(suite: SensorSuite, name: str, step: int) -> bool:
    time = step * suite.dt
    return (step % suite.periods[name] == 0 and not in_windows(time, suite.outages[name])
            and not suite.faults.dropped(name, time))


def _deliver(suite: SensorSuite, samples: list[Measurement], sensor: str, step: int, sample: Measurement) -> None:
    """Append ``sample`` now, or hold it for a sensor_delay fault."""
    delay = suite.faults.delay(sensor, step * suite.dt, suite.dt) if suite.faults.faults else 0
    if delay:
        suite.pending.setdefault(step + delay, []).append(sample)
    else:
        samples.append(sample)


def sample_sensors(
    suite: SensorSuite, step: int, x: np.ndarray, u_act: np.ndarray, params: VehicleParams
) -> list[Measurement]:
    """The samples taken at step ``step`` (time step·dt) of true state x with delivered wrench u_act."""
    cfg = suite.config
    time = step * suite.dt
    samples: list[Measurement] = []
    scale = suite.faults.noise_factor(time) if suite.faults.faults else 1.0  # noise_scale: σ reported stays nominal
    imu = cfg.imu
    if _due(suite, "imu", step) and (imu.gyro_enabled or imu.accel_enabled):
        imu_dt = suite.periods["imu"] * suite.dt
        gyro = accel = None
        if imu.gyro_enabled:
            if imu.gyro_bias_walk > 0.0:
                suite.gyro_bias = suite.gyro_bias + imu.gyro_bias_walk * math.sqrt(imu_dt) * suite.rngs[
                    "gyro_bias"
                ].standard_normal(3)
            gyro = x[RATE] + suite.gyro_bias + scale * imu.gyro_std * suite.rngs["gyro"].standard_normal(3)
        if imu.accel_enabled:
            if imu.accel_bias_walk > 0.0:
                suite.accel_bias = suite.accel_bias + imu.accel_bias_walk * math.sqrt(imu_dt) * suite.rngs[
                    "accel_bias"
                ].standard_normal(3)
            accel = (
                specific_force(x, u_act, params)
                + suite.accel_bias
                + scale * imu.accel_std * suite.rngs["accel"].standard_normal(3)
            )
        _deliver(suite, samples, "imu", step, ImuSample(time, gyro, imu.gyro_std, accel, imu.accel_std))
    if cfg.attitude.enabled and _due(suite, "attitude", step):
        noise = scale * cfg.attitude.noise_std * suite.rngs["attitude"].standard_normal(3)
        quaternion = quat_normalize(quat_multiply(x[QUAT], quat_exp(noise)))
        _deliver(suite, samples, "attitude", step, AttitudeSample(time, quaternion, cfg.attitude.noise_std))
    if cfg.position.enabled and _due(suite, "position", step):
        noise = scale * cfg.position.noise_std * suite.rngs["position"].standard_normal(3)
        spike = suite.faults.outlier_metres(time) if suite.faults.faults else 0.0
        if spike:
            direction = suite.rngs["fault.position_outlier"].standard_normal(3)
            noise = noise + spike * direction / np.linalg.norm(direction)
        _deliver(suite, samples, "position", step, PositionSample(time, x[POS] + noise, cfg.position.noise_std))
    if cfg.velocity.enabled and _due(suite, "velocity", step):
        noise = scale * cfg.velocity.noise_std * suite.rngs["velocity"].standard_normal(3)
        _deliver(suite, samples, "velocity", step, VelocitySample(time, x[VEL] + noise, cfg.velocity.noise_std))
    if suite.pending:
        samples.extend(suite.pending.pop(step, ()))  # late samples, with their true (older) stamps
    return samples
