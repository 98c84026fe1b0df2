"""The disturbance-augmented EKF (estimator.disturbance_states): Jacobians, update, consistency, the disturbed plant.

The truth is simulated as in test_consistency.py, with the filter's own model: ``propagate`` with the saturated
command and x <- x ⊕ w per step, the preset's sensors, plus what only the plant knows: a body-frame force and
torque written into the external-wrench slots of the truth's packed parameters, exactly where ea_sim.plant puts
``sim.disturbance``; the accelerometer reads the specific force with that force, as ea_sim.sensors does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
from ea_estimator.config import (
    AttitudeResidual,
    CovariancePropagation,
    DisturbanceStateConfig,
    EstimatorConfig,
)
from ea_estimator.ekf import SENSORS, Estimator
from ea_estimator.ekf_disturbance import (
    AUGMENTED_DIM,
    DisturbanceEstimator,
    augmented_jacobian,
    augmented_transition,
)
from ea_estimator.kinds import make_estimator
from ea_model.config import from_params, load_params_file
from ea_model.dynamics import specific_force_into, state_derivative_into
from ea_model.integrator import propagate_into
from ea_model.jacobians import error_state_jacobians
from ea_model.mixer import saturate_wrench
from ea_model.params import P_EXTERNAL_FORCE, P_EXTERNAL_TORQUE, VehicleParams
from ea_model.rotations import quat_exp, quat_from_euler_zyx, quat_multiply, quat_normalize
from ea_model.state import ERROR_DIM, POS, QUAT, RATE, difference, make_state, retract
from scipy.stats import chi2

CONFIG_DIR = Path(__file__).resolve().parents[4] / "config"
PARAMS = VehicleParams()
DT = 1e-3
FORCE = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])  # the INDI study's force cell, body x [N]
TORQUE = np.array([0.0, 0.0, 0.0, 0.01, 0.0, 0.0])  # ... and its torque cell, body x [N m]


# ---------------------------------------------------------------------------- the truth: the filter's own model


def random_state(rng: np.random.Generator, speed: float = 2.0) -> np.ndarray:
    """A generic state with nonzero body velocity and rates."""
    return make_state(rng.normal(size=3), speed * rng.normal(size=3), rng.normal(size=4), 0.5 * rng.normal(size=3))


def random_wrench(rng: np.random.Generator) -> np.ndarray:
    """A deliverable wrench around hover."""
    return saturate_wrench(np.array([PARAMS.hover_thrust * (1.0 + 0.2 * rng.normal()), *(0.05 * rng.normal(size=3))]),
                           PARAMS)


def disturbed_packed(disturbance: np.ndarray) -> np.ndarray:
    """The vehicle's packed parameters with a body force/torque in the plant's external-wrench slots."""
    packed = PARAMS.packed.copy()
    packed[P_EXTERNAL_FORCE:P_EXTERNAL_FORCE + 3] = disturbance[0:3]
    packed[P_EXTERNAL_TORQUE:P_EXTERNAL_TORQUE + 3] = disturbance[3:6]
    return packed


def step_with(x: np.ndarray, u_act: np.ndarray, u_target: np.ndarray, disturbance: np.ndarray,
              dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of the plant's integrator under a body disturbance (allocating)."""
    x_out, u_out = np.empty(13), np.empty(4)
    propagate_into(np.asarray(x, dtype=float), np.asarray(u_act, dtype=float), np.asarray(u_target, dtype=float), dt,
                   disturbed_packed(disturbance), PARAMS.allocation, PARAMS.allocation_inverse, x_out, u_out)
    return x_out, u_out


def measured_specific_force(x: np.ndarray, u_act: np.ndarray, disturbance: np.ndarray) -> np.ndarray:
    """What the plant's accelerometer reads (noise-free): the specific force with the plant's disturbance."""
    out = np.empty(3)
    specific_force_into(x, u_act, disturbed_packed(disturbance), PARAMS.allocation, PARAMS.allocation_inverse, out)
    return out


@dataclass(frozen=True)
class Setup:
    """The preset's sensors (σ per sample, fix period in steps) and the plant noise the filter assumes."""

    gyro_std: float
    accel_std: float
    attitude_std: float
    position_std: float
    position_every: int
    plant_noise_std: np.ndarray  # 12, per step
    initial_error_std: np.ndarray  # 12


