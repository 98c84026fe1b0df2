"""Unit tests of the error-state EKF: Jacobians, discretization, Joseph update, gate, outputs.

The filter is :class:`ea_estimator.ekf.Estimator` (state in place: ``x``, ``covariance``, ``u_act``).
Measurements go in either one quantity at a time with its *variance* (``update_*``) or as the
message vectors of a step (``fuse``), built by the ``messages`` fixture (conftest.py).
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import scipy.linalg
from ea_estimator.config import EstimatorConfig
from ea_estimator.ekf import SENSORS, Estimator, chi_square_gate, transition_matrix
from ea_estimator.ekf_kernels import ACCEPTED, REJECTED, STALE, accel_measurement_into
from ea_model.dynamics import specific_force
from ea_model.integrator import propagate
from ea_model.jacobians import error_state_jacobians
from ea_model.mixer import saturate_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import quat_exp, quat_multiply, quat_to_rotmat, skew, so3_log
from ea_model.settings import InitialConditions
from ea_model.state import (
    ERR_ATT,
    ERR_POS,
    ODOM_ANGULAR,
    ODOM_LINEAR,
    ODOM_ORIENTATION_XYZW,
    ODOM_POSITION,
    QUAT,
    difference,
    hover_state,
    make_state,
    retract,
)
from scipy.stats import chi2

PARAMS = VehicleParams()
CONFIG = EstimatorConfig()
DT = 1e-3
ROW = {name: i for i, name in enumerate(SENSORS)}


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


def estimator_with(x: np.ndarray, covariance: np.ndarray, u_act: np.ndarray | None = None,
                   config: EstimatorConfig = CONFIG, dt: float = DT) -> Estimator:
    """An Estimator at x̂ = x with the given P and actuator state."""
    estimator = Estimator(dt, PARAMS, config, x0=x, u_act0=np.zeros(4) if u_act is None else u_act)
    estimator.covariance[:] = covariance
    return estimator


def accel_model(x: np.ndarray, u_act: np.ndarray, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(h(x), H) of the accelerometer as the filter computes them."""
    predicted, jac_h = np.empty(3), np.empty((3, 12))
    accel_measurement_into(x, u_act, params.packed, params.allocation, params.allocation_inverse, predicted, jac_h)
    return predicted, jac_h


# ---------------------------------------------------------------------------- accelerometer model


@pytest.mark.parametrize("induced_drag", [0.0, 2e-4])
def test_accel_jacobian_matches_finite_differences(induced_drag: float) -> None:
    params = VehicleParams(induced_drag_coefficient=induced_drag)
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(10):
        x = random_state(rng)
        u = random_wrench(params, rng)
        predicted, analytic = accel_model(x, u, params)
        np.testing.assert_array_equal(predicted, specific_force(x, u, params))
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
def test_transition_matrix_matches_expm_to_fourth_order(dt: float) -> None:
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


def test_transition_matrix_error_scales_as_dt_to_the_fourth() -> None:
    rng = np.random.default_rng(4)
    jac_f, _ = error_state_jacobians(random_state(rng, speed=5.0), random_wrench(PARAMS, rng), PARAMS)
    errors = [
        np.abs(transition_matrix(jac_f, dt) - scipy.linalg.expm(jac_f * dt)).max() for dt in (0.04, 0.02)
    ]
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_transition_matrix_is_the_discrete_error_jacobian_of_propagate() -> None:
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


def test_predict_follows_the_plant_and_adds_q() -> None:
    rng = np.random.default_rng(6)
    u_act = random_wrench(PARAMS, rng)
    u_cmd = np.array([40.0, 0.3, -0.2, 0.05])  # beyond the rotor limits: must be saturated
    estimator = estimator_with(random_state(rng), random_spd(rng), u_act)
    x, p0 = estimator.x.copy(), estimator.covariance.copy()
    phi = transition_matrix(error_state_jacobians(x, u_act, PARAMS)[0], DT)
    estimator.predict(u_cmd)
    x_ref, u_ref = propagate(x, u_act, saturate_wrench(u_cmd, PARAMS), DT, PARAMS)
    np.testing.assert_array_equal(estimator.x, x_ref)
    np.testing.assert_array_equal(estimator.u_act, u_ref)
    q = np.diag(np.repeat(np.square(CONFIG.process_noise_std), 3))
    np.testing.assert_allclose(estimator.covariance, phi @ p0 @ phi.T + q, rtol=1e-12, atol=1e-18)
    np.testing.assert_array_equal(estimator.covariance, estimator.covariance.T)
    assert estimator.time == pytest.approx(DT)


