"""Plant and sensor models against physics and statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_model.config import ConfigError
from ea_model.dynamics import specific_force
from ea_model.measurements import AttitudeSample, ImuSample, PositionSample, VelocitySample
from ea_model.params import VehicleParams
from ea_model.randomness import stream
from ea_model.rotations import quat_conjugate, quat_log, quat_multiply
from ea_model.state import POS, QUAT, RATE, VEL, hover_state
from ea_sim.config import (
    AttitudeSensorConfig,
    ImuConfig,
    PlantConfig,
    PositionSensorConfig,
    SensorsConfig,
    VelocitySensorConfig,
    steps_per_sample,
)
from ea_sim.plant import plant_init, plant_step
from ea_sim.sensors import make_sensor_suite, sample_sensors

PARAMS = VehicleParams()
QUIET = PlantConfig(process_noise_std=(0.0, 0.0, 0.0, 0.0), initial_error_std=(0.0, 0.0, 0.0, 0.0))


def test_noise_free_hover_is_an_equilibrium() -> None:
    x0 = hover_state(np.array([1.0, 2.0, 3.0]), yaw=0.4)
    hover = np.array([PARAMS.hover_thrust, 0.0, 0.0, 0.0])
    state = plant_init(x0, hover, QUIET, stream(0, "x"))
    for _ in range(2000):
        state = plant_step(state, hover, 0.001, PARAMS, QUIET, stream(0, "y"))
    np.testing.assert_allclose(state.x, x0, atol=1e-12)
    assert state.time == pytest.approx(2.0)


def test_plant_saturates_commands_at_rotor_limits() -> None:
    state = plant_init(hover_state(), np.zeros(4), QUIET, stream(0, "x"))
    for _ in range(200):  # 40 time constants: the lag has converged
        state = plant_step(state, np.array([1e3, 0, 0, 0]), 0.001, PARAMS, QUIET, stream(0, "y"))
    assert state.u_act[0] == pytest.approx(4 * PARAMS.max_rotor_thrust, rel=1e-9)


def test_process_disturbance_has_the_configured_spread() -> None:
    config = PlantConfig(process_noise_std=(0.0, 1e-3, 0.0, 0.0), initial_error_std=(0.0, 0.0, 0.0, 0.0))
    rng = stream(1, "process")
    hover = np.array([PARAMS.hover_thrust, 0.0, 0.0, 0.0])
    start = plant_init(hover_state(), hover, config, stream(1, "init"))
    increments = []
    for _ in range(4000):
        after = plant_step(start, hover, 0.001, PARAMS, config, rng)
        increments.append(after.x[VEL] - start.x[VEL])
    std = np.std(np.array(increments), axis=0)
    # 4000 samples: the sample std is within ~3 % of 1e-3 at 3 sigma
    np.testing.assert_allclose(std, 1e-3, rtol=0.035)


def _suite(**overrides: object) -> tuple[SensorsConfig, object]:
    config = SensorsConfig(
        imu=ImuConfig(), attitude=AttitudeSensorConfig(), position=PositionSensorConfig(),
        velocity=VelocitySensorConfig(enabled=True),
    )
    return config, make_sensor_suite(config, 0.001, seed=7)


def test_sensor_schedule_and_noise_levels() -> None:
    _config, suite = _suite()
    x = hover_state(np.array([0.5, -1.0, 2.0]))
    x[VEL] = [1.0, 0.0, 0.0]
    x[RATE] = [0.1, 0.2, -0.1]
    u = np.array([PARAMS.hover_thrust, 0.0, 0.0, 0.0])
    gyro, accel, attitude, position, velocity = [], [], [], [], []
    for k in range(5000):
        for sample in sample_sensors(suite, k, x, u, PARAMS):
            assert sample.time == pytest.approx(k * 0.001)
            if isinstance(sample, ImuSample):
                gyro.append(sample.gyro - x[RATE])
                accel.append(sample.accel - specific_force(x, u, PARAMS))
            elif isinstance(sample, AttitudeSample):
                attitude.append(quat_log(quat_multiply(quat_conjugate(x[QUAT]), sample.quaternion)))
            elif isinstance(sample, PositionSample):
                position.append(sample.position - x[POS])
            elif isinstance(sample, VelocitySample):
                velocity.append(sample.velocity - x[VEL])
    assert len(gyro) == 5000 and len(attitude) == 5000 and len(velocity) == 5000
    assert len(position) == 50  # 10 Hz
    # sigma_sample = density * sqrt(rate): 0.001 * sqrt(1000) rad/s and 0.002 * sqrt(1000) m/s^2
    np.testing.assert_allclose(np.std(gyro, axis=0), 0.001 * math.sqrt(1000), rtol=0.05)
    np.testing.assert_allclose(np.std(accel, axis=0), 0.002 * math.sqrt(1000), rtol=0.05)
    np.testing.assert_allclose(np.std(attitude, axis=0), 0.001, rtol=0.05)
    np.testing.assert_allclose(np.std(velocity, axis=0), 0.01, rtol=0.05)
    assert np.all(np.abs(np.mean(gyro, axis=0)) < 4 * 0.0316 / math.sqrt(5000))


def test_accelerometer_reads_specific_force_not_gravity() -> None:
    config = SensorsConfig(
        imu=ImuConfig(gyro_noise_density=0.0, accel_noise_density=0.0),
        attitude=AttitudeSensorConfig(enabled=False), position=PositionSensorConfig(enabled=False),
        velocity=VelocitySensorConfig(),
    )
    suite = make_sensor_suite(config, 0.001, seed=0)
    (imu,) = sample_sensors(suite, 0, hover_state(), np.array([PARAMS.hover_thrust, 0, 0, 0]), PARAMS)
    np.testing.assert_allclose(imu.accel, [0.0, 0.0, PARAMS.gravity], atol=1e-12)  # at rest: +g up
    (imu,) = sample_sensors(suite, 1, hover_state(), np.zeros(4), PARAMS)
    np.testing.assert_allclose(imu.accel, 0.0, atol=1e-15)  # free fall: weightless


def test_same_seed_same_samples_and_different_seed_differs() -> None:
    _, first = _suite()
    _, second = _suite()
    x = hover_state()
    u = np.array([PARAMS.hover_thrust, 0, 0, 0])
    a = [s for k in range(200) for s in sample_sensors(first, k, x, u, PARAMS)]
    b = [s for k in range(200) for s in sample_sensors(second, k, x, u, PARAMS)]
    for sa, sb in zip(a, b, strict=True):
        for name in ("gyro", "accel", "quaternion", "position", "velocity"):
            if hasattr(sa, name):
                np.testing.assert_array_equal(getattr(sa, name), getattr(sb, name))
    config = first.config
    other = make_sensor_suite(config, 0.001, seed=8)
    c = sample_sensors(other, 0, x, u, PARAMS)
    assert not np.array_equal(c[0].gyro, a[0].gyro)


def test_sample_rate_must_divide_the_step_rate() -> None:
    assert steps_per_sample(10.0, 0.001, "sensors.position.rate_hz") == 100
    with pytest.raises(ConfigError, match=r"sensors\.position\.rate_hz.*3000"):
        steps_per_sample(3000.0, 0.001, "sensors.position.rate_hz")
    with pytest.raises(ConfigError, match="whole number of steps"):
        steps_per_sample(300.0, 0.001, "sensors.position.rate_hz")


def test_outage_windows_silence_a_sensor_and_bad_windows_are_refused() -> None:
    config = SensorsConfig(
        imu=ImuConfig(), attitude=AttitudeSensorConfig(),
        position=PositionSensorConfig(outages="0.2:0.5, 0.8:0.9"), velocity=VelocitySensorConfig(),
    )
    suite = make_sensor_suite(config, 0.001, seed=0)
    x, u = hover_state(), np.array([PARAMS.hover_thrust, 0, 0, 0])
    fix_times = [round(s.time, 3) for k in range(1000) for s in sample_sensors(suite, k, x, u, PARAMS)
                 if isinstance(s, PositionSample)]
    assert fix_times == [0.0, 0.1, 0.5, 0.6, 0.7, 0.9]
    bad = SensorsConfig(imu=ImuConfig(), attitude=AttitudeSensorConfig(outages="3:1"),
                        position=PositionSensorConfig(), velocity=VelocitySensorConfig())
    with pytest.raises(ConfigError, match=r"sensors\.attitude\.outages.*'3:1'"):
        make_sensor_suite(bad, 0.001, seed=0)
