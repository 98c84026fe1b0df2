"""The scaled unscented Kalman filter (ea_estimator.ukf) against outside references.

* the unscented core against filterpy 2.0.0 (``MerweScaledSigmaPoints``, ``UnscentedKalmanFilter``): weights,
  sigma points, and a 100-step filter on the translational states (position + body velocity, attitude and
  rates held at known values) with the plant's integrator as process model and the project's position and
  velocity measurement models;
* the UKF on the manifold against the error-state EKF: equal on linear measurements (the UT is exact for a
  linear map), equal to first order at a tiny covariance (prediction, accelerometer, attitude);
* against the closed-form truth of test_consistency.py: noise-free convergence and Monte Carlo NEES;
* determinism, "not provided" flags, the gate, the factory and the config checks.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType, SimpleNamespace

import numpy as np
import pytest
from ea_estimator.catch_up import StepBatch
from ea_estimator.config import EstimatorConfig, EstimatorKind, UkfConfig
from ea_estimator.ekf import SENSORS, Estimator
from ea_estimator.ekf_kernels import ACCEPTED, POSITION, REJECTED, VELOCITY
from ea_estimator.kinds import make_estimator
from ea_estimator.ukf import UnscentedEstimator, VectorUnscentedFilter
from ea_estimator.ukf_kernels import measurement_residual_into, merwe_weights
from ea_model.config import ConfigError, from_params, load_params_file
from ea_model.dynamics import specific_force
from ea_model.integrator import propagate
from ea_model.mixer import saturate_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import quat_exp, quat_from_euler_zyx, quat_multiply
from ea_model.state import ERROR_DIM, POS, QUAT, RATE, VEL, difference, make_state, retract
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.stats import chi2

PARAMS = VehicleParams()
CONFIG = EstimatorConfig(kind=EstimatorKind.UKF)
DT = 1e-3
ROW = {name: i for i, name in enumerate(SENSORS)}


def _consistency_helpers() -> ModuleType:
    """test_consistency.py next to this file (its truth and sensor helpers), loaded by path: independent of
    pytest's import mode."""
    path = Path(__file__).with_name("test_consistency.py")
    spec = importlib.util.spec_from_file_location("_ukf_consistency_helpers", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


HELPERS = _consistency_helpers()


def random_state(rng: np.random.Generator, speed: float = 2.0) -> np.ndarray:
    """A generic state with nonzero body velocity and rates."""
    return make_state(rng.normal(size=3), speed * rng.normal(size=3), rng.normal(size=4), 0.5 * rng.normal(size=3))


def random_wrench(rng: np.random.Generator) -> np.ndarray:
    """A deliverable wrench around hover."""
    return saturate_wrench(np.array([PARAMS.hover_thrust * (1.0 + 0.2 * rng.normal()), *(0.05 * rng.normal(size=3))]),
                           PARAMS)


def random_spd(rng: np.random.Generator, n: int = ERROR_DIM, scale: float = 1e-2) -> np.ndarray:
    a = scale * rng.normal(size=(n, n))
    return a @ a.T + scale**2 * np.eye(n)


def filter_pair(x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray,
                config: EstimatorConfig = CONFIG) -> tuple[Estimator, UnscentedEstimator]:
    """An EKF and a UKF at the same x̂, P and u_act."""
    ekf = Estimator(DT, PARAMS, config, x0=x, u_act0=u_act)
    ukf = UnscentedEstimator(DT, PARAMS, config, x0=x, u_act0=u_act)
    ekf.covariance[:] = covariance
    ukf.covariance[:] = covariance
    return ekf, ukf


def relative_error(actual: np.ndarray, expected: np.ndarray) -> float:
    """max |actual - expected| / max |expected|."""
    return float(np.abs(np.asarray(actual) - np.asarray(expected)).max() / np.abs(np.asarray(expected)).max())


# ---------------------------------------------------------------------------- the core vs filterpy


@pytest.mark.parametrize(("n", "alpha", "beta", "kappa"),
                         [(12, 0.5, 2.0, 0.0), (6, 0.3, 2.0, 1.0), (3, 1.0, 0.0, -1.5)])
def test_weights_and_sigma_points_are_filterpys(n: int, alpha: float, beta: float, kappa: float) -> None:
    points = MerweScaledSigmaPoints(n, alpha, beta, kappa)
    scale, wm, wc = merwe_weights(n, alpha, beta, kappa)
    np.testing.assert_allclose(wm, points.Wm, rtol=1e-14, atol=0.0)
    np.testing.assert_allclose(wc, points.Wc, rtol=1e-14, atol=0.0)
    assert scale == pytest.approx(alpha**2 * (n + kappa))
    rng = np.random.default_rng(n)
    mean, covariance = rng.normal(size=n), random_spd(rng, n, 0.3)
    vector = VectorUnscentedFilter(mean, covariance, alpha, beta, kappa)
    np.testing.assert_allclose(vector.sigma_points(), points.sigma_points(mean, covariance), rtol=0.0, atol=1e-14)


def translational_problem() -> SimpleNamespace:
    """A vector-space sub-problem of the flight model: state (ξ^I, v^B) in R^6 with the attitude and the rates
    held at known values, the plant's RK4 with the lagged, saturated known command over dt = 10 ms, quadratic
    drag at a few m/s (a nonlinear map); position fixes every 5th step, body velocity every step."""
    dt = 0.01
    attitude = quat_from_euler_zyx(np.array([0.15, -0.1, 0.4]))
    rates = np.array([0.3, -0.2, 0.1])
    steps = 100
    commands = [HELPERS.command(k * dt, PARAMS) * np.array([1.1, 20.0, 20.0, 20.0]) for k in range(steps)]
    u_acts = [saturate_wrench(commands[0], PARAMS)]
    for k in range(steps):
        u_acts.append(propagate(make_state(np.zeros(3), np.zeros(3), attitude, rates), u_acts[k],
                                saturate_wrench(commands[k], PARAMS), dt, PARAMS)[1])

    def embed(z: np.ndarray) -> np.ndarray:
        return np.concatenate([z[0:3], z[3:6], attitude, rates])

    def transition(k: int) -> object:
        target = saturate_wrench(commands[k], PARAMS)

        def fx(z: np.ndarray, _dt: float = dt) -> np.ndarray:
            return propagate(embed(z), u_acts[k], target, dt, PARAMS)[0][0:6]

        return fx

    def residual(sensor: int, measured: np.ndarray, u_act: np.ndarray) -> object:
        def e(z: np.ndarray) -> np.ndarray:  # the project's measurement model, as the UKF evaluates it
            out = np.empty(3)
            measurement_residual_into(sensor, embed(z), u_act, measured, PARAMS.packed, PARAMS.allocation,
                                      PARAMS.allocation_inverse, out)
            return out

        return e

    return SimpleNamespace(dt=dt, steps=steps, embed=embed, transition=transition, residual=residual,
                           u_acts=u_acts, position_every=5, position_std=0.3, velocity_std=0.05,
                           q=np.diag(np.repeat([1e-3**2, 1e-2**2], 3)))


def test_unscented_core_equals_filterpy_on_the_translational_states() -> None:
    """The project's UT core (sigma points, weights, predict, update) = filterpy's UKF, step by step, to 1e-9."""
    problem = translational_problem()
    alpha, beta, kappa = CONFIG.ukf.alpha, CONFIG.ukf.beta, CONFIG.ukf.kappa
    rng = np.random.default_rng(2024)
    z_true = np.array([0.5, -1.0, 2.0, 4.0, -3.0, 1.5])
    mean0 = z_true + np.repeat([0.4, 0.3], 3) * rng.normal(size=6)
    p0 = np.diag(np.repeat([0.4**2, 0.3**2], 3))
    points = MerweScaledSigmaPoints(6, alpha, beta, kappa)
    reference = UnscentedKalmanFilter(dim_x=6, dim_z=3, dt=problem.dt, hx=lambda z: z[0:3],
                                      fx=problem.transition(0), points=points)
    reference.x, reference.P, reference.Q = mean0.copy(), p0.copy(), problem.q.copy()
    ours = VectorUnscentedFilter(mean0, p0, alpha, beta, kappa)
    compared = 0
    for k in range(problem.steps):
        z_true = problem.transition(k)(z_true) + np.sqrt(np.diag(problem.q)) * rng.normal(size=6)
        reference.predict(fx=problem.transition(k))
        ours.predict(problem.transition(k), problem.q)
        assert relative_error(ours.mean, reference.x) < 1e-9
        assert relative_error(ours.covariance, reference.P) < 1e-9
        u_act = problem.u_acts[k + 1]
        updates = []
        if (k + 1) % problem.position_every == 0:
            updates.append((POSITION, slice(0, 3), problem.position_std))
        updates.append((VELOCITY, slice(3, 6), problem.velocity_std))
        for j, (sensor, part, std) in enumerate(updates):
            measured = z_true[part] + std * rng.normal(size=3)
            if j > 0:  # a second update in the same step: filterpy's points from its current (x, P), as ours
                reference.sigmas_f = points.sigma_points(reference.x, reference.P)
            reference.update(measured, R=std**2 * np.eye(3), hx=lambda z, part=part: z[part])
            ours.update(problem.residual(sensor, measured, u_act), std**2 * np.eye(3))
            assert relative_error(ours.mean, reference.x) < 1e-9
            assert relative_error(ours.covariance, reference.P) < 1e-9
            compared += 1
    assert compared >= 100
    # the sub-problem is genuinely nonlinear: the UT mean differs from the map of the mean by more than 1e-9
    fx = problem.transition(0)
    sigma = VectorUnscentedFilter(mean0, p0, alpha, beta, kappa)
    sigma.predict(fx, np.zeros((6, 6)))
    assert np.abs(sigma.mean - fx(mean0)).max() > 1e-6


# ---------------------------------------------------------------------------- the manifold UKF vs the EKF


@pytest.mark.parametrize("sensor", ["position", "velocity", "gyro"])
def test_linear_measurement_update_equals_the_ekf(sensor: str) -> None:
    """h is linear in the error coordinates for position, velocity and rates: the UT is exact, UKF = EKF."""
    rng = np.random.default_rng(30 + ROW[sensor])
    x = random_state(rng)
    ekf, ukf = filter_pair(x, random_spd(rng), random_wrench(rng))
    x = ekf.x.copy()
    index = {"position": POS, "velocity": VEL, "gyro": RATE}[sensor]
    measured, variance = x[index] + 0.05 * rng.normal(size=3), 0.03**2
    method = f"update_{sensor}"
    assert getattr(ekf, method)(measured, variance) and getattr(ukf, method)(measured, variance)
    assert np.abs(difference(ukf.x, ekf.x)).max() < 1e-9 * np.abs(difference(ekf.x, x)).max()
    assert relative_error(ukf.covariance, ekf.covariance) < 1e-9
    assert ukf.last_nis[ROW[sensor]] == pytest.approx(ekf.last_nis[ROW[sensor]], rel=1e-9)
    assert np.abs(ekf.x - x).max() > 1e-3  # the update really moved the estimate (attitude too, via P)


def discrete_error_jacobian(x: np.ndarray, u_act: np.ndarray, u_target: np.ndarray, dt: float) -> np.ndarray:
    """d(propagate(x ⊕ δ) ⊖ propagate(x))/dδ by central differences (h = 1e-6)."""
    x_next, _ = propagate(x, u_act, u_target, dt, PARAMS)
    jacobian = np.empty((ERROR_DIM, ERROR_DIM))
    for i in range(ERROR_DIM):
        e = np.zeros(ERROR_DIM)
        e[i] = 1e-6
        plus, _ = propagate(retract(x, e), u_act, u_target, dt, PARAMS)
        minus, _ = propagate(retract(x, -e), u_act, u_target, dt, PARAMS)
        jacobian[:, i] = (difference(plus, x_next) - difference(minus, x_next)) / 2e-6
    return jacobian


def test_prediction_and_nonlinear_updates_agree_with_linearizations_at_a_tiny_covariance() -> None:
    """At a tiny P the sigma points probe the maps linearly: the UKF's prediction is the plant's step of x̂ with
    P ← Φ P Φᵀ + Q for the finite-difference Φ of the integrator (the EKF's Φ = exp(F dt), F frozen at the
    start of the step, is off by ~1e-3 of the step's change), and its accelerometer and attitude updates are
    the EKF's (analytic H) to first order."""
    rng = np.random.default_rng(40)
    config = EstimatorConfig(kind=EstimatorKind.UKF, process_noise_std=(1e-9, 1e-9, 1e-9, 1e-9))  # P stays tiny
    q = np.diag(np.repeat(np.square(config.process_noise_std), 3))
    for _ in range(3):
        x, u_act, u_cmd = random_state(rng), random_wrench(rng), random_wrench(rng) * 1.05
        p0 = random_spd(rng, scale=1e-5)
        ekf, ukf = filter_pair(x, p0, u_act, config)
        x = ekf.x.copy()
        target = saturate_wrench(u_cmd, PARAMS)
        phi = discrete_error_jacobian(x, u_act, target, DT)
        x_next, u_next = propagate(x, u_act, target, DT, PARAMS)
        ekf.predict(u_cmd)
        ukf.predict(u_cmd)
        np.testing.assert_array_equal(ukf.u_act, u_next)
        assert np.abs(difference(ukf.x, x_next)).max() < 1e-9
        assert relative_error(ukf.covariance - p0, phi @ p0 @ phi.T + q - p0) < 1e-5
        assert relative_error(ukf.covariance, ekf.covariance) < 1e-5
        state = ekf.x.copy()
        accel = specific_force(state, ekf.u_act, PARAMS) + 1e-5 * rng.normal(size=3)
        attitude = quat_multiply(state[QUAT], quat_exp(1e-5 * rng.normal(size=3)))
        for method, measured, variance in (("update_accel", accel, 1e-10), ("update_attitude", attitude, 1e-10)):
            assert getattr(ekf, method)(measured, variance) and getattr(ukf, method)(measured, variance)
            moved = np.abs(difference(ekf.x, state)).max()
            assert moved > 1e-7
            assert np.abs(difference(ukf.x, ekf.x)).max() < 1e-3 * moved
            assert relative_error(ukf.covariance, ekf.covariance) < 1e-4
            state = ekf.x.copy()


def test_attitude_residual_is_evaluated_per_sigma_point() -> None:
    """A large attitude uncertainty: the UT of log(q̂_i* q_meas) differs from the EKF's linearization (the
    mean innovation is not the central residual), while a small one gives the EKF's update."""
    rng = np.random.default_rng(41)
    x = random_state(rng)
    covariance = np.diag(np.repeat([0.01, 0.01, 0.3**2, 0.01], 3))
    ekf, ukf = filter_pair(x, covariance, random_wrench(rng))
    measured = quat_multiply(ekf.x[QUAT], quat_exp(np.array([0.4, -0.3, 0.2])))
    assert ekf.update_attitude(measured, 0.05**2) and ukf.update_attitude(measured, 0.05**2)
    assert np.abs(difference(ukf.x, ekf.x)[6:9]).max() > 1e-3


# ---------------------------------------------------------------------------- against the truth


def test_noise_free_run_converges_with_every_sensor(messages: SimpleNamespace) -> None:
    """Closed-form nominal truth (test_consistency), exact measurements of every sensor (gyro, accelerometer,
    attitude, 10 Hz position, velocity) with moderate assumed σ; start 0.3 m / 0.2 m/s / 3° off with a P0
    that says so: every error shrinks by more than 10x within 2 s, nothing is rejected."""
    dt, steps = 1e-3, 2000
    config = EstimatorConfig(kind=EstimatorKind.UKF, process_noise_std=(1e-8, 1e-7, 1e-8, 1e-7),
                             initial_std=(0.3, 0.2, math.radians(3.0), 0.005))
    sensors = HELPERS.SensorSetup(gyro_std=1e-3, accel_std=1e-2, attitude_std=1e-3, position_std=0.02,
                                  position_every=100, velocity_std=0.01)
    zero_noise = np.random.default_rng(0)
    x_true = HELPERS.nominal_start()
    u_true = saturate_wrench(HELPERS.command(0.0, PARAMS), PARAMS)
    offset = np.concatenate([0.3 * np.array([0.6, -0.8, 0.0]), 0.2 * np.array([0.0, 0.6, 0.8]),
                             math.radians(3.0) * np.array([0.8, 0.0, -0.6]), np.zeros(3)])
    estimator = UnscentedEstimator(dt, PARAMS, config, x0=retract(x_true, -offset), u_act0=u_true)
    errors = []
    for k in range(steps):
        u_cmd = HELPERS.command(k * dt, PARAMS)
        x_true, u_true = propagate(x_true, u_true, saturate_wrench(u_cmd, PARAMS), dt, PARAMS)
        estimator.predict(u_cmd)
        samples = HELPERS.draw_samples(k + 1, x_true, u_true, sensors, PARAMS, NoNoise(zero_noise), messages)
        estimator.fuse(*samples)
        errors.append(difference(x_true, estimator.x))
    track = np.array(errors)
    start = np.array([np.linalg.norm(offset[3 * g:3 * g + 3]) for g in range(3)])
    final = np.array([np.linalg.norm(track[-100:, 3 * g:3 * g + 3], axis=1).max() for g in range(3)])
    print(f"UKF noise-free: |error| (position, velocity, attitude) {start} -> {final}")
    assert np.all(final < start / 10.0)
    counts = estimator.counters
    assert sum(c["rejected"] for c in counts.values()) == 0
    assert all(counts[name]["accepted"] > 0 for name in SENSORS)
    assert estimator.clamped_pivots == 0


class NoNoise:
    """A stand-in generator drawing zeros (noise-free samples through test_consistency.draw_samples)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def standard_normal(self, size: int) -> np.ndarray:
        return np.zeros(size)


NEES_RUNS = 50
NEES_DURATION_S = 0.5
NEES_BAND = tuple(chi2.ppf([0.025, 0.975], ERROR_DIM * NEES_RUNS) / NEES_RUNS)
"""χ²(12 · 50) band of the mean of 50 NEES values, (10.68, 13.40): test_consistency's band (its runs are 1 s)."""


def ukf_run(seed: tuple[int, ...], preset_flat: dict, config: EstimatorConfig, steps: int,
            messages: SimpleNamespace) -> np.ndarray:
    """test_consistency.run_once with the UKF: truth x ← propagate ⊕ w, start x0 ⊕ N(0, P0); NEES every 10th."""
    dt = preset_flat["dt"]
    sensors = HELPERS.sensors_of_preset(preset_flat, dt)
    plant_noise = np.repeat(np.asarray(preset_flat["sim.process_noise_std"]), 3)
    initial_error = np.repeat(np.asarray(preset_flat["sim.initial_error_std"]), 3)
    rng = np.random.default_rng(list(seed))
    x0 = HELPERS.nominal_start()
    u_act = saturate_wrench(HELPERS.command(0.0, PARAMS), PARAMS)
    x_true = retract(x0, initial_error * rng.standard_normal(ERROR_DIM))
    u_true = u_act.copy()
    estimator = UnscentedEstimator(dt, PARAMS, config, x0=x0, u_act0=u_act)
    out = []
    for k in range(steps):
        u_cmd = HELPERS.command(k * dt, PARAMS)
        x_true, u_true = propagate(x_true, u_true, saturate_wrench(u_cmd, PARAMS), dt, PARAMS)
        x_true = retract(x_true, plant_noise * rng.standard_normal(ERROR_DIM))
        estimator.predict(u_cmd)
        estimator.fuse(*HELPERS.draw_samples(k + 1, x_true, u_true, sensors, PARAMS, rng, messages))
        if (k + 1) % HELPERS.CHECK_EVERY == 0:
            out.append(estimator.nees(x_true))
    assert estimator.clamped_pivots == 0
    return np.array(out)


@pytest.mark.parametrize("preset", ["paper_text", "paper_code"])
def test_monte_carlo_nees_is_consistent(preset: str, messages: SimpleNamespace) -> None:
    """NEES of 50 runs of 0.5 s (the filter's own model as truth, test_consistency's set-up) in the χ² band."""
    path = HELPERS.CONFIG_DIR / f"{preset}.yaml"
    if not path.is_file():
        pytest.skip(f"preset {preset} not found")
    flat = load_params_file(path)
    config = from_params(EstimatorConfig, {**flat, "estimator.kind": "ukf"}, "estimator.")
    assert np.allclose(flat["sim.process_noise_std"], config.process_noise_std)
    steps = round(NEES_DURATION_S / flat["dt"])
    tag = sum(map(ord, preset)) + 1
    values = np.array([ukf_run((tag, run), flat, config, steps, messages) for run in range(NEES_RUNS)])
    assert np.all(np.isfinite(values))
    per_time = values.mean(axis=0)[2:]  # skip the first 20 steps, as test_consistency
    overall = float(per_time.mean())
    inside = float(np.mean((per_time >= NEES_BAND[0]) & (per_time <= NEES_BAND[1])))
    print(f"UKF {preset}: mean NEES {overall:.3f} (band {NEES_BAND[0]:.2f}..{NEES_BAND[1]:.2f}), per-time in band "
          f"{inside:.0%}, range [{per_time.min():.2f}, {per_time.max():.2f}]")
    assert NEES_BAND[0] <= overall <= NEES_BAND[1]
    assert inside >= 0.9


# ---------------------------------------------------------------------------- bookkeeping


def noisy_flight(estimator: Estimator, steps: int, messages: SimpleNamespace) -> None:
    """``steps`` steps of noisy samples of every sensor (fixed seed) along the closed-form truth."""
    rng = np.random.default_rng(77)
    sensors = HELPERS.SensorSetup(gyro_std=0.03, accel_std=0.06, attitude_std=1e-3, position_std=1.5,
                                  position_every=100, velocity_std=0.01)
    x_true = HELPERS.nominal_start()
    u_true = saturate_wrench(HELPERS.command(0.0, PARAMS), PARAMS)
    for k in range(steps):
        u_cmd = HELPERS.command(k * DT, PARAMS)
        x_true, u_true = propagate(x_true, u_true, saturate_wrench(u_cmd, PARAMS), DT, PARAMS)
        estimator.predict(u_cmd)
        estimator.fuse(*HELPERS.draw_samples(k + 1, x_true, u_true, sensors, PARAMS, rng, messages))


def test_same_inputs_give_bit_identical_estimates(messages: SimpleNamespace) -> None:
    x0, u0 = HELPERS.nominal_start(), saturate_wrench(HELPERS.command(0.0, PARAMS), PARAMS)
    runs = [UnscentedEstimator(DT, PARAMS, CONFIG, x0=x0, u_act0=u0) for _ in range(2)]
    for estimator in runs:
        noisy_flight(estimator, 300, messages)
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    np.testing.assert_array_equal(runs[0].covariance, runs[1].covariance)
    np.testing.assert_array_equal(runs[0].stats, runs[1].stats)
    np.testing.assert_array_equal(runs[0].covariance, runs[0].covariance.T)
    assert np.all(np.linalg.eigvalsh(runs[0].covariance) > 0.0)
    assert runs[0].counters["position"]["accepted"] == 3 and runs[0].counters["velocity"]["accepted"] == 300


def test_not_provided_quantities_are_skipped_and_the_gate_rejects_outliers(messages: SimpleNamespace) -> None:
    rng = np.random.default_rng(50)
    x = random_state(rng)
    estimator = UnscentedEstimator(DT, PARAMS, CONFIG, x0=x, u_act0=random_wrench(rng))
    x = estimator.x.copy()
    imu = messages.imu_message(x[RATE] + 1e-3, 1e-4, None, 0.0, None, 0.0)  # gyro only: accel, attitude -1
    estimator.fuse(imu, None, None)
    assert estimator.stats[ROW["gyro"], ACCEPTED] == 1
    assert estimator.stats[[ROW["accel"], ROW["attitude"], ROW["position"], ROW["velocity"]]].sum() == 0
    before_x, before_p = estimator.x.copy(), estimator.covariance.copy()
    outlier = messages.position_message(estimator.x[POS] + 50.0, 0.1**2)
    estimator.fuse(None, outlier, None)
    assert estimator.stats[ROW["position"], REJECTED] == 1
    assert estimator.last_nis[ROW["position"]] > estimator.gate
    np.testing.assert_array_equal(estimator.x, before_x)
    np.testing.assert_array_equal(estimator.covariance, before_p)
    estimator.count_stale("/imu", imu)
    assert estimator.counters["gyro"]["stale"] == 1


def test_factory_and_catch_up_step_the_ukf(messages: SimpleNamespace) -> None:
    config = EstimatorConfig(kind=EstimatorKind.UKF)
    estimator = make_estimator(DT, PARAMS, config)
    assert isinstance(estimator, UnscentedEstimator) and not estimator.fuses_in_kernel
    batch = StepBatch(estimator, capacity=4)
    imu = messages.imu_message(np.zeros(3), 1e-4, None, 0.0, np.array([1.0, 0.0, 0.0, 0.0]), 1e-6)
    for _ in range(3):
        batch.add(np.array([PARAMS.hover_thrust, 0.0, 0.0, 0.0]), imu, None, None)
    assert estimator.step_index == 3 and batch.count == 0 and batch.kernel_calls == 0
    assert estimator.counters["attitude"]["accepted"] == 3
    assert estimator.mean_iterations >= 1.0


def test_ukf_config_is_validated() -> None:
    with pytest.raises(ConfigError, match=r"'estimator\.ukf\.kappa' = -12\.0 is out of range"):
        from_params(EstimatorConfig, {"estimator.ukf.kappa": -12.0}, "estimator.")
    with pytest.raises(ConfigError, match=r"'estimator\.ukf\.alpha' = 0\.0 is out of range"):
        from_params(EstimatorConfig, {"estimator.ukf.alpha": 0.0}, "estimator.")
    with pytest.raises(ConfigError, match=r"estimator\.ukf\.kappa = -13\.0"):
        UkfConfig(kappa=-13.0)
    with pytest.raises(ConfigError, match=r"estimator\.ukf\.beta = -1\.0"):
        UkfConfig(beta=-1.0)
    assert from_params(EstimatorConfig, {"estimator.ukf.kappa": -11.0}, "estimator.").ukf.kappa == -11.0