def paper_text_setup() -> tuple[Setup, EstimatorConfig]:
    """paper_text's sensor set (IMU + AHRS every step, 10 Hz fixes) and estimator, disturbance states on."""
    flat = load_params_file(CONFIG_DIR / "paper_text.yaml")
    rate = flat["sensors.imu.rate_hz"]
    assert rate * DT == 1.0 and flat["sensors.attitude.rate_hz"] * DT == 1.0
    assert flat["sensors.imu.accel_enabled"] and flat["sensors.imu.gyro_enabled"]
    setup = Setup(
        gyro_std=flat["sensors.imu.gyro_noise_density"] * math.sqrt(rate),
        accel_std=flat["sensors.imu.accel_noise_density"] * math.sqrt(rate),
        attitude_std=flat["sensors.attitude.noise_std"], position_std=flat["sensors.position.noise_std"],
        position_every=round(1.0 / (flat["sensors.position.rate_hz"] * DT)),
        plant_noise_std=np.repeat(flat["sim.process_noise_std"], 3),
        initial_error_std=np.repeat(flat["sim.initial_error_std"], 3),
    )
    config = from_params(EstimatorConfig, {**flat, "estimator.disturbance_states": True}, "estimator.")
    return setup, config


def nominal_start() -> np.ndarray:
    """Gently moving start (test_consistency's): 0.5 m/s forward, small climb, heading 0.3 rad."""
    return make_state(np.array([0.0, 0.0, 1.0]), np.array([0.5, -0.1, 0.05]),
                      quat_from_euler_zyx(np.array([0.0, 0.0, 0.3])), np.zeros(3))


def command(t: float, counter_torque: np.ndarray | None = None) -> np.ndarray:
    """Open-loop command near hover (known to the filter), plus an optional constant torque."""
    u = np.array([
        PARAMS.hover_thrust * (1.0 + 0.02 * math.sin(2.0 * math.pi * 0.7 * t)),
        2e-3 * math.sin(2.0 * math.pi * 1.3 * t),
        2e-3 * math.cos(2.0 * math.pi * 0.9 * t),
        5e-4 * math.sin(2.0 * math.pi * 0.5 * t),
    ])
    if counter_torque is not None:
        u[1:4] += counter_torque
    return u


Messages = tuple[np.ndarray, np.ndarray | None, None]


class Truth:
    """The filter's model as the truth: plant step, process noise, a disturbance (constant or a random walk)."""

    def __init__(self, seed: int, setup: Setup, disturbance: np.ndarray, messages: SimpleNamespace,
                 walk_std: np.ndarray | None = None) -> None:
        self.rng = np.random.default_rng(seed)
        self.setup = setup
        self.messages = messages
        self.u_act = saturate_wrench(command(0.0), PARAMS)
        self.x = retract(nominal_start(), setup.initial_error_std * self.rng.standard_normal(ERROR_DIM))
        self.disturbance = np.array(disturbance, dtype=float)
        self.walk_std = walk_std

    def step(self, u_cmd: np.ndarray, k: int) -> Messages:
        """Advance over step k under u_cmd; the samples of step k + 1 as message vectors."""
        s, rng = self.setup, self.rng
        self.x, self.u_act = step_with(self.x, self.u_act, saturate_wrench(u_cmd, PARAMS), self.disturbance)
        self.x = retract(self.x, s.plant_noise_std * rng.standard_normal(ERROR_DIM))
        if self.walk_std is not None:
            self.disturbance += self.walk_std * rng.standard_normal(6)
        gyro = self.x[RATE] + s.gyro_std * rng.standard_normal(3)
        accel = measured_specific_force(self.x, self.u_act, self.disturbance) + s.accel_std * rng.standard_normal(3)
        attitude = quat_normalize(quat_multiply(self.x[QUAT], quat_exp(s.attitude_std * rng.standard_normal(3))))
        imu = self.messages.imu_message(gyro, s.gyro_std**2, accel, s.accel_std**2, attitude, s.attitude_std**2)
        position = None
        if (k + 1) % s.position_every == 0:
            position = self.messages.position_message(self.x[POS] + s.position_std * rng.standard_normal(3),
                                                      s.position_std**2)
        return imu, position, None