# ---------------------------------------------------------------------------- Joseph update


@pytest.mark.parametrize("update", SENSORS)
def test_joseph_update_is_symmetric_positive_definite_and_optimal(update: str) -> None:
    rng = np.random.default_rng(8 + SENSORS.index(update))
    x = random_state(rng)
    p0 = random_spd(rng)
    estimator = estimator_with(x, p0, random_wrench(PARAMS, rng))
    x = estimator.x.copy()
    variance = 0.01**2
    h = np.zeros((3, 12))
    if update == "position":
        h[:, 0:3] = np.eye(3)
        accepted = estimator.update_position(x[0:3] + 0.01 * rng.normal(size=3), variance)
    elif update == "velocity":
        h[:, 3:6] = np.eye(3)
        accepted = estimator.update_velocity(x[3:6] + 0.01 * rng.normal(size=3), variance)
    elif update == "attitude":
        h[:, 6:9] = np.eye(3)
        accepted = estimator.update_attitude(quat_multiply(x[QUAT], quat_exp(0.01 * rng.normal(size=3))), variance)
    elif update == "gyro":
        h[:, 9:12] = np.eye(3)
        accepted = estimator.update_gyro(x[10:13] + 0.01 * rng.normal(size=3), variance)
    else:
        predicted, h = accel_model(x, estimator.u_act, PARAMS)
        accepted = estimator.update_accel(predicted + 0.01 * rng.normal(size=3), variance)
    assert accepted
    p = estimator.covariance
    np.testing.assert_array_equal(p, p.T)
    assert np.linalg.eigvalsh(p).min() > 0.0
    # Joseph with the optimal gain equals the textbook P - P Hᵀ S⁻¹ H P, then the reset G P Gᵀ.
    s = h @ p0 @ h.T + variance * np.eye(3)
    posterior = p0 - p0 @ h.T @ np.linalg.solve(s, h @ p0)
    delta_att = difference(estimator.x, x)[ERR_ATT]
    g = np.eye(12)
    g[ERR_ATT, ERR_ATT] = np.eye(3) - skew(0.5 * delta_att)
    np.testing.assert_allclose(p, g @ posterior @ g.T, rtol=1e-9, atol=1e-14)
    assert estimator.stats[ROW[update], ACCEPTED] == 1
    assert estimator.stats.sum() == 1


def test_joseph_stays_positive_definite_with_near_singular_prior() -> None:
    """Many very precise updates on an ill-conditioned P: the Joseph form keeps P SPD."""
    rng = np.random.default_rng(9)
    estimator = estimator_with(hover_state(), np.diag(np.logspace(-16, 0, 12)))
    hover = np.array([PARAMS.hover_thrust, 0, 0, 0])
    for _ in range(200):
        estimator.update_position(estimator.x[0:3] + 1e-9 * rng.normal(size=3), 1e-18)
        estimator.update_attitude(estimator.x[QUAT].copy(), 1e-18)
        estimator.predict(hover)
    assert np.linalg.eigvalsh(estimator.covariance).min() > 0.0
    np.testing.assert_array_equal(estimator.covariance, estimator.covariance.T)


def test_perfect_position_measurement_zeroes_position_error() -> None:
    rng = np.random.default_rng(10)
    estimator = estimator_with(random_state(rng), random_spd(rng, scale=0.1))
    x_hat = estimator.x.copy()
    x_true = retract(x_hat, rng.multivariate_normal(np.zeros(12), estimator.covariance))
    estimator.update_position(x_true[0:3], 1e-20)
    assert np.abs(estimator.x[0:3] - x_true[0:3]).max() < 1e-9
    assert np.abs(estimator.covariance[ERR_POS, ERR_POS]).max() < 1e-18
    # correlated components move towards the truth too
    assert np.linalg.norm(difference(x_true, estimator.x)) < np.linalg.norm(difference(x_true, x_hat))


