"""Tests of the right-invariant EKF on SE_2(3) (ea_estimator.iekf.InvariantEstimator).

What defines it: without noise the invariant error of two solutions under the same IMU input propagates
*exactly* with the filter's constant Φ (log-linearity, Barrau & Bonnabel 2017), at any error size; the EKF's
linearized error (its own Φ, in its own coordinates) does not. Then: the held-sample propagation is the exact
solution of the kinematics (scipy's ODE solver), Φ is scipy's expm(A dt), the exponential is scipy's expm,
the map to the EKF's error coordinates is the finite-difference Jacobian of ea_model.state.difference, each
update is the Kalman/Joseph update with a finite-difference H, the filter converges from a large error with
noise-free fixes, a Monte Carlo NEES (the plant's own RK4 truth and noise) lies in its χ² band, and a
closed-loop flight is bit-identical twice. Messages are built by the ``messages`` fixture (conftest.py).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
from ea_estimator.config import EstimatorConfig, EstimatorKind
from ea_estimator.ekf import SENSORS, Estimator, transition_matrix
from ea_estimator.ekf_kernels import ACCEPTED, REJECTED
from ea_estimator.iekf import InvariantEstimator
from ea_estimator.iekf_kernels import error_map_into, error_map_inverse_into, se23_exp_into
from ea_estimator.kinds import make_estimator
from ea_flight.flight_config import flight_config
from ea_model.dynamics import specific_force
from ea_model.integrator import propagate
from ea_model.jacobians import error_state_jacobians
from ea_model.mixer import saturate_wrench
from ea_model.rotations import quat_exp, quat_from_euler_zyx, quat_multiply, quat_normalize, rotmat_to_quat, so3_log
from ea_model.state import difference, make_state, retract
from scipy.integrate import solve_ivp
from scipy.stats import chi2

PRESET = flight_config("paper_text", {})
DT = PRESET.settings.dt
PARAMS = PRESET.vehicle
ROW = {name: i for i, name in enumerate(SENSORS)}
GRAVITY = np.array([0.0, 0.0, -PARAMS.gravity])


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def hat(xi: np.ndarray) -> np.ndarray:
    """ξ = (θ, ν, ρ) ↦ the 5x5 Lie-algebra matrix of se_2(3)."""
    out = np.zeros((5, 5))
    out[0:3, 0:3] = skew(xi[0:3])
    out[0:3, 3] = xi[3:6]
    out[0:3, 4] = xi[6:9]
    return out


def vee(m: np.ndarray) -> np.ndarray:
    return np.r_[m[2, 1], m[0, 2], m[1, 0], m[0:3, 3], m[0:3, 4]]


def group_log(m: np.ndarray) -> np.ndarray:
    """log of an SE_2(3) element by scipy's matrix logarithm (not the filter's code)."""
    return vee(np.real(scipy.linalg.logm(m)))


def state_of(group: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """The 13-state (p, v^B = Rᵀ v, q(R), ω) of a group element (ea_model's conversions)."""
    rotation = group[0:3, 0:3]
    return make_state(group[0:3, 4], rotation.T @ group[0:3, 3], rotmat_to_quat(rotation), rates)


def ideal_imu(messages: SimpleNamespace, rates: np.ndarray, force: np.ndarray, variance: float = 1e-8,
              quaternion: np.ndarray | None = None, attitude_variance: float = 0.0) -> np.ndarray:
    return messages.imu_message(np.array(rates, dtype=float), variance, np.array(force, dtype=float), variance,
                                quaternion, attitude_variance)


def lemniscate_command(t: float) -> np.ndarray:
    """A 1 s figure-eight-like excitation: thrust ±30 %, roll and pitch torques at 1 and 2 Hz, a yaw torque."""
    return np.array([PARAMS.hover_thrust * (1.0 + 0.3 * math.sin(2.0 * math.pi * t)),
                     0.03 * math.sin(2.0 * math.pi * t), 0.03 * math.sin(4.0 * math.pi * t),
                     0.01 * math.cos(2.0 * math.pi * t)])


START = make_state(np.array([1.0, -2.0, 3.0]), np.array([2.0, 0.5, -0.3]),
                   quat_from_euler_zyx(np.array([0.1, -0.2, 0.7])), np.array([0.2, -0.1, 0.3]))
AXIS = np.array([1.0, -2.0, 0.5]) / math.sqrt(5.25)
# 30° attitude, 1 m/s velocity and 5 m position error (right-invariant: X' = exp(ξ) X)
LARGE_ERROR = np.r_[math.radians(30.0) * AXIS, np.array([0.6, -0.8, 0.0]), 5.0 * np.array([0.48, 0.6, 0.64])]


# ---------------------------------------------------------------------------- the defining property


def test_invariant_error_propagates_exactly_and_the_ekf_linearization_does_not(messages: SimpleNamespace) -> None:
    """Over 1 s at the preset dt, for the IMU readings of a maneuver (rates up to ~0.3 rad/s, thrust ±30 %):
    log(X'_t X_t⁻¹) = Φ(t) ξ₀ to rounding for a 30° / 1 m/s / 5 m error, X, X' propagated by two
    InvariantEstimators (their own kernels) and Φ(t) = Φ(dt)ᵗ/ᵈᵗ the filter's own transition (= scipy's
    expm(A t)); the EKF's δ_t = Π Φ_k δ₀ (ea_estimator's transition of its Jacobians along x_t, same start,
    same error, its own coordinates) is off by > 1e-2 relative at that size, but right at 1e-4 of it."""
    steps = round(1.0 / DT)
    config = PRESET.estimator
    u0 = lemniscate_command(0.0)
    for scale, ekf_bound in ((1.0, None), (1e-4, 1e-3)):
        xi0 = scale * LARGE_ERROR
        nominal = Estimator(DT, PARAMS, config, x0=START, u_act0=u0)
        invariant = InvariantEstimator(DT, PARAMS, config, x0=START, u_act0=u0)
        perturbed_invariant = InvariantEstimator(DT, PARAMS, config, x0=START, u_act0=u0)
        perturbed_invariant.group[:] = scipy.linalg.expm(hat(xi0)) @ invariant.group
        perturbed = Estimator(DT, PARAMS, config, x0=state_of(perturbed_invariant.group, START[10:13]), u_act0=u0)
        eta0 = group_log(perturbed_invariant.group @ np.linalg.inv(invariant.group))
        delta0 = difference(perturbed.x, nominal.x)
        ekf_transition = np.eye(12)
        for k in range(steps):
            u_cmd = lemniscate_command(k * DT)
            imu = ideal_imu(messages, nominal.x[10:13], specific_force(nominal.x, nominal.u_act, PARAMS))
            for filter_ in (invariant, perturbed_invariant):
                filter_.fuse(imu)
                filter_.predict(u_cmd)
            jac_f, _ = error_state_jacobians(nominal.x, nominal.u_act, PARAMS)
            ekf_transition = transition_matrix(jac_f, DT) @ ekf_transition
            nominal.predict(u_cmd)
            perturbed.predict(u_cmd)
        # the IEKF: exact at any size
        eta_t = group_log(perturbed_invariant.group @ np.linalg.inv(invariant.group))
        predicted = np.linalg.matrix_power(invariant.transition, steps) @ eta0
        invariant_error = np.linalg.norm(eta_t - predicted) / np.linalg.norm(eta_t)
        assert invariant_error < 1e-9, f"scale {scale}: log-linearity off by {invariant_error:.2e}"
        assert np.linalg.norm(eta_t - eta0) > 0.5 * scale  # the error did evolve (gravity couples θ into ν, ρ)
        # the EKF: first-order only
        delta_t = difference(perturbed.x, nominal.x)
        ekf_error = np.linalg.norm(delta_t - ekf_transition @ delta0) / np.linalg.norm(delta_t)
        print(f"scale {scale:g}: IEKF relative error {invariant_error:.1e}, EKF linearized {ekf_error:.2e}")
        if ekf_bound is None:
            assert ekf_error > 1e-2
        else:
            assert ekf_error < ekf_bound


def test_transition_is_expm_of_the_invariant_error_dynamics() -> None:
    """Φ(dt) = expm(A dt), A = [[0, 0, 0], [[g]×, 0, 0], [0, I, 0]] (θ, ν, ρ) by scipy."""
    a = np.zeros((9, 9))
    a[3:6, 0:3] = skew(GRAVITY)
    a[6:9, 3:6] = np.eye(3)
    estimator = InvariantEstimator(DT, PARAMS, PRESET.estimator, PRESET.initial)
    np.testing.assert_allclose(estimator.transition, scipy.linalg.expm(a * DT), rtol=0.0, atol=1e-15)
    longer = InvariantEstimator(0.25, PARAMS, PRESET.estimator, PRESET.initial)
    np.testing.assert_allclose(longer.transition, scipy.linalg.expm(a * 0.25), rtol=0.0, atol=1e-13)


@pytest.mark.parametrize("rates", [np.array([0.4, -1.1, 2.3]), np.array([1e-5, 0.0, -2e-5]), np.zeros(3)])
def test_held_sample_propagation_solves_the_kinematics(messages: SimpleNamespace, rates: np.ndarray) -> None:
    """One 50 ms predict with a held sample = scipy's ODE solution of Ṙ = R[ω]×, v̇ = R f + g, ṗ = v."""
    dt = 0.05
    force = np.array([0.7, -1.2, 10.4])
    estimator = InvariantEstimator(dt, PARAMS, PRESET.estimator, x0=START, u_act0=lemniscate_command(0.0))
    start = estimator.group.copy()
    estimator.fuse(ideal_imu(messages, rates, force))
    estimator.predict(np.zeros(4))

    def kinematics(_t: float, y: np.ndarray) -> np.ndarray:
        rotation = y[0:9].reshape(3, 3)
        return np.r_[(rotation @ skew(rates)).ravel(), rotation @ force + GRAVITY, y[9:12]]

    y0 = np.r_[start[0:3, 0:3].ravel(), start[0:3, 3], start[0:3, 4]]
    solution = solve_ivp(kinematics, (0.0, dt), y0, method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    np.testing.assert_allclose(estimator.group[0:3, 0:3], solution[0:9].reshape(3, 3), rtol=0.0, atol=1e-11)
    np.testing.assert_allclose(estimator.group[0:3, 3], solution[9:12], rtol=0.0, atol=1e-11)
    np.testing.assert_allclose(estimator.group[0:3, 4], solution[12:15], rtol=0.0, atol=1e-11)


@pytest.mark.parametrize("scale", [1e-9, 1e-3, 0.2, 2.0])
def test_group_exponential_is_scipy_expm(scale: float) -> None:
    rng = np.random.default_rng(3)
    xi = scale * rng.normal(size=9)
    out, small = np.empty((5, 5)), np.empty((3, 3, 3))
    se23_exp_into(xi, out, small)
    np.testing.assert_allclose(out, scipy.linalg.expm(hat(xi)), rtol=0.0, atol=1e-14 * max(1.0, scale))


# ---------------------------------------------------------------------------- the map to the EKF's coordinates


def test_error_map_is_the_finite_difference_jacobian_and_the_published_covariance_uses_it(
        messages: SimpleNamespace) -> None:
    """M = ∂δ/∂ζ with δ = state(exp(ζ) X̂) ⊖ state(X̂) (ea_model.state.difference; central differences), M⁻¹ its
    inverse, and the published 12x12 covariance is M P Mᵀ with the ω block the gyro variance, no cross terms."""
    rng = np.random.default_rng(11)
    estimator = InvariantEstimator(DT, PARAMS, PRESET.estimator, x0=START, u_act0=lemniscate_command(0.0))
    gyro_variance = 3.7e-4
    estimator.fuse(ideal_imu(messages, [0.3, -0.2, 0.1], [0.0, 0.1, 9.9], gyro_variance))
    group = estimator.group.copy()
    x_hat = state_of(group, np.zeros(3))
    step = 1e-6
    jacobian = np.empty((12, 9))
    for j in range(9):
        plus, minus = np.zeros(9), np.zeros(9)
        plus[j], minus[j] = step, -step
        forward = difference(state_of(scipy.linalg.expm(hat(plus)) @ group, np.zeros(3)), x_hat)
        backward = difference(state_of(scipy.linalg.expm(hat(minus)) @ group, np.zeros(3)), x_hat)
        jacobian[:, j] = (forward - backward) / (2.0 * step)
    np.testing.assert_allclose(jacobian[9:12], 0.0, atol=1e-9)  # rates do not depend on ζ
    error_map, inverse_map = np.empty((9, 9)), np.empty((9, 9))
    error_map_into(group, error_map)
    error_map_inverse_into(group, inverse_map)
    np.testing.assert_allclose(error_map, jacobian[0:9], rtol=0.0, atol=1e-8)
    np.testing.assert_allclose(inverse_map @ error_map, np.eye(9), rtol=0.0, atol=1e-14)
    # the published outputs after a fuse without corrections
    a = rng.normal(size=(9, 9))
    estimator.invariant_covariance[:] = 1e-3 * (a @ a.T) + 1e-4 * np.eye(9)
    estimator.fuse(ideal_imu(messages, [0.3, -0.2, 0.1], [0.0, 0.1, 9.9], gyro_variance))
    expected = np.zeros((12, 12))
    expected[0:9, 0:9] = jacobian[0:9] @ estimator.invariant_covariance @ jacobian[0:9].T
    expected[9:12, 9:12] = gyro_variance * np.eye(3)
    np.testing.assert_allclose(estimator.covariance, expected, rtol=0.0, atol=1e-10)  # the FD Jacobian's error
    np.testing.assert_array_equal(estimator.covariance, estimator.covariance.T)
    np.testing.assert_allclose(estimator.x, state_of(group, np.array([0.3, -0.2, 0.1])), rtol=0.0, atol=1e-15)
    twist = estimator.twist_covariance()
    np.testing.assert_array_equal(twist[0:3, 3:6], 0.0)  # v^B-ω^B: what Σ̄ (eq:corr) reads


def test_start_maps_p0_into_the_invariant_error() -> None:
    """The initial published covariance is P0 = diag(initial_std²) (mapped to ζ and back) and x̂ = x0."""
    config = EstimatorConfig(initial_std=(0.3, 0.2, 0.05, 0.01))
    estimator = InvariantEstimator(DT, PARAMS, config, x0=START, u_act0=lemniscate_command(0.0))
    np.testing.assert_allclose(estimator.covariance, np.diag(np.repeat(np.square(config.initial_std), 3)),
                               rtol=1e-12, atol=1e-17)
    np.testing.assert_allclose(estimator.x, START, rtol=0.0, atol=1e-15)
    assert isinstance(make_estimator(DT, PARAMS, EstimatorConfig(kind=EstimatorKind.IEKF)), InvariantEstimator)
    assert not estimator.fuses_in_kernel


# ---------------------------------------------------------------------------- corrections


def measurement_jacobian(group: np.ndarray, model: str, step: float = 1e-6) -> np.ndarray:
    """H = ∂h(exp(ζ) X̂)/∂ζ by central differences: position p, body velocity Rᵀ v, attitude log(R̂ᵀ R)."""

    def h(m: np.ndarray) -> np.ndarray:
        if model == "position":
            return m[0:3, 4]
        if model == "velocity":
            return m[0:3, 0:3].T @ m[0:3, 3]
        return so3_log(group[0:3, 0:3].T @ m[0:3, 0:3])

    out = np.empty((3, 9))
    for j in range(9):
        plus, minus = np.zeros(9), np.zeros(9)
        plus[j], minus[j] = step, -step
        out[:, j] = (h(scipy.linalg.expm(hat(plus)) @ group) - h(scipy.linalg.expm(hat(minus)) @ group)) / (2 * step)
    return out


@pytest.mark.parametrize("model", ["position", "velocity", "attitude"])
def test_update_is_the_joseph_kalman_update_with_finite_difference_h(model: str) -> None:
    """μ = K ỹ, P⁺ = G [(I-KH) P (I-KH)ᵀ + σ² K Kᵀ] Gᵀ with G = I + ad_μ/2 and X̂⁺ = expm(μ^) X̂, H by finite
    differences of the measurement function (numpy/scipy, not the filter's code)."""
    rng = np.random.default_rng(5)
    estimator = InvariantEstimator(DT, PARAMS, PRESET.estimator, x0=START, u_act0=lemniscate_command(0.0))
    a = rng.normal(size=(9, 9))
    estimator.invariant_covariance[:] = 1e-2 * (a @ a.T) + 1e-3 * np.eye(9)
    prior, group = estimator.invariant_covariance.copy(), estimator.group.copy()
    variance = 0.04
    jac_h = measurement_jacobian(group, model)
    truth = scipy.linalg.expm(hat(0.05 * rng.normal(size=9))) @ group
    if model == "position":
        measured = truth[0:3, 4]
        residual = measured - group[0:3, 4]
        accepted = estimator.update_position(measured, variance)
    elif model == "velocity":
        measured = truth[0:3, 0:3].T @ truth[0:3, 3]
        residual = measured - group[0:3, 0:3].T @ group[0:3, 3]
        accepted = estimator.update_velocity(measured, variance)
    else:
        measured_q = rotmat_to_quat(truth[0:3, 0:3])
        residual = so3_log(group[0:3, 0:3].T @ truth[0:3, 0:3])
        accepted = estimator.update_attitude(measured_q, variance)
    assert accepted
    s = jac_h @ prior @ jac_h.T + variance * np.eye(3)
    gain = prior @ jac_h.T @ np.linalg.inv(s)
    mu = gain @ residual
    a_matrix = np.eye(9) - gain @ jac_h
    joseph = a_matrix @ prior @ a_matrix.T + variance * gain @ gain.T
    ad = np.zeros((9, 9))
    for block in range(3):
        ad[3 * block:3 * block + 3, 3 * block:3 * block + 3] = skew(mu[0:3])
    ad[3:6, 0:3], ad[6:9, 0:3] = skew(mu[3:6]), skew(mu[6:9])
    reset = np.eye(9) + 0.5 * ad
    # tolerances: the finite-difference H is good to ~1e-10
    np.testing.assert_allclose(estimator.invariant_covariance, reset @ joseph @ reset.T, rtol=0.0, atol=1e-10)
    np.testing.assert_allclose(estimator.group, scipy.linalg.expm(hat(mu)) @ group, rtol=0.0, atol=1e-10)
    assert estimator.last_nis[ROW[model]] == pytest.approx(residual @ np.linalg.solve(s, residual), rel=1e-8)
    assert np.linalg.eigvalsh(estimator.invariant_covariance).min() > 0.0


def test_gate_flags_and_fixed_order(messages: SimpleNamespace) -> None:
    """An outlier fix is rejected (x̂, P untouched); 'not provided' IMU parts are skipped; gyro and accelerometer
    are counted as inputs; the command does not enter the estimate."""
    estimator = InvariantEstimator(DT, PARAMS, PRESET.estimator, x0=START, u_act0=lemniscate_command(0.0))
    before = (estimator.group.copy(), estimator.invariant_covariance.copy())
    assert not estimator.update_position(START[0:3] + 50.0, 0.01)
    np.testing.assert_array_equal(estimator.group, before[0])
    np.testing.assert_array_equal(estimator.invariant_covariance, before[1])
    assert estimator.stats[ROW["position"], REJECTED] == 1
    assert estimator.last_nis[ROW["position"]] > estimator.gate
    estimator.fuse(messages.imu_message(None, 0.0, np.array([0.0, 0.0, 9.8]), 1e-4, None, 0.0))
    assert estimator.stats[ROW["gyro"], ACCEPTED] == 0 and estimator.stats[ROW["accel"], ACCEPTED] == 1
    assert estimator.stats[ROW["attitude"]].sum() == 0
    np.testing.assert_array_equal(estimator.inputs[3:6], [0.0, 0.0, 9.8])
    twin = InvariantEstimator(DT, PARAMS, PRESET.estimator, x0=START, u_act0=lemniscate_command(0.0))
    twin.update_position(START[0:3] + 50.0, 0.01)
    twin.fuse(messages.imu_message(None, 0.0, np.array([0.0, 0.0, 9.8]), 1e-4, None, 0.0))
    estimator.predict(np.zeros(4))
    twin.predict(np.array([30.0, 1.0, -1.0, 0.5]))
    np.testing.assert_array_equal(estimator.x, twin.x)
    np.testing.assert_array_equal(estimator.covariance, twin.covariance)


# ---------------------------------------------------------------------------- convergence, consistency


def near_hover_command(t: float, amplitude: float = 1.0) -> np.ndarray:
    return np.array([PARAMS.hover_thrust * (1.0 + amplitude * 0.02 * math.sin(2.0 * math.pi * 0.7 * t)),
                     amplitude * 2e-3 * math.sin(2.0 * math.pi * 1.3 * t),
                     amplitude * 2e-3 * math.cos(2.0 * math.pi * 0.9 * t),
                     amplitude * 5e-4 * math.sin(2.0 * math.pi * 0.5 * t)])


MOVING_START = make_state(np.array([0.0, 0.0, 1.0]), np.array([0.5, -0.1, 0.05]),
                          quat_from_euler_zyx(np.array([0.0, 0.0, 0.3])), np.zeros(3))


def test_noise_free_run_converges_to_truth(messages: SimpleNamespace) -> None:
    """The plant's RK4 truth 0.3 m / 0.2 m/s / 5° off the start, tilting and drifting under a held hover command;
    noise-free IMU (input), attitude, velocity (every step) and position fixes (10 Hz): every error component
    decays by orders of magnitude within 1 s, with no sample rejected."""
    config = EstimatorConfig(process_noise_std=(1e-7, 1e-6, 1e-7, 1e-6), initial_std=(0.3, 0.2, 0.1, 0.01))
    u_cmd = np.array([PARAMS.hover_thrust, 0.0, 0.0, 0.0])
    offset = np.r_[0.3 * np.array([0.6, 0.0, -0.8]), 0.2 * np.array([0.0, 0.8, 0.6]),
                   math.radians(5.0) * np.array([0.48, -0.6, 0.64]), np.zeros(3)]
    x_true, u_true = retract(MOVING_START, offset), u_cmd.copy()
    estimator = InvariantEstimator(DT, PARAMS, config, x0=MOVING_START, u_act0=u_cmd)
    errors = []
    for k in range(1000):
        imu = ideal_imu(messages, x_true[10:13], specific_force(x_true, u_true, PARAMS), 1e-8, x_true[6:10].copy(),
                        1e-6)
        position = messages.position_message(x_true[0:3].copy(), 1e-4) if k % 100 == 0 else None
        estimator.fuse(imu, position, messages.velocity_message(x_true[3:6].copy(), 1e-4))
        errors.append(np.abs(difference(x_true, estimator.x)))
        x_true, u_true = propagate(x_true, u_true, u_cmd, DT, PARAMS)
        estimator.predict(u_cmd)
    track = np.array(errors)
    assert np.linalg.norm(difference(MOVING_START, retract(MOVING_START, offset))[6:9]) > math.radians(4.9)
    final = track[-50:].max(axis=0)
    assert final[0:3].max() < 2e-4  # from 0.3 m
    assert final[3:6].max() < 5e-6  # from 0.2 m/s
    assert final[6:9].max() < 2e-7  # from 5° = 0.087 rad
    assert final[9:12].max() < 1e-12  # ω̂ is the (noise-free) gyro
    assert sum(int(estimator.stats[i, REJECTED]) for i in range(len(SENSORS))) == 0


NEES_RUNS = 60
NEES_DURATION_S = 1.0
NEES_EVERY = 10


def nees_run(run: int, messages: SimpleNamespace) -> np.ndarray:
    """One truth + filter run at the paper_text noise: the 12-dim NEES every NEES_EVERY steps after fusing.

    Truth as the plant makes it (ea_model.integrator.propagate, then x ← x ⊕ w, from x0 ⊕ N(0, P0)); the IMU
    (every step), AHRS and 10 Hz position fixes drawn at the preset σ and handed over as message vectors."""
    sensors, plant = PRESET.sensors, PRESET.plant
    gyro_std, accel_std = sensors.imu.gyro_std, sensors.imu.accel_std
    attitude_std, position_std = sensors.attitude.noise_std, sensors.position.noise_std
    fix_every = round(1.0 / (sensors.position.rate_hz * DT))
    w_std = np.repeat(np.asarray(plant.process_noise_std), 3)
    rng = np.random.default_rng([19, run])
    u_act = saturate_wrench(near_hover_command(0.0), PARAMS)
    x_true = retract(MOVING_START, np.repeat(np.asarray(plant.initial_error_std), 3) * rng.standard_normal(12))
    u_true = u_act.copy()
    estimator = InvariantEstimator(DT, PARAMS, PRESET.estimator, x0=MOVING_START, u_act0=u_act)
    out = []
    for k in range(round(NEES_DURATION_S / DT)):
        quaternion = quat_normalize(quat_multiply(x_true[6:10], quat_exp(attitude_std * rng.standard_normal(3))))
        imu = messages.imu_message(x_true[10:13] + gyro_std * rng.standard_normal(3), gyro_std**2,
                                   specific_force(x_true, u_true, PARAMS) + accel_std * rng.standard_normal(3),
                                   accel_std**2, quaternion, attitude_std**2)
        fix = None
        if k % fix_every == 0:
            fix = messages.position_message(x_true[0:3] + position_std * rng.standard_normal(3), position_std**2)
        estimator.fuse(imu, fix, None)
        if k % NEES_EVERY == 0:
            out.append(estimator.nees(x_true))
        u_cmd = near_hover_command(k * DT)
        x_true, u_true = propagate(x_true, u_true, saturate_wrench(u_cmd, PARAMS), DT, PARAMS)
        x_true = retract(x_true, w_std * rng.standard_normal(12))
        estimator.predict(u_cmd)
    return np.array(out)


def test_monte_carlo_nees_is_in_the_chi_square_band(messages: SimpleNamespace) -> None:
    """Mean over 60 runs of the 12-dim NEES (every 10 ms over 1 s): inside the two-sided 95 % band
    chi2.ppf([0.025, 0.975], 12·60)/60 = [10.79, 13.27] on average over the checks and at ≥ 80 % of them (the
    checks of one run are strongly correlated in time, so their in-band fraction scatters more than a binomial
    95 %: over five seed sets it was 90-100 %, means 11.5-12.7; a 4x mis-scaled IMU noise gives a mean of 25)."""
    assert np.allclose(PRESET.plant.process_noise_std, PRESET.estimator.process_noise_std)  # the premise
    assert np.allclose(PRESET.plant.initial_error_std, PRESET.estimator.initial_std)
    values = np.array([nees_run(run, messages) for run in range(NEES_RUNS)])
    low, high = chi2.ppf([0.025, 0.975], 12 * NEES_RUNS) / NEES_RUNS
    per_time = values.mean(axis=0)[1:]
    inside = float(np.mean((per_time >= low) & (per_time <= high)))
    print(f"IEKF NEES: mean {per_time.mean():.2f} (band [{low:.2f}, {high:.2f}]), {inside:.0%} of times in band")
    assert low <= float(per_time.mean()) <= high
    assert inside >= 0.8


def test_closed_loop_flight_is_bit_identical_twice() -> None:
    """A 0.3 s ROS-free flight (ea_bringup.closed_loop) with estimator.kind = iekf, twice: identical records."""
    from ea_bringup.closed_loop import run_closed_loop  # the whole stack: only in this test

    config = flight_config("paper_text", {"estimator.kind": "iekf", "sim.duration_s": 0.3})
    first, second = run_closed_loop(config), run_closed_loop(config)
    assert len(first) == len(second) > 0
    for name in ("x_true", "odometry", "u_cmd", "diagnostics"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    assert first.counters == second.counters
    assert first.counters["attitude"]["accepted"] >= len(first) > 0
    assert np.all(np.isfinite(first.odometry))
