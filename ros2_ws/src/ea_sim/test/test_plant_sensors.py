"""Plant, sensor and simulator models against physics and statistics.

Samples are read from the message-shaped vectors the suite writes (``ea_model.sensor_suite`` layouts: quaternions
x, y, z, w as in ROS; a covariance[0] of -1 marks a quantity not provided).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_model.config import ConfigError
from ea_model.dynamics import specific_force
from ea_model.mixer import WRENCH_THRUST, WRENCH_TORQUE
from ea_model.params import VehicleParams
from ea_model.randomness import stream
from ea_model.rotations import quat_conjugate, quat_log, quat_multiply
from ea_model.sensor_schedule import sensor_schedule
from ea_model.sensor_suite import (
    IMU_ANGULAR_VELOCITY,
    IMU_ANGULAR_VELOCITY_COVARIANCE,
    IMU_LINEAR_ACCELERATION,
    IMU_LINEAR_ACCELERATION_COVARIANCE,
    IMU_ORIENTATION_COVARIANCE,
    IMU_ORIENTATION_XYZW,
    POSE_COVARIANCE,
    POSE_POSITION,
    TWIST_COVARIANCE,
    TWIST_LINEAR,
    AttitudeSensorConfig,
    ImuConfig,
    PositionSensorConfig,
    SensorsConfig,
    VelocitySensorConfig,
)
from ea_model.settings import InitialConditions
from ea_model.state import (
    ODOM_ANGULAR,
    ODOM_LINEAR,
    ODOM_ORIENTATION_XYZW,
    ODOM_POSE_COVARIANCE,
    ODOM_POSITION,
    ODOM_TWIST_COVARIANCE,
    POS,
    QUAT,
    RATE,
    VEL,
    difference,
    hover_state,
    make_state,
)
from ea_model.timing import steps_per_sample
from ea_sim.config import PlantConfig
from ea_sim.plant import Plant
from ea_sim.sensors import SensorFrame, SensorSuite
from ea_sim.simulator import Simulator

PARAMS = VehicleParams()
DT = 0.001
QUIET = PlantConfig(process_noise_std=(0.0, 0.0, 0.0, 0.0), initial_error_std=(0.0, 0.0, 0.0, 0.0))
HOVER = np.array([PARAMS.hover_thrust, 0.0, 0.0, 0.0])


def wxyz(xyzw: np.ndarray) -> np.ndarray:
    """A message quaternion (x, y, z, w) in the model's order (w, x, y, z)."""
    return np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]])


def block(vector: np.ndarray, covariance: slice, n: int = 3) -> np.ndarray:
    """The leading n x n block of a row-major message covariance."""
    size = round(math.sqrt(covariance.stop - covariance.start))
    return vector[covariance].reshape(size, size)[:n, :n]


def make_suite(config: SensorsConfig, steps: int, seed: int, faults: str = "") -> SensorSuite:
    return SensorSuite(config, sensor_schedule(config, faults, DT, steps), PARAMS, seed)


# ---------------------------------------------------------------------------- plant


def test_noise_free_hover_is_an_equilibrium() -> None:
    x0 = hover_state(np.array([1.0, 2.0, 3.0]), yaw=0.4)
    plant = Plant(x0, HOVER, PARAMS, QUIET, DT, seed=0)
    for _ in range(2000):
        plant.step(HOVER)
    np.testing.assert_allclose(plant.x, x0, atol=1e-12)
    np.testing.assert_allclose(plant.u_act, HOVER, atol=1e-12)
    assert plant.time == pytest.approx(2.0)


def test_plant_saturates_commands_at_rotor_limits() -> None:
    plant = Plant(hover_state(), np.zeros(4), PARAMS, QUIET, DT, seed=0)
    for _ in range(200):  # 40 time constants: the lag has converged
        plant.step(np.array([1e3, 0, 0, 0]))
    assert plant.u_act[0] == pytest.approx(4 * PARAMS.max_rotor_thrust, rel=1e-9)