# ---------------------------------------------------------------------------- gate


@pytest.mark.parametrize("probability", [0.5, 0.9, 0.95, 0.99, 0.999, 0.9999])
@pytest.mark.parametrize("dof", [1, 2, 3, 4, 5, 6])
def test_gate_is_scipy_chi_square_quantile_to_the_bit(probability: float, dof: int) -> None:
    """The gate avoids importing scipy.stats (estimator start-up) but must be its quantile exactly."""
    assert chi_square_gate(probability, dof) == float(chi2.ppf(probability, dof))


def test_gate_threshold_is_chi_square() -> None:
    assert chi_square_gate(0.9999, 3) == pytest.approx(chi2.ppf(0.9999, 3))
    assert Estimator(DT, PARAMS, CONFIG).gate == pytest.approx(chi2.ppf(0.9999, 3))
    assert Estimator(DT, PARAMS, EstimatorConfig(gate_probability=0.99)).gate == pytest.approx(chi2.ppf(0.99, 3))
    assert Estimator(DT, PARAMS, EstimatorConfig(gating_enabled=False)).gate == math.inf


def test_outlier_is_rejected_and_nominal_accepted(messages: SimpleNamespace) -> None:
    rng = np.random.default_rng(11)
    std = 0.1
    estimator = Estimator(DT, PARAMS, CONFIG, x0=hover_state(), u_act0=np.zeros(4))
    sigma = math.sqrt(CONFIG.initial_std[0] ** 2 + std**2)
    x0, p0 = estimator.x.copy(), estimator.covariance.copy()
    outlier = estimator.x[0:3] + np.array([50.0 * sigma, 0.0, 0.0])
    assert not estimator.update_position(outlier, std**2)
    assert estimator.stats[ROW["position"], REJECTED] == 1
    assert estimator.stats[ROW["position"], ACCEPTED] == 0
    assert estimator.last_nis[ROW["position"]] == pytest.approx(2500.0)
    np.testing.assert_array_equal(estimator.x, x0)
    np.testing.assert_array_equal(estimator.covariance, p0)
    # the same outlier in a /position message through fuse: rejected alike
    estimator.fuse(None, messages.position_message(outlier, std**2), None)
    assert estimator.stats[ROW["position"], REJECTED] == 2
    np.testing.assert_array_equal(estimator.x, x0)
    # nominal innovations (drawn from the predicted innovation covariance) pass
    for _ in range(100):
        fresh = Estimator(DT, PARAMS, CONFIG, x0=hover_state(), u_act0=np.zeros(4))
        assert fresh.update_position(fresh.x[0:3] + sigma * rng.normal(size=3), std**2)
        assert fresh.stats[ROW["position"], ACCEPTED] == 1
    # gating disabled: the same outlier, fused from its message, is accepted
    off = Estimator(DT, PARAMS, EstimatorConfig(gating_enabled=False), x0=hover_state(), u_act0=np.zeros(4))
    off.fuse(None, messages.position_message(outlier, std**2), None)
    assert off.stats[ROW["position"], ACCEPTED] == 1
    assert off.x[0] > 0.0


# ---------------------------------------------------------------------------- fuse order


