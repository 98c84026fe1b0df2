"""Physics and maths of the shared model: equilibria, drag, Jacobians, mixer, rotations, RK4 (``propagate``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_model.config import ConfigError, from_params, load_params_file
from ea_model.dynamics import aero_force, load_factor, specific_force, state_derivative
from ea_model.integrator import actuator_step, lag_factor, propagate
from ea_model.jacobians import error_state_jacobians
from ea_model.mixer import (
    allocation_matrix,
    is_saturated,
    rotor_thrusts_to_wrench,
    saturate_wrench,
    wrench_to_rotor_thrusts,
)
from ea_model.params import ActuatorLag, DampingLaw, Saturation, VehicleParams
from ea_model.rotations import (
    euler_zyx_from_quat,
    euler_zyx_from_rotmat,
    quat_exp,
    quat_from_euler_zyx,
    quat_log,
    quat_to_rotmat,
    rotmat_from_euler_zyx,
    rotmat_to_quat,
    skew,
    so3_exp,
)
from ea_model.state import POS, QUAT, RATE, VEL, difference, hover_state, retract
from hypothesis import given, settings
from hypothesis import strategies as st

PARAMS = VehicleParams()
CONFIG_DIR = __import__("pathlib").Path(__file__).resolve().parents[4] / "config"


def random_state(rng: np.random.Generator, speed: float = 5.0) -> np.ndarray:
    x = hover_state()
    return retract(x, np.concatenate([
        rng.normal(0, 3, 3), rng.normal(0, speed, 3), rng.normal(0, 0.8, 3), rng.normal(0, 2, 3)
    ]))


def test_hover_thrust_gives_zero_acceleration() -> None:
    x = hover_state(np.array([1.0, -2.0, 3.0]), yaw=0.7)
    xdot = state_derivative(x, np.array([PARAMS.mass * PARAMS.gravity, 0, 0, 0]), PARAMS)
    np.testing.assert_allclose(xdot, 0.0, atol=1e-12)
    # and the accelerometer reads +g along body z at rest: the load factor is one g.
    np.testing.assert_allclose(load_factor(x, np.array([PARAMS.hover_thrust, 0, 0, 0]), PARAMS), [0, 0, 1])


def test_free_fall_from_rest_is_gravity() -> None:
    x = hover_state(yaw=0.3)
    x[QUAT] = quat_from_euler_zyx(np.array([0.4, -0.2, 0.3]))
    xdot = state_derivative(x, np.zeros(4), PARAMS)
    world_acceleration = quat_to_rotmat(x[QUAT]) @ xdot[VEL]  # omega = 0, so a^I = R v_dot^B
    np.testing.assert_allclose(world_acceleration, [0, 0, -PARAMS.gravity], atol=1e-12)
    np.testing.assert_allclose(specific_force(x, np.zeros(4), PARAMS), 0.0, atol=1e-15)
    # 1 s of drag-free fall drops g/2 (RK4 is exact for a constant acceleration)
    vacuum = VehicleParams(drag_area_xy=0.0, drag_area_z=0.0)
    u_act = np.zeros(4)
    for _ in range(100):
        x, u_act = propagate(x, u_act, np.zeros(4), 0.01, vacuum)
    np.testing.assert_allclose(x[POS], [0, 0, -0.5 * PARAMS.gravity], atol=1e-9)


@given(st.lists(st.floats(-30, 30, allow_subnormal=False), min_size=3, max_size=3))
def test_drag_opposes_velocity(components: list[float]) -> None:
    velocity = np.array(components)
    force = aero_force(velocity, PARAMS)
    assert float(force @ velocity) <= 0.0
    if np.linalg.norm(velocity) > 1e-3:
        assert float(force @ velocity) < 0.0
        # quadratic law: doubling the speed quadruples the drag
        np.testing.assert_allclose(aero_force(2 * velocity, PARAMS), 4 * force, rtol=1e-12)


def test_rotational_damping_opposes_rates() -> None:
    x = hover_state()
    x[RATE] = [3.0, -2.0, 1.0]
    torque_free = state_derivative(x, np.array([PARAMS.hover_thrust, 0, 0, 0]), PARAMS)[RATE]
    no_damping = VehicleParams(drag_area_xy=0.0, drag_area_z=0.0)
    undamped = state_derivative(x, np.array([PARAMS.hover_thrust, 0, 0, 0]), no_damping)[RATE]
    damping_torque = PARAMS.inertia_matrix @ (torque_free - undamped)
    assert float(damping_torque @ x[RATE]) < 0.0


def _right_jacobian_inverse(phi: np.ndarray) -> np.ndarray:
    angle = np.linalg.norm(phi)
    k = skew(phi)
    if angle < 1e-9:
        return np.eye(3) + 0.5 * k
    coefficient = 1.0 / angle**2 - (1.0 + math.cos(angle)) / (2.0 * angle * math.sin(angle))
    return np.eye(3) + 0.5 * k + coefficient * k @ k


def error_rate(x_hat: np.ndarray, delta: np.ndarray, u_hat: np.ndarray, du: np.ndarray) -> np.ndarray:
    """Exact time derivative of the error coordinates when x = x_hat ⊕ delta, u = u_hat + du."""
    x = retract(x_hat, delta)
    f_true = state_derivative(x, u_hat + du, PARAMS)
    f_hat = state_derivative(x_hat, u_hat, PARAMS)
    attitude_error = delta[6:9]
    relative = so3_exp(attitude_error)
    out = np.empty(12)
    out[0:3] = f_true[POS] - f_hat[POS]
    out[3:6] = f_true[VEL] - f_hat[VEL]
    out[6:9] = _right_jacobian_inverse(attitude_error) @ (x[RATE] - relative.T @ x_hat[RATE])
    out[9:12] = f_true[RATE] - f_hat[RATE]
    return out


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("induced_drag", [0.0, 2e-4])
@pytest.mark.parametrize("damping_law", ["linear", "speed_scaled"])
def test_analytic_jacobians_match_central_differences(seed: int, induced_drag: float, damping_law: str) -> None:
    global PARAMS
    rng = np.random.default_rng(seed)
    saved, PARAMS = PARAMS, VehicleParams(induced_drag_coefficient=induced_drag,
                                          rotational_damping_law=DampingLaw(damping_law))
    try:
        x = random_state(rng)
        thrusts = rng.uniform(0.5, 4.0, 4)  # every rotor spinning: the induced-drag term is smooth
        u = rotor_thrusts_to_wrench(thrusts, PARAMS)
        jac_f, jac_g = error_state_jacobians(x, u, PARAMS)
        h = 1e-6
        fd_f = np.column_stack([
            (error_rate(x, h * e, u, np.zeros(4)) - error_rate(x, -h * e, u, np.zeros(4))) / (2 * h)
            for e in np.eye(12)
        ])
        fd_g = np.column_stack([
            (error_rate(x, np.zeros(12), u, h * e) - error_rate(x, np.zeros(12), u, -h * e)) / (2 * h)
            for e in np.eye(4)
        ])
    finally:
        PARAMS = saved
    assert np.linalg.norm(jac_f - fd_f) <= 1e-6 * np.linalg.norm(jac_f)
    assert np.linalg.norm(jac_g - fd_g) <= 1e-6 * np.linalg.norm(jac_g)


def test_mixer_round_trip_and_geometry() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        thrusts = rng.uniform(0, PARAMS.max_rotor_thrust, 4)
        wrench = rotor_thrusts_to_wrench(thrusts, PARAMS)
        np.testing.assert_allclose(wrench_to_rotor_thrusts(wrench, PARAMS), thrusts, rtol=1e-12, atol=1e-12)
    # torques from r x F of rotors at (±l/√2, ±l/√2): 1 front-right, 2 rear-right, 3 rear-left, 4 front-left
    d = PARAMS.arm_length / math.sqrt(2)
    positions = np.array([[d, -d, 0], [-d, -d, 0], [-d, d, 0], [d, d, 0]])
    for i in range(4):
        torque = np.cross(positions[i], [0, 0, 1.0])
        np.testing.assert_allclose(allocation_matrix(PARAMS)[1:3, i], torque[:2], atol=1e-15)
    # yaw: reaction torque k_M Omega^2 = (k_M / k_T) T with alternating signs (eq:drag_torque)
    np.testing.assert_allclose(
        allocation_matrix(PARAMS)[3], [(-1) ** i * PARAMS.torque_constant / PARAMS.thrust_constant
                                       for i in range(1, 5)], rtol=1e-12)


def test_saturation_keeps_rotors_within_limits() -> None:
    wrench = saturate_wrench(np.array([100.0, 5.0, -5.0, 2.0]), PARAMS)
    thrusts = wrench_to_rotor_thrusts(wrench, PARAMS)
    assert np.all(thrusts >= -1e-12) and np.all(thrusts <= PARAMS.max_rotor_thrust + 1e-12)
    feasible = np.array([PARAMS.hover_thrust, 0.01, -0.02, 0.001])
    np.testing.assert_allclose(saturate_wrench(feasible, PARAMS), feasible, rtol=1e-12)


@settings(max_examples=200, deadline=None)  # the first example loads the compiled kernels
@given(
    st.floats(-math.pi + 1e-6, math.pi - 1e-6),
    st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3),
    st.floats(-math.pi + 1e-6, math.pi - 1e-6),
)
def test_rotation_round_trips(roll: float, pitch: float, yaw: float) -> None:
    euler = np.array([roll, pitch, yaw])
    rotation = rotmat_from_euler_zyx(euler)
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(euler_zyx_from_rotmat(rotation), euler, atol=1e-8)
    q = quat_from_euler_zyx(euler)
    np.testing.assert_allclose(quat_to_rotmat(q), rotation, atol=1e-12)
    np.testing.assert_allclose(quat_to_rotmat(rotmat_to_quat(rotation)), rotation, atol=1e-12)
    np.testing.assert_allclose(euler_zyx_from_quat(q), euler, atol=1e-8)
    phi = quat_log(q)
    np.testing.assert_allclose(quat_to_rotmat(quat_exp(phi)), rotation, atol=1e-12)


def test_retract_difference_round_trip() -> None:
    rng = np.random.default_rng(5)
    x = random_state(rng)
    delta = rng.normal(0, 0.5, 12)
    np.testing.assert_allclose(difference(retract(x, delta), x), delta, atol=1e-12)


def test_rk4_is_fourth_order() -> None:
    """Halving the step cuts the error of a rotating, thrusting flight by ~16."""
    x0 = hover_state()
    x0[RATE] = [0.5, -0.3, 0.8]
    x0[VEL] = [2.0, 0.0, 0.5]
    u = np.array([PARAMS.hover_thrust * 1.2, 0.002, -0.001, 0.0005])

    def run(dt: float) -> np.ndarray:
        x, u_act = x0.copy(), u.copy()
        for _ in range(round(0.5 / dt)):
            x, u_act = propagate(x, u_act, u, dt, PARAMS)
        return x

    reference = run(0.5 / 4096)
    errors = [np.linalg.norm(difference(run(dt), reference)) for dt in (0.5 / 32, 0.5 / 64)]
    assert 12.0 < errors[0] / errors[1] < 20.0


def test_actuator_lag_reaches_63_percent_in_one_time_constant() -> None:
    x, u_act = hover_state(), np.zeros(4)
    target = np.array([PARAMS.hover_thrust, 0, 0, 0])
    for _ in range(5):
        x, u_act = propagate(x, u_act, target, 0.001, PARAMS)
    assert u_act[0] / target[0] == pytest.approx(1 - math.exp(-1), rel=1e-12)


def test_rk4_integrates_the_roll_rate_decay_like_the_exponential() -> None:
    """A pure roll rate decays as p(t) = p0 exp(-(D_x/J_x) t) (gyroscopic terms vanish, q = r = 0).

    With the damping raised so that D_x/J_x = 1/s, ten steps of 0.1 s must give exp(-1) to 1e-6,
    what the RK4 of the old generic helper achieved on y' = -y.
    """
    base = VehicleParams()
    params = VehicleParams(drag_area_xy=base.inertia[0] / (0.5 * base.air_density * base.arm_length**2))
    rate = params.rotational_damping[0] / params.inertia[0]
    assert rate == pytest.approx(1.0, rel=1e-12)
    x, u_act = hover_state(), np.zeros(4)
    x[RATE] = [0.8, 0.0, 0.0]
    for _ in range(10):
        x, u_act = propagate(x, u_act, np.zeros(4), 0.1, params)
    assert x[10] == pytest.approx(0.8 * math.exp(-1.0), rel=1e-6)
    np.testing.assert_array_equal(x[11:13], 0.0)


@pytest.mark.parametrize("lag", ["exact", "euler"])
def test_actuator_step_is_the_first_order_lag(lag: str) -> None:
    """exact: u(t+dt) = u_target + (u - u_target) e^(-dt/tau) for a held target; euler (public code):
    u + (dt/tau)(u_target - u). propagate advances u_act the same way."""
    params = VehicleParams(actuator_lag=ActuatorLag(lag))
    u_act = np.array([3.0, 0.01, -0.02, 0.003])
    target = np.array([params.hover_thrust, -0.01, 0.0, 0.001])
    dt = 0.002
    tau = params.actuator_time_constant
    decay = math.exp(-dt / tau) if lag == "exact" else 1.0 - dt / tau
    expected = target + (u_act - target) * decay
    assert lag_factor(dt, tau) == pytest.approx(1.0 - math.exp(-dt / tau), rel=1e-15)
    np.testing.assert_allclose(actuator_step(u_act, target, dt, params), expected, rtol=1e-15, atol=1e-15)
    _, u_next = propagate(hover_state(), u_act, target, dt, params)
    np.testing.assert_allclose(u_next, expected, rtol=1e-15, atol=1e-15)


def test_euler_lag_holds_the_new_wrench_over_the_step() -> None:
    """With actuator_lag = euler the rigid body sees u_act(t+dt) held over [t, t+dt] (the public code)."""
    params = VehicleParams(actuator_lag=ActuatorLag.EULER)
    x = hover_state()
    x[VEL] = [1.0, -0.5, 0.2]
    u_act = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
    target = np.array([1.2 * params.hover_thrust, 1e-3, 0.0, 0.0])
    held = actuator_step(u_act, target, 0.001, params)
    x_next, u_next = propagate(x, u_act, target, 0.001, params)
    np.testing.assert_array_equal(u_next, held)
    x_held, _ = propagate(x, held, held, 0.001, VehicleParams())  # exact lag with target = state: held exactly
    np.testing.assert_allclose(x_next, x_held, rtol=0.0, atol=1e-15)


def test_wrench_box_clips_each_component_on_its_own() -> None:
    """saturation = wrench_box (the public code's u_sat.m): no mixer, every component to its own range."""
    params = VehicleParams(saturation=Saturation.WRENCH_BOX, box_thrust_range=(0.5, 19.0),
                           box_torque_limit=(0.9, 0.8, 0.1))
    inside = np.array([9.0, 0.5, -0.7, 0.05])
    np.testing.assert_array_equal(saturate_wrench(inside, params), inside)
    assert not is_saturated(inside, params)
    outside = np.array([25.0, -2.0, 0.85, -0.3])
    np.testing.assert_array_equal(saturate_wrench(outside, params), [19.0, -0.9, 0.8, -0.1])
    assert is_saturated(outside, params)
    np.testing.assert_array_equal(saturate_wrench(np.array([0.0, 0.0, 0.0, 0.0]), params), [0.5, 0.0, 0.0, 0.0])
    with pytest.raises(ConfigError, match=r"vehicle\.box_thrust_range"):
        VehicleParams(box_thrust_range=(2.0, 1.0))


@pytest.mark.parametrize("saturation", [Saturation.ROTOR, Saturation.WRENCH_BOX])
def test_max_collective_thrust_is_what_saturation_delivers(saturation: Saturation) -> None:
    """The thrust limit the feasibility check and the pages use is the one the saturation really delivers."""
    params = VehicleParams(saturation=saturation, box_thrust_range=(0.5, 19.0))
    delivered = saturate_wrench(np.array([1e3, 0.0, 0.0, 0.0]), params)[0]
    assert delivered == pytest.approx(params.max_collective_thrust, rel=1e-12)
    expected = 19.0 if saturation == Saturation.WRENCH_BOX else 4 * params.thrust_constant * params.max_rotor_speed**2
    assert params.max_collective_thrust == pytest.approx(expected, rel=1e-12)


def test_presets_load_and_validate() -> None:
    for preset in ("paper_text", "paper_code"):
        flat = load_params_file(CONFIG_DIR / f"{preset}.yaml")
        assert from_params(VehicleParams, flat, "vehicle.") == VehicleParams()
    with pytest.raises(ConfigError, match=r"vehicle\.mass.*0.0.*allowed \(0.0, inf\]"):
        from_params(VehicleParams, {"vehicle.mass": 0.0}, "vehicle.")
    with pytest.raises(ConfigError, match=r"vehicle\.inertia.*3"):
        from_params(VehicleParams, {"vehicle.inertia": [1.0, 2.0]}, "vehicle.")
    with pytest.raises(ConfigError, match="expected a number"):
        from_params(VehicleParams, {"vehicle.arm_length": "long"}, "vehicle.")


def test_saturation_priority_thrust_then_roll_pitch_then_yaw() -> None:
    hover = PARAMS.hover_thrust
    # a yaw demand far beyond authority leaves thrust and roll/pitch untouched
    out = saturate_wrench(np.array([hover, 0.01, -0.01, 5.0]), PARAMS)
    np.testing.assert_allclose(out[:3], [hover, 0.01, -0.01], rtol=1e-12)
    assert 0.0 < out[3] < 5.0
    thrusts = wrench_to_rotor_thrusts(out, PARAMS)
    assert min(thrusts.min(), PARAMS.max_rotor_thrust - thrusts.max()) == pytest.approx(0.0, abs=1e-12)
    # an infeasible roll/pitch demand is scaled along its direction, keeping thrust
    out = saturate_wrench(np.array([hover, 3.0, 1.0, 0.0]), PARAMS)
    assert out[0] == pytest.approx(hover, rel=1e-12)
    assert out[1] / out[2] == pytest.approx(3.0, rel=1e-9)
