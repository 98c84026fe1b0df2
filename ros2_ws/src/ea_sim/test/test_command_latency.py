"""Command latency accounting of real time (ea_sim.command_latency) against hand-made schedules.

Each case writes down when control instants come due and when commands arrive, and states the lags,
late and skipped counts by hand (a lag is the time until the sim holds a command at least as new as the
instant; late = lag above one control period).
"""

from __future__ import annotations

import numpy as np
import pytest
from ea_sim.command_latency import CommandLatency

PERIOD = 0.010  # 10 ms control period: instants at steps 0, 10, 20, ... due at 0, 10, 20 ms


def _instants(latency: CommandLatency, count: int) -> None:
    for i in range(count):
        latency.instant(10 * i, PERIOD * i)


def test_on_time_commands_have_their_own_lag_and_nothing_is_late() -> None:
    latency = CommandLatency(5, PERIOD)
    _instants(latency, 5)
    for i in range(5):
        latency.command(10 * i, PERIOD * i + 0.002 + 0.001 * i)  # lags 2, 3, 4, 5, 6 ms
    summary = latency.summary()
    assert summary.control_steps == 5 and summary.late_steps == 0 and summary.skipped_control_steps == 0
    assert summary.max_lag_s == pytest.approx(0.006)
    assert summary.p99_lag_s == pytest.approx(0.002 + 0.004 * 0.99 + 0.0)  # linear interpolation: 5.96 ms
    steps, _due, lag, own = latency.trace()
    assert steps.tolist() == [0, 10, 20, 30, 40] and own.all()
    np.testing.assert_allclose(lag, [0.002, 0.003, 0.004, 0.005, 0.006])


def test_a_newer_command_covers_the_skipped_instants_with_their_true_age() -> None:
    # the controller was stopped from 5 ms to 45 ms: instants 10, 20, 30, 40 get no command of their own;
    # its first command after the stop is for instant 40 (newest estimate), arriving at 47 ms
    latency = CommandLatency(6, PERIOD)
    _instants(latency, 6)
    latency.command(0, 0.003)
    latency.command(40, 0.047)
    latency.command(50, 0.053)
    summary = latency.summary()
    # lags: 3 ms; 37, 27, 17, 7 ms (arrival 47 ms minus due 10..40 ms); 3 ms
    _steps, _due, lag, own = latency.trace()
    np.testing.assert_allclose(lag, [0.003, 0.037, 0.027, 0.017, 0.007, 0.003])
    assert own.tolist() == [True, False, False, False, True, True]
    assert summary.skipped_control_steps == 3  # 10, 20, 30
    assert summary.late_steps == 3  # 37, 27, 17 ms > 10 ms
    assert summary.max_lag_s == pytest.approx(0.037)
    assert summary.p99_lag_s == pytest.approx(float(np.percentile([3, 37, 27, 17, 7, 3], 99)) * 1e-3)


def test_pending_instants_count_late_once_past_their_deadline_and_at_the_end() -> None:
    latency = CommandLatency(3, PERIOD)
    _instants(latency, 3)  # due 0, 10, 20 ms; no command at all
    assert latency.summary(now_s=0.005).late_steps == 0
    assert latency.summary(now_s=0.0105).late_steps == 1  # instant 0's deadline (10 ms) passed
    assert latency.summary(now_s=0.025).late_steps == 2
    latency.finish(0.1)
    summary = latency.summary()
    assert summary.late_steps == 3 and summary.skipped_control_steps == 3
    assert summary.max_lag_s == pytest.approx(0.1)  # instant 0 waited the whole flight


def test_a_command_for_an_instant_already_covered_changes_nothing() -> None:
    latency = CommandLatency(3, PERIOD)
    _instants(latency, 3)
    latency.command(20, 0.022)  # covers 0, 10, 20
    before = latency.summary()
    latency.command(10, 0.030)  # older, arrives after: already covered
    after = latency.summary()
    assert after.late_steps == before.late_steps == 2  # 22 and 12 ms
    assert after.max_lag_s == before.max_lag_s == pytest.approx(0.022)
    assert after.skipped_control_steps == 1  # instant 0 only: 10 got its own (late) command


def test_a_command_for_an_instant_not_yet_due_covers_it_on_time() -> None:
    # the estimator predicted ahead (no sample at instant 10): cmd(10) arrives at 7 ms, before 10 ms
    latency = CommandLatency(3, PERIOD)
    latency.instant(0, 0.0)
    latency.command(0, 0.002)
    latency.command(10, 0.007)
    latency.instant(10, PERIOD)
    latency.instant(20, 2 * PERIOD)
    latency.command(20, 0.021)
    summary = latency.summary()
    _steps, _due, lag, own = latency.trace()
    np.testing.assert_allclose(lag, [0.002, -0.003, 0.001])
    assert own.all() and summary.skipped_control_steps == 0 and summary.late_steps == 0


def test_out_of_order_or_too_many_instants_are_refused() -> None:
    latency = CommandLatency(2, PERIOD)
    latency.instant(10, 0.0)
    with pytest.raises(ValueError, match="after instant 10"):
        latency.instant(10, 0.01)
    latency.instant(20, 0.01)
    with pytest.raises(ValueError, match="more than the 2"):
        latency.instant(30, 0.02)
    with pytest.raises(ValueError, match="capacity"):
        CommandLatency(0, PERIOD)
