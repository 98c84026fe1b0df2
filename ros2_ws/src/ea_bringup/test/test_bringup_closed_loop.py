"""The ROS-free closed loop: bounded flights for both presets and modes, determinism, mode switch.

Bounds of the T = 20 s lemniscate, derived from the committed results. results/runs.csv holds, per
preset and mode, the 20 s flight of the T = 20 s lemniscate at seeds 0-19 (scripts/sweep.py, through
the same ``fly``), scored over the whole flight (skip 0). A flight is deterministic (same configuration
and seed, same numbers), so the seed-0 flight flown here *is* the committed row ``…/T20/<mode>/seed0``
unless the code changed. A bound from the spread over seeds could not catch a 50 % regression on one
flight: aggregate.csv gives paper_text's estimation RMSE as 0.196 ± 0.071 m and paper_code's tracking
RMSE as 1.17 ± 0.50 m over 20 seeds (36 % and 43 % of the mean: mean + 2 sd is already 1.7-1.9 x the
mean). So each bound pairs the flight with its own committed seed: metric ≤ REGRESSION_TOLERANCE x the
committed value, per preset and mode, for the estimation RMSE (truth vs /odom; paper_text 0.20 m,
paper_code 0.14 mm) and the tracking RMSE (truth vs /reference; paper_text 0.21 m, paper_code 1.26 m).
1.25 lies halfway between no change (1.0) and the regression to catch (1.5). A change that legitimately
moves these numbers (other random streams, a better model) makes results/ stale: re-run the sweep.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from ea_bringup.closed_loop import run_closed_loop
from ea_flight.flight_config import flight_config
from ea_flight.record import FlightRecord
from ea_model.config import ConfigError

RUNS_CSV = Path(__file__).resolve().parents[4] / "results" / "runs.csv"
REGRESSION_TOLERANCE = 1.25
BOUNDED_SEED = 0


def _committed_run(preset: str, mode: str, period_s: float, seed: int) -> dict[str, str]:
    """The committed sweep row of this preset, mode, lemniscate period and seed (results/runs.csv)."""
    name = f"{preset}/lemniscate/T{period_s:g}/{mode}/seed{seed}"
    with RUNS_CSV.open(newline="") as stream:
        rows = [row for row in csv.DictReader(stream) if row["name"] == name]
    assert len(rows) == 1, f"{RUNS_CSV}: {len(rows)} rows named {name!r}, expected 1"
    row = rows[0]
    # the committed flight is the one flown below: the preset unchanged, the whole 20 s scored, not stopped
    assert (row["preset"], row["mode"], row["reference"], int(row["seed"])) == (preset, mode, "lemniscate", seed)
    assert row["overrides"] == "{}" and float(row["period_s"]) == period_s, row["overrides"]
    assert float(row["duration_s"]) == 20.0 and float(row["skip_s"]) == 0.0 and row["stopped"] == ""
    return row


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _position_variance(record: FlightRecord) -> np.ndarray:
    """Trace of the position block of the pose covariance (rows 0-2, columns 0-2 of the 6x6)."""
    return record.odometry[:, [7, 14, 21]].sum(axis=1)


@pytest.mark.parametrize("preset", ["paper_text", "paper_code"])
@pytest.mark.parametrize("mode", ["baseline", "ea"])
def test_lemniscate_T20_stays_bounded(preset: str, mode: str) -> None:
    """Within REGRESSION_TOLERANCE of the committed flight of the same seed (module docstring)."""
    committed = _committed_run(preset, mode, 20.0, BOUNDED_SEED)
    config = flight_config(preset, {"controller.mode": mode, "reference.period_s": 20.0, "seed": BOUNDED_SEED})
    record = run_closed_loop(config, 20.0)
    assert record.stopped_reason == ""
    assert len(record.time) == 20000
    assert np.all(np.isfinite(record.x_true)) and np.all(np.isfinite(record.x_hat))
    scores = {"est_pos_rmse_m": _rmse(record.x_true[:, 0:3], record.x_hat[:, 0:3]),
              "trk_pos_rmse_m": _rmse(record.x_true[:, 0:3], record.setpoint[:, 0:3])}
    regressions = []
    for key, value in scores.items():
        reference = float(committed[key])
        print(f"{preset} {mode} seed {BOUNDED_SEED} {key}: {value:.6g} (committed {reference:.6g}, "
              f"ratio {value / reference:.4f})")
        if not value <= REGRESSION_TOLERANCE * reference:
            regressions.append(f"{key} {value:.6g} > {REGRESSION_TOLERANCE} x the committed {reference:.6g}")
    assert not regressions, (f"{committed['name']} ({RUNS_CSV.name}): {'; '.join(regressions)} — a regression, "
                             "or results/ are stale")


def test_same_seed_identical_trajectory_other_seed_differs() -> None:
    config = flight_config("paper_text", {"controller.mode": "ea"})
    first = run_closed_loop(config, 0.5)
    second = run_closed_loop(config, 0.5)
    for name in ("x_true", "odometry", "setpoint", "u_cmd", "u_act", "diagnostics"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    other = run_closed_loop(flight_config("paper_text", {"controller.mode": "ea", "seed": 1}), 0.5)
    assert not np.array_equal(first.x_true, other.x_true)


def test_mode_switch_takes_effect_at_the_next_step() -> None:
    config = flight_config("paper_text", {"controller.mode": "baseline"})
    record = run_closed_loop(config, 0.2, mode_schedule=[(0.1, "ea")])
    switch = int(np.argmax(record.ea_active))
    assert record.time[switch] == pytest.approx(0.1)
    assert not record.ea_active[:switch].any() and record.ea_active[switch:].all()
    # before the switch the commands are those of a pure baseline flight
    baseline = run_closed_loop(config, 0.2)
    np.testing.assert_array_equal(record.u_cmd[:switch], baseline.u_cmd[:switch])
    assert not np.array_equal(record.u_cmd[switch:], baseline.u_cmd[switch:])


def test_bad_configuration_is_refused_with_names() -> None:
    with pytest.raises(ConfigError, match="unknown preset 'nope'"):
        flight_config("nope")
    with pytest.raises(ConfigError, match=r"unknown parameter 'vehicle\.wings'.*allowed names in 'vehicle\.'"):
        flight_config("paper_text", {"vehicle.wings": 2})
    with pytest.raises(ConfigError, match=r"dt.*-0.001.*out of range"):
        flight_config("paper_text", {"dt": -0.001})
    with pytest.raises(ConfigError, match=r"sensors\.position\.noise_std"):
        flight_config("paper_text", {"sensors.position.noise_std": -1.0})


def test_position_outage_dead_reckons_with_growing_covariance() -> None:
    config = flight_config("paper_text", {"sensors.position.outages": "1.0:3.0"})
    record = run_closed_loop(config, 4.0)
    assert record.stopped_reason == ""
    position_variance = _position_variance(record)
    t = record.time
    # prediction only: the position variance grows monotonically through the outage ...
    inside = (t >= 1.0) & (t < 3.0)
    assert np.all(np.diff(position_variance[inside]) > 0.0)
    # ... and the first fix after it shrinks it again
    assert position_variance[np.searchsorted(t, 3.0)] < position_variance[np.searchsorted(t, 3.0) - 1]


@pytest.mark.parametrize("period", [2, 5])
def test_control_period_holds_the_command_and_flies(period: int) -> None:
    """controller.period_steps = N: one command per N physics steps, held in between; rows at control instants."""
    config = flight_config("paper_text", {"controller.period_steps": period, "estimator.period_steps": period})
    record = run_closed_loop(config, 2.0)
    assert record.stopped_reason == ""
    np.testing.assert_array_equal(record.step, np.arange(0, 2000, period))
    true_error = np.linalg.norm(record.x_true[:, 0:3] - record.setpoint[:, 0:3], axis=1)
    assert true_error.max() < 1.0


def test_estimation_period_must_divide_the_control_period() -> None:
    with pytest.raises(ConfigError, match=r"controller\.period_steps.*3.*estimator\.period_steps.*2"):
        flight_config("paper_text", {"controller.period_steps": 3, "estimator.period_steps": 2})