def test_plant_starts_at_the_nominal_state_plus_the_seeded_initial_error() -> None:
    """x0 = x_nominal ⊕ e, e = z · std per group, z the first 12 draws of stream(seed, 'plant.initial')."""
    config = PlantConfig(initial_error_std=(0.05, 0.02, 0.005, 0.005))
    x_nominal = make_state(np.array([0.5, -1.0, 2.0]), np.array([1.0, 0.2, 0.0]),
                           np.array([0.9, 0.1, -0.2, 0.3]), np.array([0.1, 0.0, -0.1]))
    draws = stream(11, "plant.initial").standard_normal(12)
    plant = Plant(x_nominal, HOVER, PARAMS, config, DT, seed=11)
    np.testing.assert_allclose(difference(plant.x, x_nominal), draws * np.repeat(config.initial_error_std, 3),
                               rtol=1e-9, atol=1e-15)
    np.testing.assert_array_equal(plant.u_act, HOVER)


def test_process_disturbance_has_the_configured_spread() -> None:
    config = PlantConfig(process_noise_std=(0.0, 1e-3, 0.0, 0.0), initial_error_std=(0.0, 0.0, 0.0, 0.0))
    start = hover_state()
    plant = Plant(start, HOVER, PARAMS, config, DT, seed=1)
    increments = []
    for _ in range(4000):
        plant.x[:] = start  # one step from the same (equilibrium) start each time: the increment is w
        plant.u_act[:] = HOVER
        plant.step(HOVER)
        increments.append(plant.x[VEL] - start[VEL])
        np.testing.assert_allclose(plant.x[POS], start[POS], atol=1e-15)  # only the velocity group is disturbed
    std = np.std(np.array(increments), axis=0)
    # 4000 samples: the sample std is within ~3 % of 1e-3 at 3 sigma
    np.testing.assert_allclose(std, 1e-3, rtol=0.035)


# ---------------------------------------------------------------------------- sensors


def _suite_with_velocity(steps: int, seed: int = 7) -> SensorSuite:
    config = SensorsConfig(
        imu=ImuConfig(), attitude=AttitudeSensorConfig(), position=PositionSensorConfig(),
        velocity=VelocitySensorConfig(enabled=True),
    )
    return make_suite(config, steps, seed)