def fly_both(seed: int, disturbance: np.ndarray, steps: int, messages: SimpleNamespace,
             counter_torque: np.ndarray | None = None, config: EstimatorConfig | None = None,
             ) -> tuple[Truth, Estimator, DisturbanceEstimator, np.ndarray]:
    """Plain EKF and augmented filter on the same samples; (truth, ekf, augmented, per-step position errors (2,))."""
    setup, augmented_config = paper_text_setup()
    augmented_config = config or augmented_config
    truth = Truth(seed, setup, disturbance, messages)
    plain = Estimator(DT, PARAMS, EstimatorConfig(), x0=nominal_start(), u_act0=truth.u_act)
    augmented = DisturbanceEstimator(DT, PARAMS, augmented_config, x0=nominal_start(), u_act0=truth.u_act)
    errors = np.empty((steps, 2))
    for k in range(steps):
        u_cmd = command(k * DT, counter_torque)
        samples = truth.step(u_cmd, k)
        for j, estimator in enumerate((plain, augmented)):
            estimator.predict(u_cmd)
            estimator.fuse(*samples)
            errors[k, j] = float(np.linalg.norm(truth.x[POS] - estimator.x[POS]))
    return truth, plain, augmented, errors


# ---------------------------------------------------------------------------- Jacobians by finite differences


def test_augmented_jacobian_matches_finite_differences_of_the_dynamics() -> None:
    """F₁₈: the EKF's F, the disturbance columns ∂δẋ/∂d by central differences of ẋ in the plant's disturbance
    slots (v̇^B by d_F/m, ω̇^B by J⁻¹ d_τ), zero disturbance rows (random walk)."""
    rng = np.random.default_rng(11)
    h = 1e-4
    for _ in range(5):
        x, u = random_state(rng), random_wrench(rng)
        disturbance = np.r_[0.5 * rng.normal(size=3), 0.01 * rng.normal(size=3)]
        jac = augmented_jacobian(x, u, PARAMS)
        np.testing.assert_array_equal(jac[0:12, 0:12], error_state_jacobians(x, u, PARAMS)[0])
        np.testing.assert_array_equal(jac[12:, :], 0.0)
        numeric = np.empty((12, 6))
        for j in range(6):
            step = np.zeros(6)
            step[j] = h
            plus, minus = np.empty(13), np.empty(13)
            state_derivative_into(x, u, disturbed_packed(disturbance + step), PARAMS.allocation,
                                  PARAMS.allocation_inverse, plus)
            state_derivative_into(x, u, disturbed_packed(disturbance - step), PARAMS.allocation,
                                  PARAMS.allocation_inverse, minus)
            derivative = (plus - minus) / (2.0 * h)
            numeric[:, j] = np.r_[0.0, 0.0, 0.0, derivative[3:6], 0.0, 0.0, 0.0, derivative[10:13]]
            assert np.abs(derivative[0:3]).max() == 0.0 and np.abs(derivative[6:10]).max() == 0.0
        np.testing.assert_allclose(jac[0:12, 12:], numeric, rtol=1e-9, atol=1e-9)
        assert numeric[3, 0] == pytest.approx(1.0 / PARAMS.mass) and numeric[9, 3] == pytest.approx(1 / 0.0159)


def test_augmented_transition_is_the_discrete_error_jacobian_of_the_disturbed_plant_step() -> None:
    """Φ₁₈ = d(step(x̂ ⊕ δ, d̂ + δd) ⊖ step(x̂, d̂))/dδ by central differences, to the O(dt²) frozen-F error; and
    Φ₁₈ is exp(F₁₈ dt) to third order (scipy's expm within the Taylor remainder bound)."""
    rng = np.random.default_rng(12)
    dt, h = 1e-3, 1e-7
    for _ in range(3):
        x, u_act, u_target = random_state(rng), random_wrench(rng), random_wrench(rng)
        disturbance = np.r_[0.5 * rng.normal(size=3), 0.01 * rng.normal(size=3)]
        x_next, _ = step_with(x, u_act, u_target, disturbance, dt)
        numeric = np.eye(AUGMENTED_DIM)
        for i in range(AUGMENTED_DIM):
            e = np.zeros(AUGMENTED_DIM)
            e[i] = h
            plus, _ = step_with(retract(x, e[0:12]), u_act, u_target, disturbance + e[12:], dt)
            minus, _ = step_with(retract(x, -e[0:12]), u_act, u_target, disturbance - e[12:], dt)
            numeric[0:12, i] = (difference(plus, x_next) - difference(minus, x_next)) / (2.0 * h)
        phi = augmented_transition(x, u_act, PARAMS, dt)
        assert np.abs(phi - numeric).max() < 1e-4
        gamma, gamma_numeric = phi[0:12, 12:], numeric[0:12, 12:]
        assert np.abs(gamma_numeric).max() > 0.05  # J⁻¹ dt ≈ 0.07: the torque columns are really there
        assert np.abs(gamma - gamma_numeric).max() < 1e-3 * np.abs(gamma_numeric).max()
        a = augmented_jacobian(x, u_act, PARAMS) * dt
        norm = np.linalg.norm(a, 2)
        assert np.linalg.norm(phi - scipy.linalg.expm(a), 2) <= norm**4 / 24.0 * math.exp(norm) + 1e-15