def test_fuse_uses_fixed_order_and_skips_missing_imu_parts(messages: SimpleNamespace) -> None:
    rng = np.random.default_rng(12)
    u = random_wrench(PARAMS, rng)
    p0 = random_spd(rng, scale=0.05)
    x = estimator_with(random_state(rng, speed=0.5), p0, u).x.copy()
    gyro, gyro_var = x[10:13] + 0.01 * rng.normal(size=3), 0.03**2
    accel, accel_var = specific_force(x, u, PARAMS) + 0.05 * rng.normal(size=3), 0.06**2
    quaternion, attitude_var = quat_multiply(x[QUAT], quat_exp(1e-3 * rng.normal(size=3))), (1e-3) ** 2
    position, position_var = x[0:3] + 0.01 * rng.normal(size=3), 0.05**2
    velocity, velocity_var = x[3:6] + 0.01 * rng.normal(size=3), 0.02**2
    imu = messages.imu_message(gyro, gyro_var, accel, accel_var, quaternion, attitude_var)

    fused = estimator_with(x, p0, u)
    fused.fuse(imu, messages.position_message(position, position_var),
               messages.velocity_message(velocity, velocity_var))
    sequential = estimator_with(x, p0, u)
    assert sequential.update_gyro(gyro, gyro_var)
    assert sequential.update_accel(accel, accel_var)
    assert sequential.update_attitude(quaternion, attitude_var)
    assert sequential.update_position(position, position_var)
    assert sequential.update_velocity(velocity, velocity_var)
    np.testing.assert_array_equal(fused.x, sequential.x)
    np.testing.assert_array_equal(fused.covariance, sequential.covariance)
    np.testing.assert_array_equal(fused.stats[:, ACCEPTED], np.ones(5))

    accel_only = estimator_with(x, p0, u)
    accel_only.fuse(messages.imu_message(accel=accel, accel_variance=accel_var))
    assert accel_only.stats[ROW["gyro"]].sum() == 0 and accel_only.stats[ROW["attitude"]].sum() == 0
    assert accel_only.stats[ROW["accel"], ACCEPTED] == 1
    nothing = estimator_with(x, p0, u)
    nothing.fuse(None, None, None)
    np.testing.assert_array_equal(nothing.x, x)
    np.testing.assert_array_equal(nothing.covariance, p0)


def test_fuse_reads_the_messages_the_sim_writes() -> None:
    """The sim's /imu, /position and /velocity vectors fuse exactly like their quantities given one by one."""
    from ea_model.sensor_schedule import sensor_schedule
    from ea_model.sensor_suite import SensorsConfig, VelocitySensorConfig
    from ea_sim.sensors import SensorSuite

    rng = np.random.default_rng(13)
    sensors = SensorsConfig(velocity=VelocitySensorConfig(enabled=True))
    suite = SensorSuite(sensors, sensor_schedule(sensors, "", DT, 1), PARAMS, seed=4)
    u = random_wrench(PARAMS, rng)
    p0 = random_spd(rng, scale=0.05)
    x = estimator_with(random_state(rng, speed=0.5), p0, u).x.copy()
    x_true = retract(x, 1e-3 * rng.normal(size=12))
    frame = suite.sample(0, x_true, u)
    assert frame.has_imu and frame.has_position and frame.has_velocity
    fused = estimator_with(x, p0, u)
    fused.fuse(frame.imu, frame.position, frame.velocity)
    sequential = estimator_with(x, p0, u)
    imu, config = frame.imu, suite.config
    sequential.update_gyro(imu[13:16], config.imu.gyro_std**2)
    sequential.update_accel(imu[25:28], config.imu.accel_std**2)
    sequential.update_attitude(np.array([imu[3], imu[0], imu[1], imu[2]]), config.attitude.noise_std**2)
    sequential.update_position(frame.position[0:3], config.position.noise_std**2)
    sequential.update_velocity(frame.velocity[0:3], config.velocity.noise_std**2)
    np.testing.assert_array_equal(fused.x, sequential.x)
    np.testing.assert_array_equal(fused.covariance, sequential.covariance)
    np.testing.assert_array_equal(fused.stats, sequential.stats)


def test_late_samples_are_counted_stale_per_quantity(messages: SimpleNamespace) -> None:
    estimator = Estimator(DT, PARAMS, CONFIG)
    x0 = estimator.x.copy()
    estimator.count_stale("imu", messages.imu_message(np.zeros(3), 1e-6, np.zeros(3), 1e-4))  # no attitude
    estimator.count_stale("/imu", messages.imu_message(quaternion_wxyz=np.array([1.0, 0, 0, 0]),
                                                        attitude_variance=1e-6))
    estimator.count_stale("position", messages.position_message(np.ones(3), 1.0))
    estimator.count_stale("velocity", messages.velocity_message(np.ones(3), 1.0))
    np.testing.assert_array_equal(estimator.stats[:, STALE], np.ones(5))
    np.testing.assert_array_equal(estimator.stats[:, [ACCEPTED, REJECTED]], 0)
    np.testing.assert_array_equal(estimator.x, x0)  # counted, not fused
    assert estimator.counters["attitude"] == {"accepted": 0, "rejected": 0, "stale": 1}


