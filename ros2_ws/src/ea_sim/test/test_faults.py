"""Sensor fault schedule: parsing (errors name field, value, syntax) and its effect on the samples.

The samples are the message-shaped vectors of :class:`ea_sim.sensors.SensorSuite` (``ea_model.sensor_suite`` layouts
layout): /imu carries gyro, accelerometer and AHRS attitude (a quantity not sampled has
covariance[0] = -1), /position and /velocity their fixes; a late sample comes in ``frame.late``
with its own (older) stamp step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from ea_model.config import ConfigError
from ea_model.faults import Fault, FaultKind, fault_windows, parse_faults
from ea_model.params import VehicleParams
from ea_model.sensor_schedule import sensor_schedule
from ea_model.sensor_suite import (
    IMU_ANGULAR_VELOCITY_COVARIANCE,
    IMU_ORIENTATION_COVARIANCE,
    POSE_COVARIANCE,
    POSE_POSITION,
    AttitudeSensorConfig,
    ImuConfig,
    PositionSensorConfig,
    Sensor,
    SensorsConfig,
    VelocitySensorConfig,
)
from ea_sim.config import PlantConfig
from ea_sim.sensors import SensorSuite

DT = 0.001
X = np.r_[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
U = np.array([9.5, 0.0, 0.0, 0.0])
PARAMS = VehicleParams()
GYRO_VARIANCE = IMU_ANGULAR_VELOCITY_COVARIANCE.start  # covariance[0] of each /imu quantity
ATTITUDE_VARIANCE = IMU_ORIENTATION_COVARIANCE.start
POSITION_VARIANCE = POSE_COVARIANCE.start


@dataclass(frozen=True)
class Delivered:
    """One message delivered at step ``step``, stamped ``stamp`` (steps), as a copy of its vector."""

    step: int
    stamp: int
    topic: str
    vector: np.ndarray


def _sensors(position_rate: float = 1000.0) -> SensorsConfig:
    return SensorsConfig(imu=ImuConfig(), attitude=AttitudeSensorConfig(),
                         position=PositionSensorConfig(rate_hz=position_rate), velocity=VelocitySensorConfig())


def _fly(faults: str, steps: int, seed: int = 3, position_rate: float = 1000.0) -> list[Delivered]:
    """Every message the suite delivers over ``steps`` steps at the fixed state X, U."""
    sensors = _sensors(position_rate)
    suite = SensorSuite(sensors, sensor_schedule(sensors, faults, DT, steps), PARAMS, seed)
    out: list[Delivered] = []
    for k in range(steps):
        frame = suite.sample(k, X, U)
        assert frame.step == k
        for topic, has, vector in (("imu", frame.has_imu, frame.imu), ("position", frame.has_position,
                                                                        frame.position),
                                   ("velocity", frame.has_velocity, frame.velocity)):
            if has:
                out.append(Delivered(k, k, topic, vector.copy()))
        out.extend(Delivered(k, stamp, topic, vector.copy()) for topic, stamp, vector in frame.late)
    return out


def test_parse_valid_faults_and_windows() -> None:
    faults = parse_faults("position_outage:1-2, position_outlier:3-4:25,noise_scale:0.5-1:3, "
                          "sensor_delay:5-10:0.1:position")
    assert faults[0] == Fault(FaultKind.POSITION_OUTAGE, 1.0, 2.0)
    assert faults[0].kind == "position_outage"
    assert faults[1].arg == 25.0 and faults[3].sensor == "position"
    assert parse_faults("") == () and parse_faults(["imu_dropout:0-1", "attitude_dropout:1-2"])[1].kind == (
        "attitude_dropout")
    assert fault_windows("imu_dropout:0-1,noise_scale:2-3:2") == [("imu_dropout", 0.0, 1.0), ("noise_scale", 2.0, 3.0)]
    assert PlantConfig(faults="position_outage:1-2").fault_schedule().dropped(Sensor.POSITION, 1.5)
    assert parse_faults(",".join(f.text() for f in faults)) == faults  # text() is the parameter syntax


@pytest.mark.parametrize("text, why", [
    ("gps_jam:1-2", "unknown kind 'gps_jam'"),
    ("position_outage", "no window"),
    ("position_outage:2-1", "needs 0 <= START < END"),
    ("position_outage:a-b", "is not START-END"),
    ("position_outage:1-2:3", "takes 0 argument"),
    ("position_outlier:1-2", "takes 1 argument"),
    ("noise_scale:1-2:-3", "must be finite and > 0"),
    ("noise_scale:1-2:x", "is not a number"),
    ("sensor_delay:1-2:0.1", "takes 2 argument"),
    ("sensor_delay:1-2:0.1:lidar", "unknown sensor 'lidar'"),
])
def test_invalid_fault_text_names_field_value_and_syntax(text: str, why: str) -> None:
    with pytest.raises(ConfigError) as err:
        PlantConfig(faults=text)
    message = str(err.value)
    assert "sim.faults" in message and repr(text) in message and why in message and "allowed: KIND:START-END" in message


def test_delay_must_be_whole_steps() -> None:
    with pytest.raises(ConfigError, match=r"sim\.faults.*whole number"):
        sensor_schedule(_sensors(), "sensor_delay:0-1:0.0005:imu", DT, 10)


def test_dropouts_silence_exactly_their_sensor_inside_the_window() -> None:
    delivered = _fly("position_outage:0.01-0.02, imu_dropout:0.03-0.04, attitude_dropout:0.05-0.06", 70)
    imu = [d for d in delivered if d.topic == "imu"]
    gyro_steps = {d.step for d in imu if d.vector[GYRO_VARIANCE] >= 0.0}
    attitude_steps = {d.step for d in imu if d.vector[ATTITUDE_VARIANCE] >= 0.0}
    position_steps = {d.step for d in delivered if d.topic == "position"}
    every = set(range(70))
    assert position_steps == every - set(range(10, 20))
    assert gyro_steps == every - set(range(30, 40))
    assert attitude_steps == every - set(range(50, 60))
    assert {d.step for d in imu} == every  # /imu still goes out when one of its two sources is silent


def test_outlier_spikes_have_the_asked_size_and_are_deterministic() -> None:
    faulty = [d for d in _fly("position_outlier:0.01-0.02:25", 30) if d.topic == "position"]
    again = [d for d in _fly("position_outlier:0.01-0.02:25", 30) if d.topic == "position"]
    nominal = [d for d in _fly("", 30) if d.topic == "position"]
    assert len(faulty) == len(nominal) == 30
    for s, r, n in zip(faulty, again, nominal, strict=True):
        np.testing.assert_array_equal(s.vector, r.vector)
        # same nominal noise stream: the difference is the spike alone
        spike = np.linalg.norm(s.vector[POSE_POSITION] - n.vector[POSE_POSITION])
        assert spike == pytest.approx(25.0 if 10 <= s.step < 20 else 0.0, abs=1e-9)
        assert s.vector[POSITION_VARIANCE] == n.vector[POSITION_VARIANCE]  # the reported σ² stays nominal


def test_noise_scale_shows_in_the_sample_statistics_but_not_in_the_reported_variance() -> None:
    delivered = _fly("noise_scale:0.5-1.0:4", 1000)
    err: dict[bool, list[np.ndarray]] = {True: [], False: []}
    for d in delivered:
        if d.topic == "position":
            err[500 <= d.step < 1000].append(d.vector[POSE_POSITION] - X[0:3])
            assert d.vector[POSITION_VARIANCE] == pytest.approx(PositionSensorConfig().noise_std ** 2, rel=1e-15)
        if d.topic == "imu":
            assert d.vector[GYRO_VARIANCE] == pytest.approx(ImuConfig().gyro_std ** 2, rel=1e-15)
    ratio = np.std(err[True]) / np.std(err[False])
    assert 3.6 < ratio < 4.4


def test_sensor_delay_delivers_late_with_the_true_stamp() -> None:
    positions = [d for d in _fly("sensor_delay:0.01-0.02:0.005:position", 40) if d.topic == "position"]
    assert len(positions) == 40  # nothing lost: every fix is delivered, ten of them 5 steps late
    late = [(d.step, d.stamp) for d in positions if d.stamp != d.step]
    assert late == [(j + 5, j) for j in range(10, 20)]
    on_time = sorted(d.stamp for d in positions if d.stamp == d.step)
    assert on_time == [k for k in range(40) if not 10 <= k < 20]


def test_imu_delay_keeps_the_attitude_on_time() -> None:
    """A delayed IMU sample travels alone; the step's own /imu keeps the (on-time) attitude only."""
    delivered = _fly("sensor_delay:0.01-0.012:0.003:imu", 20)
    imu = [d for d in delivered if d.topic == "imu"]
    late = [d for d in imu if d.stamp != d.step]
    assert [(d.step, d.stamp) for d in late] == [(13, 10), (14, 11)]
    for d in late:  # the late message carries gyro and accelerometer, no attitude
        assert d.vector[GYRO_VARIANCE] >= 0.0 and d.vector[ATTITUDE_VARIANCE] < 0.0
    for d in imu:
        if d.stamp == d.step and d.step in (10, 11):
            assert d.vector[GYRO_VARIANCE] < 0.0 and d.vector[ATTITUDE_VARIANCE] >= 0.0