def test_accelerometer_model_is_the_plants_imu_with_the_disturbance_force() -> None:
    """h(x, d) equals the plant's accelerometer under its disturbance (a torque does not enter it) and H is its
    central-difference Jacobian on the 18-dim error."""
    rng = np.random.default_rng(13)
    h = 1e-6
    for _ in range(5):
        x, u = random_state(rng), random_wrench(rng)
        disturbance = np.r_[0.5 * rng.normal(size=3), 0.01 * rng.normal(size=3)]
        estimator = DisturbanceEstimator(DT, PARAMS, EstimatorConfig(disturbance_states=True), x0=x, u_act0=u)
        estimator.disturbance[:] = disturbance
        predicted, jac_h = estimator.accel_model()
        np.testing.assert_array_equal(predicted, measured_specific_force(estimator.x, u, disturbance))
        numeric = np.empty((3, AUGMENTED_DIM))
        for i in range(AUGMENTED_DIM):
            e = np.zeros(AUGMENTED_DIM)
            e[i] = h
            plus = measured_specific_force(retract(estimator.x, e[0:12]), u, disturbance + e[12:])
            minus = measured_specific_force(retract(estimator.x, -e[0:12]), u, disturbance - e[12:])
            numeric[:, i] = (plus - minus) / (2.0 * h)
        np.testing.assert_allclose(jac_h, numeric, rtol=0.0, atol=1e-6)
        np.testing.assert_allclose(jac_h[:, 12:15], np.eye(3) / PARAMS.mass, rtol=1e-12)
        np.testing.assert_array_equal(jac_h[:, 15:], 0.0)


# ---------------------------------------------------------------------------- prediction and update in closed form


def random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    a = 1e-2 * rng.normal(size=(n, n))
    return a @ a.T + 1e-4 * np.eye(n)


def test_predict_is_the_disturbed_plant_step_and_phi_p_phi_t_plus_q() -> None:
    rng = np.random.default_rng(14)
    x, u_act = random_state(rng), random_wrench(rng)
    config = EstimatorConfig(disturbance_states=True)
    estimator = DisturbanceEstimator(DT, PARAMS, config, x0=x, u_act0=u_act)
    disturbance = np.r_[0.5 * rng.normal(size=3), 0.01 * rng.normal(size=3)]
    estimator.disturbance[:] = disturbance
    p0 = random_spd(rng, AUGMENTED_DIM)
    estimator.full_covariance[:] = p0
    x_start = estimator.x.copy()
    u_cmd = np.array([40.0, 0.3, -0.2, 0.05])  # beyond the rotor limits: saturated as by the plant
    estimator.predict(u_cmd)
    x_ref, u_ref = step_with(x_start, u_act, saturate_wrench(u_cmd, PARAMS), disturbance)
    np.testing.assert_array_equal(estimator.x, x_ref)
    np.testing.assert_array_equal(estimator.u_act, u_ref)
    np.testing.assert_array_equal(estimator.disturbance, disturbance)
    phi = augmented_transition(x_start, u_act, PARAMS, DT)
    walk = config.disturbance
    q = np.diag(np.r_[np.repeat(np.square(config.process_noise_std), 3), [walk.force_std**2] * 3,
                      [walk.torque_std**2] * 3])
    np.testing.assert_allclose(estimator.full_covariance, phi @ p0 @ phi.T + q, rtol=1e-11, atol=1e-16)
    np.testing.assert_array_equal(estimator.full_covariance, estimator.full_covariance.T)
    np.testing.assert_array_equal(estimator.covariance, estimator.full_covariance[0:12, 0:12])


