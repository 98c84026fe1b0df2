"""Closed-form truth vs filter: noise-free convergence and Monte Carlo NEES consistency.

The truth is simulated here exactly as the plant does it: ``propagate`` with the saturated command,
then x <- x ⊕ w with w ~ N(0, diag(process_noise_std²)) per step, starting at x0 ⊕ N(0, P0). The
sensors are drawn with the presets' σ and handed to the filter as the message vectors of a step
(``messages`` fixture, conftest.py), as the sim publishes them. The filter starts at the nominal x0
with P0. Measurement noise enters the filter as the variances the messages carry.

This truth is the filter's own model. The NEES of *flown* flights (ea_sim's truth in the closed loop, and
one graph flight) is tested in ea_bringup/test/test_bringup_consistency.py.
"""

from __future__ import annotations

import math
import multiprocessing
import os
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from ea_estimator.config import EstimatorConfig
from ea_estimator.ekf import Estimator
from ea_model.config import from_params, load_params_file
from ea_model.dynamics import specific_force
from ea_model.integrator import propagate
from ea_model.mixer import saturate_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import quat_exp, quat_from_euler_zyx, quat_multiply, quat_normalize
from ea_model.state import ERROR_DIM, POS, QUAT, RATE, VEL, difference, make_state, retract

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"

# χ²(12 · 50) band of the mean of 50 NEES values: chi2.ppf([0.025, 0.975], 600) / 50
NEES_BAND = (10.68, 13.40)
RUNS = 50
DURATION_S = 1.0
CHECK_EVERY = 10


def nominal_start() -> np.ndarray:
    """Gently moving start: 0.5 m/s forward, small climb, heading 0.3 rad."""
    return make_state(
        np.array([0.0, 0.0, 1.0]), np.array([0.5, -0.1, 0.05]),
        quat_from_euler_zyx(np.array([0.0, 0.0, 0.3])), np.zeros(3),
    )


def command(t: float, params: VehicleParams) -> np.ndarray:
    """Open-loop command near hover: thrust and torque sinusoids (known to the filter)."""
    return np.array([
        params.hover_thrust * (1.0 + 0.02 * math.sin(2.0 * math.pi * 0.7 * t)),
        2e-3 * math.sin(2.0 * math.pi * 1.3 * t),
        2e-3 * math.cos(2.0 * math.pi * 0.9 * t),
        5e-4 * math.sin(2.0 * math.pi * 0.5 * t),
    ])


@dataclass(frozen=True)
class SensorSetup:
    """Which sensors, how often (in steps) and with which σ."""

    gyro_std: float | None
    accel_std: float | None
    attitude_std: float | None
    position_std: float | None
    position_every: int
    velocity_std: float | None


def sensors_of_preset(flat: dict, dt: float) -> SensorSetup:
    """The preset's sensor set (paper_text: IMU + AHRS + 10 Hz fixes; paper_code: full state)."""

    def every(rate_key: str) -> int:
        return round(1.0 / (flat[rate_key] * dt))

    for key in ("sensors.imu.rate_hz", "sensors.attitude.rate_hz", "sensors.velocity.rate_hz"):
        assert every(key) == 1, "this test samples IMU, attitude and velocity every step"
    imu_rate = flat["sensors.imu.rate_hz"]
    return SensorSetup(
        gyro_std=flat["sensors.imu.gyro_noise_density"] * math.sqrt(imu_rate)
        if flat["sensors.imu.gyro_enabled"] else None,
        accel_std=flat["sensors.imu.accel_noise_density"] * math.sqrt(imu_rate)
        if flat["sensors.imu.accel_enabled"] else None,
        attitude_std=flat["sensors.attitude.noise_std"] if flat["sensors.attitude.enabled"] else None,
        position_std=flat["sensors.position.noise_std"] if flat["sensors.position.enabled"] else None,
        position_every=every("sensors.position.rate_hz"),
        velocity_std=flat["sensors.velocity.noise_std"] if flat["sensors.velocity.enabled"] else None,
    )


