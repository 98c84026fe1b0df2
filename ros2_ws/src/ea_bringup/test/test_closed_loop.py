"""The ROS-free closed loop: bounded flights for both presets and modes, determinism, mode switch."""

from __future__ import annotations

import numpy as np
import pytest
from ea_bringup.closed_loop import run_closed_loop, summarize
from ea_bringup.loop_config import flight_config
from ea_model.config import ConfigError


@pytest.mark.parametrize("preset", ["paper_text", "paper_code"])
@pytest.mark.parametrize("mode", ["baseline", "ea"])
def test_lemniscate_T20_stays_bounded(preset: str, mode: str) -> None:
    config = flight_config(preset, {"controller.mode": mode, "reference.period_s": 20.0})
    record = run_closed_loop(config, 20.0, compute_nees=False)
    assert record.stopped_reason == ""
    assert len(record.time) == 20000
    assert np.all(np.isfinite(record.x_true)) and np.all(np.isfinite(record.x_hat))
    summary = summarize(record)
    # bounded: the true vehicle stays within 3 m of the reference over a whole cycle
    true_error = np.linalg.norm(record.x_true[:, 0:3] - record.reference12[:, 0:3], axis=1)
    assert true_error.max() < 3.0, summary
    assert summary["est_pos_rmse_m"] < 1.0, summary


def test_same_seed_identical_trajectory_other_seed_differs() -> None:
    config = flight_config("paper_text", {"controller.mode": "ea"})
    first = run_closed_loop(config, 0.5, compute_nees=False)
    second = run_closed_loop(config, 0.5, compute_nees=False)
    np.testing.assert_array_equal(first.x_true, second.x_true)
    np.testing.assert_array_equal(first.x_hat, second.x_hat)
    np.testing.assert_array_equal(first.u_cmd, second.u_cmd)
    other = run_closed_loop(flight_config("paper_text", {"controller.mode": "ea", "seed": 1}), 0.5,
                            compute_nees=False)
    assert not np.array_equal(first.x_true, other.x_true)


def test_mode_switch_takes_effect_at_the_next_step() -> None:
    config = flight_config("paper_text", {"controller.mode": "baseline"})
    record = run_closed_loop(config, 0.2, mode_schedule=[(0.1, "ea")], compute_nees=False)
    switch = int(np.argmax(record.ea_active))
    assert record.time[switch] == pytest.approx(0.1)
    assert not record.ea_active[:switch].any() and record.ea_active[switch:].all()
    # before the switch the commands are those of a pure baseline flight
    baseline = run_closed_loop(config, 0.2, compute_nees=False)
    np.testing.assert_array_equal(record.u_cmd[:switch], baseline.u_cmd[:switch])
    assert not np.array_equal(record.u_cmd[switch:], baseline.u_cmd[switch:])


def test_bad_configuration_is_refused_with_names() -> None:
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        flight_config("nope")
    with pytest.raises(ConfigError, match=r"unknown parameter 'vehicle\.wings'"):
        flight_config("paper_text", {"vehicle.wings": 2})
    with pytest.raises(ConfigError, match=r"dt.*-0.001.*out of range"):
        flight_config("paper_text", {"dt": -0.001})
    with pytest.raises(ConfigError, match=r"sensors\.position\.noise_std"):
        flight_config("paper_text", {"sensors.position.noise_std": -1.0})


def test_position_outage_dead_reckons_with_growing_covariance() -> None:
    config = flight_config("paper_text", {"sensors.position.outages": "1.0:3.0"})
    record = run_closed_loop(config, 4.0, compute_nees=False)
    assert record.stopped_reason == ""
    position_variance = record.covariance_diag[:, 0:3].sum(axis=1)
    t = record.time
    # prediction only: the position variance grows monotonically through the outage ...
    inside = (t >= 1.0) & (t < 3.0)
    assert np.all(np.diff(position_variance[inside]) > 0.0)
    # ... and the first fix after it shrinks it again
    assert position_variance[np.searchsorted(t, 3.0)] < position_variance[np.searchsorted(t, 3.0) - 1]
