"""Sensor fault schedule: parsing (errors name field, value, syntax) and its effect on the samples."""

from __future__ import annotations

import numpy as np
import pytest
from ea_model.config import ConfigError
from ea_model.measurements import AttitudeSample, ImuSample, PositionSample
from ea_model.params import VehicleParams
from ea_sim.config import (
    AttitudeSensorConfig,
    ImuConfig,
    PlantConfig,
    PositionSensorConfig,
    SensorsConfig,
    VelocitySensorConfig,
)
from ea_sim.faults import Fault, FaultSchedule, fault_windows, parse_faults
from ea_sim.sensors import make_sensor_suite, sample_sensors

DT = 0.001
X = np.r_[1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
U = np.array([9.5, 0.0, 0.0, 0.0])
PARAMS = VehicleParams()


def _sensors(position_rate: float = 1000.0) -> SensorsConfig:
    return SensorsConfig(imu=ImuConfig(), attitude=AttitudeSensorConfig(),
                         position=PositionSensorConfig(rate_hz=position_rate), velocity=VelocitySensorConfig())


def _fly(faults: str, steps: int, seed: int = 3, position_rate: float = 1000.0):
    suite = make_sensor_suite(_sensors(position_rate), DT, seed, FaultSchedule(parse_faults(faults)))
    return [(k, s) for k in range(steps) for s in sample_sensors(suite, k, X, U, PARAMS)]


def test_parse_valid_faults_and_windows() -> None:
    faults = parse_faults("position_outage:1-2, position_outlier:3-4:25,noise_scale:0.5-1:3, "
                          "sensor_delay:5-10:0.1:position")
    assert faults[0] == Fault("position_outage", 1.0, 2.0)
    assert faults[1].arg == 25.0 and faults[3].sensor == "position"
    assert parse_faults("") == () and parse_faults(["imu_dropout:0-1", "attitude_dropout:1-2"])[1].kind == (
        "attitude_dropout")
    assert fault_windows("imu_dropout:0-1,noise_scale:2-3:2") == [("imu_dropout", 0.0, 1.0), ("noise_scale", 2.0, 3.0)]
    assert PlantConfig(faults="position_outage:1-2").fault_schedule().dropped("position", 1.5)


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
        make_sensor_suite(_sensors(), DT, 0, FaultSchedule(parse_faults("sensor_delay:0-1:0.0005:imu")))


def test_dropouts_silence_exactly_their_sensor_inside_the_window() -> None:
    samples = _fly("position_outage:0.01-0.02, imu_dropout:0.03-0.04, attitude_dropout:0.05-0.06", 70)
    for kind, lo, hi in ((PositionSample, 10, 20), (ImuSample, 30, 40), (AttitudeSample, 50, 60)):
        steps = {k for k, s in samples if isinstance(s, kind)}
        assert steps == set(range(70)) - set(range(lo, hi)), kind.__name__


def test_outlier_spikes_have_the_asked_size_and_are_deterministic() -> None:
    faulty = [(k, s) for k, s in _fly("position_outlier:0.01-0.02:25", 30) if isinstance(s, PositionSample)]
    again = [(k, s) for k, s in _fly("position_outlier:0.01-0.02:25", 30) if isinstance(s, PositionSample)]
    nominal = [(k, s) for k, s in _fly("", 30) if isinstance(s, PositionSample)]
    for (k, s), (_, r), (_, n) in zip(faulty, again, nominal, strict=True):
        np.testing.assert_array_equal(s.position, r.position)
        spike = np.linalg.norm(s.position - n.position)  # same nominal noise: the difference is the spike
        assert spike == pytest.approx(25.0 if 10 <= k < 20 else 0.0, abs=1e-9)
        assert s.std == n.std


def test_noise_scale_shows_in_the_sample_statistics_but_not_in_the_reported_std() -> None:
    samples = _fly("noise_scale:0.5-1.0:4", 1000)
    err = {True: [], False: []}
    for k, s in samples:
        if isinstance(s, PositionSample):
            err[500 <= k < 1000].append(s.position - X[0:3])
            assert s.std == PositionSensorConfig().noise_std
        if isinstance(s, ImuSample):
            assert s.gyro_std == pytest.approx(ImuConfig().gyro_std)
    ratio = np.std(err[True]) / np.std(err[False])
    assert 3.6 < ratio < 4.4


def test_sensor_delay_delivers_late_with_the_true_stamp() -> None:
    samples = _fly("sensor_delay:0.01-0.02:0.005:position", 40)
    positions = [(k, s) for k, s in samples if isinstance(s, PositionSample)]
    assert len(positions) == 40  # nothing lost: every fix is delivered, ten of them 5 steps late
    late = [(k, round(s.time / DT)) for k, s in positions if round(s.time / DT) != k]
    assert late == [(j + 5, j) for j in range(10, 20)]
