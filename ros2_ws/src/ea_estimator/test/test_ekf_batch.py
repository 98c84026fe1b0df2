"""The real-time catch-up batch (ea_estimator.catch_up) is exactly the filter stepped one step at a time.

A real-time estimator that fell behind fuses every pending step in one kernel call; lockstep and the core
step the same filter through Estimator.predict / Estimator.fuse. Both are fed one simulated flight's samples
(ea_sim sensors along a closed loop's commands) and must agree bit for bit, gate decisions included.
"""

from __future__ import annotations

import numpy as np
import pytest
from ea_bringup.closed_loop import build_components
from ea_estimator.catch_up import StepBatch
from ea_estimator.ekf import Estimator
from ea_flight.flight_config import FlightConfig, flight_config, with_duration

Sample = tuple[np.ndarray, np.ndarray | None, np.ndarray | None, np.ndarray | None]


def _flight_samples(preset: str, steps: int) -> tuple[FlightConfig, list[Sample]]:
    """(config, [(command held over the step before, imu, position, velocity) per step]) of a flown lemniscate."""
    config = with_duration(flight_config(preset, {"reference.period_s": 10.0}), steps * 0.001)
    parts = build_components(config, steps)
    u_cmd = np.array(config.initial.command)
    samples = []
    for k in range(steps):
        frame = parts.simulator.sense(k)
        samples.append((u_cmd.copy(), frame.imu.copy() if frame.has_imu else None,
                        frame.position.copy() if frame.has_position else None,
                        frame.velocity.copy() if frame.has_velocity else None))
        parts.estimator.fuse(samples[-1][1], samples[-1][2], samples[-1][3])
        u_cmd[:] = parts.controller.step(parts.estimator.odometry(), parts.setpoints.at(k))
        parts.simulator.advance(u_cmd)
        parts.estimator.predict(u_cmd)
    return config, samples


@pytest.mark.parametrize("preset", ["paper_text", "paper_code_literal"])  # the literal preset: the stepped fallback
def test_batches_of_any_size_equal_the_steps_one_at_a_time(preset: str) -> None:
    config, samples = _flight_samples(preset, 600)
    stepped = Estimator(config.settings.dt, config.vehicle, config.estimator, config.initial)
    for k, (command, imu, position, velocity) in enumerate(samples):
        if k:
            stepped.predict(command)
        stepped.fuse(imu, position, velocity)
    for capacity, cut_every in ((256, 1), (256, 7), (256, 600), (16, 600)):
        batched = Estimator(config.settings.dt, config.vehicle, config.estimator, config.initial)
        batch = StepBatch(batched, capacity)
        for k, (command, imu, position, velocity) in enumerate(samples):
            batch.add(command if k else None, imu, position, velocity)
            if (k + 1) % cut_every == 0:
                batch.run()
        batch.run()
        assert batched.step_index == stepped.step_index == len(samples) - 1
        np.testing.assert_array_equal(batched.x, stepped.x)
        np.testing.assert_array_equal(batched.covariance, stepped.covariance)
        np.testing.assert_array_equal(batched.stats, stepped.stats)
        np.testing.assert_array_equal(batched.u_act, stepped.u_act)
    assert stepped.stats[:, 0].sum() > 1000  # the flight fused real samples (gyro, accel, attitude, fixes)
