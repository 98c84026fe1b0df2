"""Unit tests of the error-state EKF: Jacobians, discretization, Joseph update, gate, outputs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from ea_estimator.config import EstimatorConfig
from ea_estimator.ekf import (
    accel_jacobian,
    chi_square_gate,
    ekf_fuse,
    ekf_init,
    ekf_predict,
    ekf_update_accel,
    ekf_update_attitude,
    ekf_update_gyro,
    ekf_update_position,
    ekf_update_velocity,
    initial_covariance,
    nees,
    pose_covariance,
    transition_matrix,
    twist_covariance,
)
from ea_model.dynamics import specific_force
from ea_model.integrator import propagate
from ea_model.jacobians import error_state_jacobians
from ea_model.measurements import AttitudeSample, ImuSample, PositionSample, VelocitySample
from ea_model.mixer import saturate_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import quat_exp, quat_multiply, quat_to_rotmat, skew, so3_log
from ea_model.state import ERR_ATT, ERR_POS, QUAT, difference, hover_state, make_state, retract
from scipy.stats import chi2

PARAMS = VehicleParams()
CONFIG = EstimatorConfig()


def random_state(rng: np.random.Generator, speed: float = 2.0) -> np.ndarray:
    """A generic state with nonzero body velocity and rates."""
    return make_state(
        rng.normal(size=3), speed * rng.normal(size=3), rng.normal(size=4), 0.5 * rng.normal(size=3)
    )


def random_wrench(params: VehicleParams, rng: np.random.Generator) -> np.ndarray:
    """A deliverable wrench around hover (all rotor thrusts positive)."""
    return saturate_wrench(
        np.array([params.hover_thrust * (1.0 + 0.2 * rng.normal()), *(0.05 * rng.normal(size=3))]), params
    )


def random_spd(rng: np.random.Generator, n: int = 12, scale: float = 1e-2) -> np.ndarray:
    a = scale * rng.normal(size=(n, n))
    return a @ a.T + scale**2 * np.eye(n)


def state_with(x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray | None = None):
    state = ekf_init(x, np.zeros(4) if u_act is None else u_act, CONFIG)
    state.covariance = covariance.copy()
    return state


# ---------------------------------------------------------------------------- accelerometer model


@pytest.mark.parametrize("induced_drag", [0.0, 2e-4])
def test_accel_jacobian_matches_finite_differences(induced_drag):
    params = VehicleParams(induced_drag_coefficient=induced_drag)
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(10):
        x = random_state(rng)
        u = random_wrench(params, rng)
        analytic = accel_jacobian(x, u, params)
        numeric = np.empty((3, 12))
        for i in range(12):
            e = np.zeros(12)
            e[i] = h
            numeric[:, i] = (
                specific_force(retract(x, e), u, params) - specific_force(retract(x, -e), u, params)
            ) / (2.0 * h)
        scale = np.abs(analytic).max()
        assert scale > 1e-3  # drag really depends on the velocity here
        np.testing.assert_allclose(analytic, numeric, rtol=0.0, atol=1e-6 * scale)


# ---------------------------------------------------------------------------- discretization


@pytest.mark.parametrize("dt", [1e-3, 5e-3, 2e-2])
def test_transition_matrix_matches_expm_to_fourth_order(dt):
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = random_state(rng)
        jac_f, _ = error_state_jacobians(x, random_wrench(PARAMS, rng), PARAMS)
        a_norm = np.linalg.norm(jac_f * dt, 2)
        error = np.linalg.norm(transition_matrix(jac_f, dt) - scipy.linalg.expm(jac_f * dt), 2)
        # Remainder of the 3rd-order Taylor series: sum_{k>=4} |A|^k/k! <= |A|^4/24 e^|A|.
        assert error <= a_norm**4 / 24.0 * math.exp(a_norm) + 1e-15
        # ... and it is genuinely better than the 2nd-order series (the A^3/6 term is present).
        a = jac_f * dt
        second = np.eye(12) + a + a @ a / 2.0
        assert error < 0.5 * np.linalg.norm(second - scipy.linalg.expm(a), 2)


def test_transition_matrix_error_scales_as_dt_to_the_fourth():
    rng = np.random.default_rng(4)
    jac_f, _ = error_state_jacobians(random_state(rng, speed=5.0), random_wrench(PARAMS, rng), PARAMS)
    errors = [
        np.abs(transition_matrix(jac_f, dt) - scipy.linalg.expm(jac_f * dt)).max() for dt in (0.04, 0.02)
    ]
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_transition_matrix_is_the_discrete_error_jacobian_of_propagate():
    """Φ is d(propagate(x̂ ⊕ δ) ⊖ propagate(x̂))/dδ up to the O(dt²) frozen-F error."""
    rng = np.random.default_rng(5)
    dt, h = 1e-3, 1e-7
    for _ in range(3):
        x = random_state(rng)
        u_act = random_wrench(PARAMS, rng)
        u_target = random_wrench(PARAMS, rng)
        x_next, _ = propagate(x, u_act, u_target, dt, PARAMS)
        numeric = np.empty((12, 12))
        for i in range(12):
            e = np.zeros(12)
            e[i] = h
            plus, _ = propagate(retract(x, e), u_act, u_target, dt, PARAMS)
            minus, _ = propagate(retract(x, -e), u_act, u_target, dt, PARAMS)
            numeric[:, i] = (difference(plus, x_next) - difference(minus, x_next)) / (2.0 * h)
        phi = transition_matrix(error_state_jacobians(x, u_act, PARAMS)[0], dt)
        assert np.abs(phi - numeric).max() < 1e-4
        # the continuous F used as if it were discrete is wrong by O(1)
        assert np.abs(error_state_jacobians(x, u_act, PARAMS)[0] - numeric).max() > 0.5


def test_predict_follows_the_plant_and_adds_q():
    rng = np.random.default_rng(6)
    x = random_state(rng)
    u_act = random_wrench(PARAMS, rng)
    u_cmd = np.array([40.0, 0.3, -0.2, 0.05])  # beyond the rotor limits: must be saturated
    state = state_with(x, random_spd(rng), u_act)
    p0 = state.covariance.copy()
    dt = 1e-3
    jac_f, _ = error_state_jacobians(x, u_act, PARAMS)
    phi = transition_matrix(jac_f, dt)
    out = ekf_predict(state, u_cmd, dt, PARAMS, CONFIG)
    assert out is state
    x_ref, u_ref = propagate(x, u_act, saturate_wrench(u_cmd, PARAMS), dt, PARAMS)
    np.testing.assert_array_equal(state.x, x_ref)
    np.testing.assert_array_equal(state.u_act, u_ref)
    q = np.diag(np.repeat(np.square(CONFIG.process_noise_std), 3))
    np.testing.assert_allclose(state.covariance, phi @ p0 @ phi.T + q, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(state.covariance, state.covariance.T)
    assert state.time == pytest.approx(dt)


# ---------------------------------------------------------------------------- Joseph update


def test_joseph_update_is_symmetric_positive_definite_and_optimal():
    rng = np.random.default_rng(8)
    x = random_state(rng)
    for update in ("position", "velocity", "attitude", "gyro", "accel"):
        p0 = random_spd(rng)
        state = state_with(x, p0, random_wrench(PARAMS, rng))
        meas_std = 0.01
        if update == "position":
            h = np.zeros((3, 12))
            h[:, 0:3] = np.eye(3)
            ekf_update_position(state, x[0:3] + 0.01 * rng.normal(size=3), meas_std)
        elif update == "velocity":
            h = np.zeros((3, 12))
            h[:, 3:6] = np.eye(3)
            ekf_update_velocity(state, x[3:6] + 0.01 * rng.normal(size=3), meas_std)
        elif update == "attitude":
            h = np.zeros((3, 12))
            h[:, 6:9] = np.eye(3)
            ekf_update_attitude(state, quat_multiply(x[QUAT], quat_exp(0.01 * rng.normal(size=3))), meas_std)
        elif update == "gyro":
            h = np.zeros((3, 12))
            h[:, 9:12] = np.eye(3)
            ekf_update_gyro(state, x[10:13] + 0.01 * rng.normal(size=3), meas_std)
        else:
            h = accel_jacobian(x, state.u_act, PARAMS)
            ekf_update_accel(
                state, specific_force(x, state.u_act, PARAMS) + 0.01 * rng.normal(size=3), meas_std, PARAMS
            )
        p = state.covariance
        np.testing.assert_array_equal(p, p.T)
        assert np.linalg.eigvalsh(p).min() > 0.0
        # Joseph with the optimal gain equals the textbook P - P Hᵀ S⁻¹ H P, then the reset G P Gᵀ.
        s = h @ p0 @ h.T + meas_std**2 * np.eye(3)
        posterior = p0 - p0 @ h.T @ np.linalg.solve(s, h @ p0)
        delta_att = difference(state.x, x)[ERR_ATT]
        g = np.eye(12)
        g[ERR_ATT, ERR_ATT] = np.eye(3) - skew(0.5 * delta_att)
        np.testing.assert_allclose(p, g @ posterior @ g.T, rtol=1e-9, atol=1e-14)
        assert state.stats[update].accepted == 1


def test_joseph_stays_positive_definite_with_near_singular_prior():
    """Many very precise updates on an ill-conditioned P: the Joseph form keeps P SPD."""
    rng = np.random.default_rng(9)
    state = state_with(hover_state(), np.diag(np.logspace(-16, 0, 12)))
    for _ in range(200):
        ekf_update_position(state, state.x[0:3] + 1e-9 * rng.normal(size=3), 1e-9)
        ekf_update_attitude(state, state.x[QUAT], 1e-9)
        ekf_predict(state, np.array([PARAMS.hover_thrust, 0, 0, 0]), 1e-3, PARAMS, CONFIG)
    assert np.linalg.eigvalsh(state.covariance).min() > 0.0
    np.testing.assert_array_equal(state.covariance, state.covariance.T)


def test_perfect_position_measurement_zeroes_position_error():
    rng = np.random.default_rng(10)
    x_hat = random_state(rng)
    state = state_with(x_hat, random_spd(rng, scale=0.1))
    x_true = retract(x_hat, rng.multivariate_normal(np.zeros(12), state.covariance))
    ekf_update_position(state, x_true[0:3], 1e-10)
    assert np.abs(state.x[0:3] - x_true[0:3]).max() < 1e-9
    assert np.abs(state.covariance[ERR_POS, ERR_POS]).max() < 1e-18
    # correlated components move towards the truth too
    assert np.linalg.norm(difference(x_true, state.x)) < np.linalg.norm(difference(x_true, x_hat))


# ---------------------------------------------------------------------------- gate


def test_gate_threshold_is_chi_square():
    assert chi_square_gate(0.9999, 3) == pytest.approx(chi2.ppf(0.9999, 3))
    state = ekf_init(hover_state(), np.zeros(4), CONFIG)
    assert state.gate_threshold == pytest.approx(chi2.ppf(0.9999, 3))
    off = EstimatorConfig(gating_enabled=False)
    assert ekf_init(hover_state(), np.zeros(4), off).gate_threshold == math.inf


def test_outlier_is_rejected_and_nominal_accepted():
    rng = np.random.default_rng(11)
    std = 0.1
    state = ekf_init(hover_state(), np.zeros(4), CONFIG)
    sigma = math.sqrt(CONFIG.initial_std[0] ** 2 + std**2)
    x0, p0 = state.x.copy(), state.covariance.copy()
    ekf_update_position(state, state.x[0:3] + np.array([50.0 * sigma, 0.0, 0.0]), std)
    assert state.stats["position"].rejected == 1
    assert state.stats["position"].accepted == 0
    assert state.stats["position"].last_nis == pytest.approx(2500.0)
    np.testing.assert_array_equal(state.x, x0)
    np.testing.assert_array_equal(state.covariance, p0)
    # nominal innovations (drawn from the predicted innovation covariance) pass
    for _ in range(100):
        fresh = ekf_init(hover_state(), np.zeros(4), CONFIG)
        ekf_update_position(fresh, fresh.x[0:3] + sigma * rng.normal(size=3), std)
        assert fresh.stats["position"].accepted == 1
    # gating disabled through ekf_fuse: the same outlier is accepted
    off = EstimatorConfig(gating_enabled=False)
    ekf_fuse(state, [PositionSample(0.0, state.x[0:3] + np.array([50.0 * sigma, 0, 0]), std)], PARAMS, off)
    assert state.stats["position"].accepted == 1
    assert state.x[0] > 0.0


# ---------------------------------------------------------------------------- fuse order


def test_fuse_uses_fixed_order_and_skips_missing_imu_parts():
    rng = np.random.default_rng(12)
    x = random_state(rng, speed=0.5)
    u = random_wrench(PARAMS, rng)
    samples = [
        VelocitySample(0.0, x[3:6] + 0.01 * rng.normal(size=3), 0.02),
        PositionSample(0.0, x[0:3] + 0.01 * rng.normal(size=3), 0.05),
        AttitudeSample(0.0, quat_multiply(x[QUAT], quat_exp(1e-3 * rng.normal(size=3))), 1e-3),
        ImuSample(0.0, x[10:13] + 0.01 * rng.normal(size=3), 0.03,
                  specific_force(x, u, PARAMS) + 0.05 * rng.normal(size=3), 0.06),
    ]
    p0 = random_spd(rng, scale=0.05)
    a = ekf_fuse(state_with(x, p0, u), samples, PARAMS, CONFIG)
    b = state_with(x, p0, u)
    ekf_update_gyro(b, samples[3].gyro, 0.03)
    ekf_update_accel(b, samples[3].accel, 0.06, PARAMS)
    ekf_update_attitude(b, samples[2].quaternion, 1e-3)
    ekf_update_position(b, samples[1].position, 0.05)
    ekf_update_velocity(b, samples[0].velocity, 0.02)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.covariance, b.covariance)
    assert all(a.stats[name].accepted == 1 for name in ("gyro", "accel", "attitude", "position", "velocity"))

    c = ekf_fuse(state_with(x, p0, u), [ImuSample(0.0, None, 0.0, samples[3].accel, 0.06)], PARAMS, CONFIG)
    assert c.stats["gyro"].accepted == 0 and c.stats["accel"].accepted == 1


# ---------------------------------------------------------------------------- outputs


def test_twist_and_pose_covariance():
    rng = np.random.default_rng(13)
    x = random_state(rng)
    p = random_spd(rng)
    state = state_with(x, p)
    idx = np.r_[3:6, 9:12]
    np.testing.assert_array_equal(twist_covariance(state), p[np.ix_(idx, idx)])

    # pose error in ROS terms: (ξ - ξ̂, log(R R̂ᵀ)) (world axes); its Jacobian w.r.t. δ by FD
    rotation_hat = quat_to_rotmat(x[QUAT])

    def pose_error(delta):
        xt = retract(x, delta)
        return np.concatenate([xt[0:3] - x[0:3], so3_log(quat_to_rotmat(xt[QUAT]) @ rotation_hat.T)])

    jac = np.empty((6, 12))
    for i in range(12):
        e = np.zeros(12)
        e[i] = 1e-6
        jac[:, i] = (pose_error(e) - pose_error(-e)) / 2e-6
    np.testing.assert_allclose(pose_covariance(state), jac @ p @ jac.T, rtol=1e-6, atol=1e-12)


def test_nees_of_a_known_error():
    rng = np.random.default_rng(14)
    x = random_state(rng)
    p = random_spd(rng)
    delta = 0.01 * rng.normal(size=12)
    state = state_with(x, p)
    assert nees(state, retract(x, delta)) == pytest.approx(delta @ np.linalg.solve(p, delta), rel=1e-6)


def test_init_and_copy():
    state = ekf_init(hover_state(), np.array([9.5, 0, 0, 0]), CONFIG, time=2.0)
    np.testing.assert_array_equal(state.covariance, initial_covariance(CONFIG))
    assert state.time == 2.0
    snapshot = state.copy()
    ekf_update_position(state, np.array([0.01, 0, 0]), 0.1)
    assert snapshot.stats["position"].accepted == 0
    assert snapshot.x[0] == 0.0 and state.x[0] != 0.0
    assert state.counters["position"] == {"accepted": 1, "rejected": 0, "stale": 0}
    assert snapshot.counters["position"] == {"accepted": 0, "rejected": 0, "stale": 0}