def test_sensor_schedule_noise_levels_and_reported_covariances() -> None:
    steps = 5000
    suite = _suite_with_velocity(steps)
    x = hover_state(np.array([0.5, -1.0, 2.0]))
    x[VEL] = [1.0, 0.0, 0.0]
    x[RATE] = [0.1, 0.2, -0.1]
    u = HOVER
    imu_config = ImuConfig()
    gyro, accel, attitude, position, velocity = [], [], [], [], []
    for k in range(steps):
        frame = suite.sample(k, x, u)
        assert frame.step == k and frame.late == []
        if frame.has_imu:
            imu = frame.imu
            gyro.append(imu[IMU_ANGULAR_VELOCITY] - x[RATE])
            accel.append(imu[IMU_LINEAR_ACCELERATION] - specific_force(x, u, PARAMS))
            measured = wxyz(imu[IMU_ORIENTATION_XYZW])
            assert measured[0] >= 0.0 and np.linalg.norm(measured) == pytest.approx(1.0, abs=1e-15)
            attitude.append(quat_log(quat_multiply(quat_conjugate(x[QUAT]), measured)))
            if k == 0:  # covariances: the nominal σ² I₃ of each quantity
                np.testing.assert_array_equal(block(imu, IMU_ANGULAR_VELOCITY_COVARIANCE),
                                              imu_config.gyro_std**2 * np.eye(3))
                np.testing.assert_array_equal(block(imu, IMU_LINEAR_ACCELERATION_COVARIANCE),
                                              imu_config.accel_std**2 * np.eye(3))
                np.testing.assert_array_equal(block(imu, IMU_ORIENTATION_COVARIANCE),
                                              AttitudeSensorConfig().noise_std**2 * np.eye(3))
        if frame.has_position:
            position.append(frame.position[POSE_POSITION] - x[POS])
            np.testing.assert_array_equal(block(frame.position, POSE_COVARIANCE),
                                          PositionSensorConfig().noise_std**2 * np.eye(3))
            assert np.all(np.diag(frame.position[POSE_COVARIANCE].reshape(6, 6))[3:] >= 1e6)  # orientation unknown
        if frame.has_velocity:
            velocity.append(frame.velocity[TWIST_LINEAR] - x[VEL])
            np.testing.assert_array_equal(block(frame.velocity, TWIST_COVARIANCE),
                                          VelocitySensorConfig().noise_std**2 * np.eye(3))
    assert len(gyro) == steps and len(attitude) == steps and len(velocity) == steps
    assert len(position) == 50  # 10 Hz
    # sigma_sample = density * sqrt(rate): 0.001 * sqrt(1000) rad/s and 0.002 * sqrt(1000) m/s^2
    np.testing.assert_allclose(np.std(gyro, axis=0), 0.001 * math.sqrt(1000), rtol=0.05)
    np.testing.assert_allclose(np.std(accel, axis=0), 0.002 * math.sqrt(1000), rtol=0.05)
    np.testing.assert_allclose(np.std(attitude, axis=0), 0.001, rtol=0.05)
    np.testing.assert_allclose(np.std(velocity, axis=0), 0.01, rtol=0.05)
    np.testing.assert_allclose(np.std(position, axis=0), 1.5, rtol=0.35)  # 50 fixes only
    assert np.all(np.abs(np.mean(gyro, axis=0)) < 4 * 0.0316 / math.sqrt(steps))


def test_accelerometer_reads_specific_force_not_gravity() -> None:
    config = SensorsConfig(
        imu=ImuConfig(gyro_noise_density=0.0, accel_noise_density=0.0),
        attitude=AttitudeSensorConfig(enabled=False), position=PositionSensorConfig(enabled=False),
        velocity=VelocitySensorConfig(),
    )
    suite = make_suite(config, 2, seed=0)
    frame = suite.sample(0, hover_state(), HOVER)
    assert frame.has_imu and not frame.has_position and not frame.has_velocity
    assert frame.imu[IMU_ORIENTATION_COVARIANCE.start] == -1.0  # attitude off: not provided (REP-145)
    np.testing.assert_allclose(frame.imu[IMU_LINEAR_ACCELERATION], [0.0, 0.0, PARAMS.gravity], atol=1e-12)  # +g up
    frame = suite.sample(1, hover_state(), np.zeros(4))
    np.testing.assert_allclose(frame.imu[IMU_LINEAR_ACCELERATION], 0.0, atol=1e-15)  # free fall: weightless


def _frames(suite: SensorSuite, steps: int, x: np.ndarray, u: np.ndarray) -> list[SensorFrame]:
    out = []
    for k in range(steps):
        frame = suite.sample(k, x, u)
        out.append(SensorFrame(frame.step, frame.imu.copy(), frame.position.copy(), frame.velocity.copy(),
                               frame.has_imu, frame.has_position, frame.has_velocity))
    return out


def test_same_seed_same_samples_and_different_seed_differs() -> None:
    x = hover_state()
    first = _frames(_suite_with_velocity(200), 200, x, HOVER)
    second = _frames(_suite_with_velocity(200), 200, x, HOVER)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a.imu, b.imu)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        assert (a.has_imu, a.has_position, a.has_velocity) == (b.has_imu, b.has_position, b.has_velocity)
    other = _frames(_suite_with_velocity(200, seed=8), 1, x, HOVER)
    assert not np.array_equal(other[0].imu[IMU_ANGULAR_VELOCITY], first[0].imu[IMU_ANGULAR_VELOCITY])