Messages = tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]


def draw_samples(
    step: int, x: np.ndarray, u_act: np.ndarray, sensors: SensorSetup, params: VehicleParams,
    rng: np.random.Generator, messages: SimpleNamespace,
) -> Messages:
    """The (/imu, /position, /velocity) vectors of a step (None: no message), noise drawn in a fixed order."""
    imu = position = velocity = None
    gyro = accel = quaternion = None
    if sensors.gyro_std is not None:
        gyro = x[RATE] + sensors.gyro_std * rng.standard_normal(3)
    if sensors.accel_std is not None:
        accel = specific_force(x, u_act, params) + sensors.accel_std * rng.standard_normal(3)
    if sensors.attitude_std is not None:
        quaternion = quat_normalize(quat_multiply(x[QUAT], quat_exp(sensors.attitude_std * rng.standard_normal(3))))
    if gyro is not None or accel is not None or quaternion is not None:
        imu = messages.imu_message(gyro, (sensors.gyro_std or 0.0) ** 2, accel, (sensors.accel_std or 0.0) ** 2,
                                   quaternion, (sensors.attitude_std or 0.0) ** 2)
    if sensors.position_std is not None and step % sensors.position_every == 0:
        position = messages.position_message(x[POS] + sensors.position_std * rng.standard_normal(3),
                                             sensors.position_std**2)
    if sensors.velocity_std is not None:
        velocity = messages.velocity_message(x[VEL] + sensors.velocity_std * rng.standard_normal(3),
                                             sensors.velocity_std**2)
    return imu, position, velocity


def run_once(
    seed: tuple[int, ...], params: VehicleParams, config: EstimatorConfig, plant_noise_std: tuple,
    initial_error_std: tuple, sensors: SensorSetup, dt: float, steps: int, messages: SimpleNamespace,
) -> np.ndarray:
    """One truth + filter run; the NEES at every CHECK_EVERY-th step (after fusing)."""
    rng = np.random.default_rng(list(seed))
    w_std = np.repeat(np.asarray(plant_noise_std), 3)
    x0 = nominal_start()
    u_act = saturate_wrench(command(0.0, params), params)
    x_true = retract(x0, np.repeat(np.asarray(initial_error_std), 3) * rng.standard_normal(ERROR_DIM))
    u_true = u_act.copy()
    estimator = Estimator(dt, params, config, x0=x0, u_act0=u_act)
    out = []
    for k in range(steps):
        u_cmd = command(k * dt, params)
        x_true, u_true = propagate(x_true, u_true, saturate_wrench(u_cmd, params), dt, params)
        x_true = retract(x_true, w_std * rng.standard_normal(ERROR_DIM))
        estimator.predict(u_cmd)
        estimator.fuse(*draw_samples(k + 1, x_true, u_true, sensors, params, rng, messages))
        if (k + 1) % CHECK_EVERY == 0:
            out.append(estimator.nees(x_true))
    return np.array(out)


def monte_carlo(preset: str, first: int, count: int, messages: SimpleNamespace) -> np.ndarray:
    """NEES (runs x checks) of runs first .. first+count-1 of a preset."""
    flat = load_params_file(CONFIG_DIR / f"{preset}.yaml")
    params = from_params(VehicleParams, flat, "vehicle.")
    config = from_params(EstimatorConfig, flat, "estimator.")
    dt = flat["dt"]
    sensors = sensors_of_preset(flat, dt)
    plant_noise = tuple(flat["sim.process_noise_std"])
    initial_error = tuple(flat["sim.initial_error_std"])
    # the test's premise: the filter's model matches the plant's noise
    assert np.allclose(plant_noise, config.process_noise_std)
    assert np.allclose(initial_error, config.initial_std)
    steps = round(DURATION_S / dt)
    tag = sum(map(ord, preset))
    return np.array([
        run_once((tag, run), params, config, plant_noise, initial_error, sensors, dt, steps, messages)
        for run in range(first, first + count)
    ])