def reset_jacobian(delta: np.ndarray) -> np.ndarray:
    """G = blockdiag(I, I, I - [δθ/2]×, I, I) (18x18)."""
    g = np.eye(AUGMENTED_DIM)
    half = 0.5 * delta[6:9]
    g[6:9, 6:9] = np.eye(3) - np.array([[0.0, -half[2], half[1]], [half[2], 0.0, -half[0]],
                                        [-half[1], half[0], 0.0]])
    return g


@pytest.mark.parametrize("update", SENSORS)
def test_update_is_the_joseph_form_with_the_attitude_reset(update: str) -> None:
    """Each measurement against the textbook Joseph update computed with numpy in 18 dimensions: K = P Hᵀ S⁻¹,
    P⁺ = G [(I - K H) P (I - K H)ᵀ + σ² K Kᵀ] Gᵀ, x̂ ⊕ δ̂, d̂ + δ̂_d, NIS in last_nis."""
    rng = np.random.default_rng(15 + SENSORS.index(update))
    x, u = random_state(rng), random_wrench(rng)
    estimator = DisturbanceEstimator(DT, PARAMS, EstimatorConfig(disturbance_states=True, gating_enabled=False),
                                     x0=x, u_act0=u)
    estimator.disturbance[:] = np.r_[0.3 * rng.normal(size=3), 0.01 * rng.normal(size=3)]
    p0 = random_spd(rng, AUGMENTED_DIM)
    estimator.full_covariance[:] = p0
    x0, d0 = estimator.x.copy(), estimator.disturbance.copy()
    variance = 1e-3
    jac_h = np.zeros((3, AUGMENTED_DIM))
    if update == "accel":
        predicted, jac_h = estimator.accel_model()
        measurement = predicted + 0.05 * rng.normal(size=3)
        residual = measurement - predicted
        assert estimator.update_accel(measurement, variance)
    else:
        block = {"gyro": 9, "attitude": 6, "position": 0, "velocity": 3}[update]
        jac_h[:, block:block + 3] = np.eye(3)
        residual = 0.05 * rng.normal(size=3)
        if update == "attitude":
            assert estimator.update_attitude(quat_multiply(x0[QUAT], quat_exp(residual)), variance)
        else:
            measured = {"gyro": x0[RATE], "position": x0[POS], "velocity": x0[3:6]}[update] + residual
            method = {"gyro": estimator.update_gyro, "position": estimator.update_position,
                      "velocity": estimator.update_velocity}[update]
            assert method(measured, variance)
    s = jac_h @ p0 @ jac_h.T + variance * np.eye(3)
    gain = p0 @ jac_h.T @ np.linalg.inv(s)
    delta = gain @ residual
    a = np.eye(AUGMENTED_DIM) - gain @ jac_h
    g = reset_jacobian(delta)
    expected = g @ (a @ p0 @ a.T + variance * gain @ gain.T) @ g.T
    np.testing.assert_allclose(estimator.full_covariance, expected, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(estimator.x, retract(x0, delta[0:12]), rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(estimator.disturbance, d0 + delta[12:], rtol=0.0, atol=1e-13)
    assert estimator.last_nis[SENSORS.index(update)] == pytest.approx(residual @ np.linalg.solve(s, residual),
                                                                      rel=1e-9)
    np.testing.assert_array_equal(estimator.covariance, estimator.full_covariance[0:12, 0:12])
    assert np.linalg.eigvalsh(estimator.full_covariance).min() > 0.0


def test_gate_rejects_an_outlier_and_leaves_the_state_untouched() -> None:
    estimator = DisturbanceEstimator(DT, PARAMS, EstimatorConfig(disturbance_states=True), x0=nominal_start(),
                                     u_act0=np.zeros(4))
    before = (estimator.x.copy(), estimator.disturbance.copy(), estimator.full_covariance.copy())
    assert not estimator.update_position(estimator.x[POS] + 100.0, 0.01)
    for kept, now in zip(before, (estimator.x, estimator.disturbance, estimator.full_covariance), strict=True):
        np.testing.assert_array_equal(kept, now)
    assert estimator.counters["position"] == {"accepted": 0, "rejected": 1, "stale": 0}
    assert estimator.last_nis[SENSORS.index("position")] > chi2.ppf(0.9999, 3)


# ---------------------------------------------------------------------------- against the plain EKF


def test_with_a_negligible_disturbance_prior_it_is_the_plain_ekf(messages: SimpleNamespace) -> None:
    """d known to be zero (P0_d ~ 0, no random walk): the augmented filter is the EKF, state and 12x12 P."""
    _, config = paper_text_setup()
    tiny = EstimatorConfig(disturbance_states=True, disturbance=DisturbanceStateConfig(
        force_std=0.0, torque_std=0.0, initial_force_std=1e-12, initial_torque_std=1e-14))
    assert tiny.process_noise_std == config.process_noise_std
    _, plain, augmented, _ = fly_both(31, np.zeros(6), 600, messages, config=tiny)
    np.testing.assert_allclose(augmented.x, plain.x, rtol=0.0, atol=1e-10)
    np.testing.assert_allclose(augmented.covariance, plain.covariance, rtol=1e-7, atol=1e-18)
    np.testing.assert_array_equal(augmented.stats, plain.stats)
    np.testing.assert_allclose(augmented.odometry(), plain.odometry(), rtol=1e-7, atol=1e-12)


def test_without_disturbance_the_estimate_is_close_to_the_plain_ekf(messages: SimpleNamespace) -> None:
    """No disturbance, default random walk: d̂ stays near zero within 3σ, the state estimate stays within the plain
    EKF's own σ (1.5σ: the EKF, which knows d = 0, uses the accelerometer as a drag-velocity sensor that the
    augmented filter shares with d_F) of the plain EKF's, and its position error within its own 3σ."""
    _, plain, augmented, errors = fly_both(32, np.zeros(6), 2000, messages)
    assert np.all(np.abs(augmented.disturbance) < 3.0 * augmented.disturbance_std())
    gap = difference(augmented.x, plain.x)
    sigma = np.sqrt(np.diag(plain.covariance))
    print(f"|augmented - plain| / σ_plain: max {np.max(np.abs(gap) / sigma):.2f}; position error plain "
          f"{errors[-1, 0]:.3f} m, augmented {errors[-1, 1]:.3f} m")
    assert np.max(np.abs(gap) / sigma) < 1.5
    assert errors[:, 1].max() < 3.0 * math.sqrt(np.trace(augmented.covariance[0:3, 0:3]))


# ---------------------------------------------------------------------------- the disturbed plant


@pytest.mark.parametrize(("name", "disturbance"), [("force", FORCE), ("torque", TORQUE)])
def test_a_constant_disturbance_is_estimated_and_the_position_stays_bounded(
        name: str, disturbance: np.ndarray, messages: SimpleNamespace) -> None:
    """The INDI study's cells on the filter's own model: 0.5 N body force, 0.01 N m body torque. The torque is
    flown against an equal known counter-torque in the command, so that the truth hovers while the plain EKF,
    which knows only the command, predicts a roll it does not see. d̂ converges to d within 3σ; the augmented
    filter's position error stays bounded by its own 3σ while the plain EKF's drifts away."""
    counter = -disturbance[3:6] if name == "torque" else None
    truth, plain, augmented, errors = fly_both(33, disturbance, 3000, messages, counter_torque=counter)
    std = augmented.disturbance_std()
    print(f"{name}: d̂ = {np.round(augmented.disturbance, 5)} ± {np.round(std, 5)}; position error at 1/2/3 s: "
          f"plain {np.round(errors[[999, 1999, 2999], 0], 3)} m, augmented {np.round(errors[[999, 1999, 2999], 1], 3)}"
          f" m; plain EKF gate {plain.counters}")
    assert np.all(np.abs(augmented.disturbance - truth.disturbance) < 3.0 * std)
    sensitive = 0 if name == "force" else 3
    assert std[sensitive] < 0.05 * abs(disturbance[sensitive])  # converged, not merely uncertain
    position_sigma = math.sqrt(np.trace(augmented.covariance[0:3, 0:3]))
    assert errors[500:, 1].max() < 3.0 * position_sigma
    assert errors[-1, 0] > 1.0 > 5.0 * errors[-1, 1]  # the plain EKF drifts
    assert errors[-1, 0] > 2.0 * errors[1999, 0] > 0.0  # ... and keeps drifting


def test_nees_of_the_18_state_is_chi_square(messages: SimpleNamespace) -> None:
    """Truth = the filter's model with its random-walk disturbance drawn from P0_d: the mean NEES of the 18-dim
    error over RUNS runs stays inside the χ²₁₈ band, and so does the 12-dim marginal's in the χ²₁₂ band."""
    runs, steps, every = 24, 1000, 10
    setup, config = paper_text_setup()
    walk = config.disturbance
    initial = np.array([walk.initial_force_std] * 3 + [walk.initial_torque_std] * 3)
    walk_std = np.array([walk.force_std] * 3 + [walk.torque_std] * 3)
    full, marginal = np.empty((runs, steps // every)), np.empty((runs, steps // every))
    for run in range(runs):
        rng = np.random.default_rng([71, run])
        truth = Truth(1000 + run, setup, initial * rng.standard_normal(6), messages, walk_std)
        estimator = DisturbanceEstimator(DT, PARAMS, config, x0=nominal_start(), u_act0=truth.u_act)
        for k in range(steps):
            u_cmd = command(k * DT)
            samples = truth.step(u_cmd, k)
            estimator.predict(u_cmd)
            estimator.fuse(*samples)
            if (k + 1) % every == 0:
                full[run, k // every] = estimator.full_nees(truth.x, truth.disturbance)
                marginal[run, k // every] = estimator.nees(truth.x)
    band18 = chi2.ppf([0.005, 0.995], AUGMENTED_DIM * runs) / runs
    band12 = chi2.ppf([0.005, 0.995], ERROR_DIM * runs) / runs
    per_time = full.mean(axis=0)[2:]
    inside = float(np.mean((per_time >= band18[0]) & (per_time <= band18[1])))
    print(f"NEES 18: mean {per_time.mean():.2f} (band {band18.round(2)}), per-time in band {inside:.0%}; "
          f"12-marginal mean {marginal.mean(axis=0)[2:].mean():.2f} (band {band12.round(2)})")
    assert band18[0] <= per_time.mean() <= band18[1]
    assert band12[0] <= marginal.mean(axis=0)[2:].mean() <= band12[1]
    assert inside >= 0.8


# ---------------------------------------------------------------------------- plumbing


def test_runs_are_deterministic(messages: SimpleNamespace) -> None:
    first = fly_both(41, FORCE + TORQUE, 300, messages)[2]
    second = fly_both(41, FORCE + TORQUE, 300, messages)[2]
    for a, b in ((first.x, second.x), (first.disturbance, second.disturbance),
                 (first.full_covariance, second.full_covariance), (first.stats, second.stats),
                 (first.odometry(), second.odometry())):
        np.testing.assert_array_equal(a, b)


def test_the_factory_builds_it_and_the_closed_loop_flies_it() -> None:
    from ea_bringup.closed_loop import run_closed_loop
    from ea_flight.flight_config import flight_config

    config = flight_config("paper_text", {"estimator.disturbance_states": True, "sim.disturbance.force_n": [0.5, 0, 0]})
    estimator = make_estimator(config.settings.dt, config.vehicle, config.estimator, config.initial)
    assert isinstance(estimator, DisturbanceEstimator) and not estimator.fuses_in_kernel
    assert estimator.full_covariance.shape == (18, 18) and estimator.covariance.shape == (12, 12)
    record = run_closed_loop(config, 0.3)
    assert not record.stopped_reason and record.counters["accel"]["accepted"] > 250


@pytest.mark.parametrize("option", [{"covariance_propagation": CovariancePropagation.CONTINUOUS_JACOBIAN},
                                    {"attitude_residual": AttitudeResidual.PAPER_CODE_UNWRAPPED_YAW}])
def test_unsupported_public_code_options_are_refused(option: dict) -> None:
    config = EstimatorConfig(disturbance_states=True, **option)
    with pytest.raises(ValueError, match=f"estimator.{next(iter(option))}"):
        DisturbanceEstimator(DT, PARAMS, config)


def test_first_update_step_drops_early_samples(messages: SimpleNamespace) -> None:
    estimator = DisturbanceEstimator(DT, PARAMS, EstimatorConfig(disturbance_states=True, first_update_step=1),
                                     x0=nominal_start())
    estimator.fuse(messages.imu_message(np.zeros(3), 1e-3, None, 0.0, None, 0.0))
    assert estimator.stats.sum() == 0
    estimator.predict(estimator.u_act.copy())
    estimator.fuse(messages.imu_message(np.zeros(3), 1e-3, None, 0.0, None, 0.0))
    assert estimator.counters["gyro"]["accepted"] == 1