# ---------------------------------------------------------------------------- outputs


def test_twist_and_pose_covariance() -> None:
    rng = np.random.default_rng(13)
    p = random_spd(rng)
    estimator = estimator_with(random_state(rng), p)
    x = estimator.x.copy()
    idx = np.r_[3:6, 9:12]
    np.testing.assert_array_equal(estimator.twist_covariance(), p[np.ix_(idx, idx)])

    # pose error in ROS terms: (ξ - ξ̂, log(R R̂ᵀ)) (world axes); its Jacobian w.r.t. δ by FD
    rotation_hat = quat_to_rotmat(x[QUAT])

    def pose_error(delta: np.ndarray) -> np.ndarray:
        xt = retract(x, delta)
        return np.concatenate([xt[0:3] - x[0:3], so3_log(quat_to_rotmat(xt[QUAT]) @ rotation_hat.T)])

    jac = np.empty((6, 12))
    for i in range(12):
        e = np.zeros(12)
        e[i] = 1e-6
        jac[:, i] = (pose_error(e) - pose_error(-e)) / 2e-6
    np.testing.assert_allclose(estimator.pose_covariance(), jac @ p @ jac.T, rtol=1e-6, atol=1e-12)


def test_odometry_vector_carries_the_estimate() -> None:
    rng = np.random.default_rng(15)
    estimator = estimator_with(random_state(rng), random_spd(rng))
    odometry = estimator.odometry()
    x = estimator.x
    np.testing.assert_array_equal(odometry[ODOM_POSITION], x[0:3])
    np.testing.assert_array_equal(odometry[ODOM_ORIENTATION_XYZW], [x[7], x[8], x[9], x[6]])
    np.testing.assert_array_equal(odometry[ODOM_LINEAR], x[3:6])
    np.testing.assert_array_equal(odometry[ODOM_ANGULAR], x[10:13])
    assert estimator.odometry() is odometry  # one reused array


def test_nees_of_a_known_error() -> None:
    rng = np.random.default_rng(14)
    p = random_spd(rng)
    delta = 0.01 * rng.normal(size=12)
    estimator = estimator_with(random_state(rng), p)
    x = estimator.x.copy()
    assert estimator.nees(retract(x, delta)) == pytest.approx(delta @ np.linalg.solve(p, delta), rel=1e-6)


def test_init_from_the_initial_conditions_and_owned_arrays() -> None:
    x0 = hover_state(np.array([1.0, 2.0, 3.0]), yaw=0.4)
    initial = InitialConditions(state=tuple(x0), command=(9.5, 0.0, 0.0, 0.0))
    estimator = Estimator(DT, PARAMS, CONFIG, initial)
    np.testing.assert_array_equal(estimator.covariance, np.diag(np.repeat(np.square(CONFIG.initial_std), 3)))
    np.testing.assert_allclose(estimator.x, x0, atol=1e-15)
    np.testing.assert_array_equal(estimator.u_act, [9.5, 0.0, 0.0, 0.0])
    assert estimator.time == 0.0
    assert all(c == {"accepted": 0, "rejected": 0, "stale": 0} for c in estimator.counters.values())
    before = estimator.x.copy()
    assert estimator.update_position(np.array([1.01, 2.0, 3.0]), 0.01)
    assert estimator.x[0] != before[0]
    assert estimator.counters["position"] == {"accepted": 1, "rejected": 0, "stale": 0}
    # x0 / u_act0 override the initial conditions; the estimator owns its arrays
    given = hover_state(np.array([-1.0, 0.0, 0.5]))
    other = Estimator(DT, PARAMS, CONFIG, initial, x0=given, u_act0=np.zeros(4))
    given[0] = 99.0
    assert other.x[0] == -1.0 and np.all(other.u_act == 0.0)
    with pytest.raises(ValueError, match="shape"):
        Estimator(DT, PARAMS, CONFIG, x0=np.zeros(12))
    with pytest.raises(ValueError, match="shape"):
        Estimator(DT, PARAMS, CONFIG, u_act0=np.zeros(3))