def parallel_monte_carlo(preset: str, runs: int, messages: SimpleNamespace) -> np.ndarray:
    """Split the runs over two processes (fork) when available; results do not depend on it."""
    workers = min(2, os.cpu_count() or 1)
    if workers < 2 or "fork" not in multiprocessing.get_all_start_methods():
        return monte_carlo(preset, 0, runs, messages)
    half = runs // 2
    context = multiprocessing.get_context("fork")
    receiver, sender = context.Pipe(duplex=False)

    def child() -> None:
        sender.send(monte_carlo(preset, half, runs - half, messages))
        sender.close()

    process = context.Process(target=child, daemon=True)
    process.start()
    try:
        first = monte_carlo(preset, 0, half, messages)
        if not receiver.poll(timeout=600.0):
            raise RuntimeError("Monte Carlo worker process produced no result")
        second = receiver.recv()
    finally:
        process.join(timeout=60.0)
        if process.is_alive():
            process.kill()
    return np.vstack([first, second])


@pytest.mark.parametrize("preset", ["paper_text", "paper_code"])
def test_nees_is_consistent(preset: str, messages: SimpleNamespace) -> None:
    if not (CONFIG_DIR / f"{preset}.yaml").is_file():
        pytest.skip(f"preset {preset} not found")
    values = parallel_monte_carlo(preset, RUNS, messages)
    assert values.shape[0] == RUNS
    assert np.all(np.isfinite(values))
    per_time = values.mean(axis=0)[2:]  # skip the first checks (first 20 steps)
    overall = float(per_time.mean())
    inside = float(np.mean((per_time >= NEES_BAND[0]) & (per_time <= NEES_BAND[1])))
    print(f"{preset}: mean NEES {overall:.3f}, per-time in band {inside:.0%}, "
          f"per-time range [{per_time.min():.2f}, {per_time.max():.2f}]")
    assert NEES_BAND[0] <= overall <= NEES_BAND[1]
    assert inside >= 0.9


def test_noise_free_run_converges_to_truth(messages: SimpleNamespace) -> None:
    """Exact model, noise-free position + attitude + gyro at a tiny assumed σ: the estimate
    converges to the truth in every component, velocity included (observed only through the
    dynamics), from an initial error drawn from P0."""
    params = VehicleParams()
    config = EstimatorConfig(process_noise_std=(1e-10, 1e-10, 1e-10, 1e-10))
    rng = np.random.default_rng(21)
    dt, variance = 1e-3, 1e-18  # σ = 1e-9
    x0 = nominal_start()
    u_act = saturate_wrench(command(0.0, params), params)
    x_true = retract(x0, np.repeat(np.asarray(config.initial_std), 3) * rng.standard_normal(ERROR_DIM))
    u_true = u_act.copy()
    estimator = Estimator(dt, params, config, x0=x0, u_act0=u_act)
    errors: list[np.ndarray] = []
    for k in range(300):
        u_cmd = command(k * dt, params)
        x_true, u_true = propagate(x_true, u_true, saturate_wrench(u_cmd, params), dt, params)
        estimator.predict(u_cmd)
        estimator.fuse(messages.imu_message(x_true[RATE].copy(), variance, None, 0.0, x_true[QUAT].copy(), variance),
                       messages.position_message(x_true[POS].copy(), variance), None)
        errors.append(np.abs(difference(x_true, estimator.x)))
    track = np.array(errors)
    assert track[0, 3:6].max() > 1e-3  # velocity was really wrong at first
    assert track[-50:].max() < 1e-6
    assert sum(counts["rejected"] for counts in estimator.counters.values()) == 0
    assert estimator.counters["accel"]["accepted"] == 0 and estimator.counters["gyro"]["accepted"] == 300