def test_gyro_noise_is_the_named_stream() -> None:
    """gyro = ω + σ z with z the draws of stream(seed, 'sensor.gyro'): the graph and the loop draw alike."""
    suite = _suite_with_velocity(10, seed=5)
    draws = stream(5, "sensor.gyro").standard_normal(30).reshape(10, 3)
    x = hover_state()
    x[RATE] = [0.3, -0.2, 0.1]
    for k in range(10):
        frame = suite.sample(k, x, HOVER)
        np.testing.assert_allclose(frame.imu[IMU_ANGULAR_VELOCITY], x[RATE] + ImuConfig().gyro_std * draws[k],
                                   rtol=1e-15, atol=1e-15)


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
    suite = make_suite(config, 1000, seed=0)
    fix_times = [round(k * DT, 3) for k in range(1000) if suite.sample(k, hover_state(), HOVER).has_position]
    assert fix_times == [0.0, 0.1, 0.5, 0.6, 0.7, 0.9]
    bad = SensorsConfig(imu=ImuConfig(), attitude=AttitudeSensorConfig(outages="3:1"),
                        position=PositionSensorConfig(), velocity=VelocitySensorConfig())
    with pytest.raises(ConfigError, match=r"sensors\.attitude\.outages.*'3:1'"):
        sensor_schedule(bad, "", DT, 10)


# ---------------------------------------------------------------------------- simulator


def test_simulator_publishes_truth_and_delivered_wrench_and_steps_the_plant() -> None:
    x0 = make_state(np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.0, 0.1]), np.array([0.9, 0.1, 0.2, -0.1]),
                    np.array([0.05, -0.02, 0.01]))
    u0 = np.array([PARAMS.hover_thrust, 1e-3, -2e-3, 5e-4])
    initial = InitialConditions(state=tuple(x0), command=tuple(u0))
    sensors = SensorsConfig()
    sim = Simulator(DT, 100, PARAMS, QUIET, sensors, initial, seed=2)
    twin = Plant(x0, u0, PARAMS, QUIET, DT, seed=2)  # the same vehicle, stepped by hand
    u_cmd = np.array([PARAMS.hover_thrust * 1.1, 0.0, 1e-3, 0.0])
    for k in range(5):
        sim.sense(k)
        truth = sim.truth
        np.testing.assert_array_equal(truth[ODOM_POSITION], twin.x[POS])
        np.testing.assert_array_equal(wxyz(truth[ODOM_ORIENTATION_XYZW]), twin.x[QUAT])
        np.testing.assert_array_equal(truth[ODOM_LINEAR], twin.x[VEL])
        np.testing.assert_array_equal(truth[ODOM_ANGULAR], twin.x[RATE])
        np.testing.assert_array_equal(truth[ODOM_POSE_COVARIANCE], 0.0)  # ground truth: exact
        np.testing.assert_array_equal(truth[ODOM_TWIST_COVARIANCE], 0.0)
        assert sim.applied_wrench[WRENCH_THRUST] == twin.u_act[0]
        np.testing.assert_array_equal(sim.applied_wrench[WRENCH_TORQUE], twin.u_act[1:4])
        sim.advance(u_cmd)
        twin.step(u_cmd)
    np.testing.assert_array_equal(sim.x, twin.x)
    np.testing.assert_array_equal(sim.u_act, twin.u_act)


def test_stop_reason_names_the_cause_and_the_bound() -> None:
    initial = InitialConditions()
    sim = Simulator(DT, 10, PARAMS, QUIET, SensorsConfig(), initial, seed=0)
    origin = np.zeros(3)
    assert sim.stop_reason(3, origin, origin) == ""
    reason = sim.stop_reason(3, np.array([0.0, 11.0, 0.0]), origin)
    assert "diverged at t = 0.003 s" in reason and "perceived 11.00 m" in reason
    assert "sim.divergence_bound_m = 10.0" in reason
    assert "non-finite" in sim.stop_reason(4, np.array([np.nan, 0.0, 0.0]), origin)
