"""Sensor faults through the ROS-free closed loop: dead reckoning, χ² rejection, noise, delays."""

from __future__ import annotations

import numpy as np
import pytest
from ea_bringup.closed_loop import run_closed_loop
from ea_estimator.ekf import chi_square_gate
from ea_flight.flight_config import flight_config
from ea_model.config import ConfigError

DURATION = 3.0


def _fly(faults: str, mode: str = "baseline"):
    config = flight_config("paper_text", {"sim.faults": faults, "controller.mode": mode})
    return run_closed_loop(config, DURATION)


def _est_error(record) -> np.ndarray:
    return np.linalg.norm(record.x_true[:, 0:3] - record.x_hat[:, 0:3], axis=1)


def test_position_outage_fault_grows_then_shrinks_the_covariance() -> None:
    record = _fly("position_outage:1-2")
    assert record.stopped_reason == ""
    variance = record.odometry[:, [7, 14, 21]].sum(axis=1)  # trace of the position covariance
    t = record.time
    inside = (t >= 1.0) & (t < 2.0)
    assert np.all(np.diff(variance[inside]) > 0.0)
    after = np.searchsorted(t, 2.0)
    assert variance[after] < variance[after - 1]
    assert record.counters["position"]["accepted"] == 30 - 10


@pytest.mark.parametrize("mode", ["baseline", "ea"])
def test_outliers_are_gated_counted_and_do_not_move_the_estimate(mode: str) -> None:
    record = _fly("position_outlier:1-2:30", mode)
    nominal = _fly("", mode)
    assert record.stopped_reason == ""
    assert record.counters["position"] == {"accepted": 20, "rejected": 10, "stale": 0}
    assert nominal.counters["position"]["rejected"] == 0
    # a rejected fix leaves x̂ untouched: the error inside and after the window stays within the
    # gate's reach (√χ²·σ_S ≈ 7 m) and, in fact, within a few cm of the nominal flight's error
    gate_reach = np.sqrt(chi_square_gate(0.9999, 3)) * np.sqrt(1.5**2 + 0.1)
    error, error0 = _est_error(record), _est_error(nominal)
    assert error.max() < gate_reach
    assert np.max(np.abs(error - error0)) < 0.1
    true_error = np.linalg.norm(record.x_true[:, 0:3] - record.setpoint[:, 0:3], axis=1)
    assert true_error.max() < 1.0


@pytest.mark.parametrize("mode", ["baseline", "ea"])
def test_noise_scale_keeps_the_vehicle_flying(mode: str) -> None:
    record = _fly("noise_scale:1-2:5", mode)
    assert record.stopped_reason == "" and len(record.time) == round(DURATION / 0.001)
    assert np.all(np.isfinite(record.x_true))
    true_error = np.linalg.norm(record.x_true[:, 0:3] - record.setpoint[:, 0:3], axis=1)
    assert true_error.max() < 2.0


def test_delayed_fixes_are_stale_and_counted() -> None:
    record = _fly("sensor_delay:1-2:0.05:position, imu_dropout:2.5-2.6")
    assert record.stopped_reason == ""
    assert record.counters["position"] == {"accepted": 20, "rejected": 0, "stale": 10}
    assert record.counters["gyro"]["accepted"] == 3000 - 100


def test_bad_fault_parameter_is_refused_by_flight_config() -> None:
    with pytest.raises(ConfigError, match=r"sim\.faults.*'position_outage:3-1'.*allowed"):
        flight_config("paper_text", {"sim.faults": "position_outage:3-1"})
