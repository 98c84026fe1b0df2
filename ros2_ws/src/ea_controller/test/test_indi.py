"""(EA-)INDI increment (eq:u_EA), saturation, actuator model, control period and mode switching.

The controller is :class:`ea_controller.indi.Controller` (state in place: ``u_act``, ``u_cmd``, ``nu``,
``diagnostics``). ``step_from_state(x̂, Σ, ReferenceState)`` is its test entry point; the graph and the
loop call ``step(odometry, setpoint)`` with the message vectors, checked here to be the same step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from ea_controller.awareness import correlation_matrix
from ea_controller.config import ControllerConfig, Mode
from ea_controller.control_kernels import input_pinv_into
from ea_controller.diagnostics import D_EA, D_EA_CHANGE, D_SATURATED
from ea_controller.indi import Controller, constant_input_pinv, hover_wrench, indi_command
from ea_controller.virtual_input import lqr_gain, virtual_input_flatness, virtual_input_lqr
from ea_model.dynamics import acceleration_rows, aero_force
from ea_model.integrator import actuator_step, propagate
from ea_model.jacobians import acceleration_input_jacobian
from ea_model.mixer import is_saturated, wrench_to_rotor_thrusts
from ea_model.params import ActuatorLag, VehicleParams
from ea_model.reference_state import ReferenceState
from ea_model.rotations import quat_from_euler_zyx
from ea_model.settings import InitialConditions
from ea_model.state import ODOM_SIZE, ODOM_TWIST_COVARIANCE, hover_state, make_state, state_to_odometry_into

LemniscateFactory = Callable[..., Any]  # conftest.Lemniscate (a conftest cannot be imported by name)
HoverFactory = Callable[..., ReferenceState]
DT = 1e-3


def moving_state(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_state(
        rng.normal(size=3), rng.normal(size=3) * 2.0,
        quat_from_euler_zyx(rng.uniform(-0.4, 0.4, size=3)), rng.normal(size=3) * 0.5,
    )


def correlated_covariance(seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(6, 6))
    return a @ a.T + 0.1 * np.eye(6)


def feasible_wrench(params: VehicleParams, rng: np.random.Generator) -> np.ndarray:
    return np.array([params.hover_thrust * rng.uniform(0.8, 1.2), *rng.normal(size=3) * 0.01])


def controller(params: VehicleParams, u_act0: np.ndarray, **config: Any) -> Controller:
    """A Controller of ControllerConfig() with the given fields, actuator model at u_act0."""
    return Controller(DT, params, dataclasses.replace(ControllerConfig(), **config), u_act0=u_act0)


def pinv_at(x: np.ndarray, u: np.ndarray, params: VehicleParams) -> np.ndarray:
    """ĝ^† as the controller's kernel computes it at (x̂, u_{k-1})."""
    out = np.empty((4, 6))
    input_pinv_into(x, u, params.packed, params.allocation, params.allocation_inverse, constant_input_pinv(params),
                    out)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_one_step_delivers_the_demand_on_the_actuated_rows(params: VehicleParams, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = moving_state(seed)
    u_prev = feasible_wrench(params, rng)
    nu = rng.normal(size=6) * np.array([1.0, 1.0, 1.0, 2.0, 2.0, 0.3])
    for sigma in (None, correlated_covariance(seed)):
        u_cmd, diagnostics = indi_command(x, u_prev, nu, sigma, params)
        assert not diagnostics.saturated
        achieved = acceleration_rows(x, u_cmd, params)  # exact model, command applied without lag
        expected = nu if sigma is None else nu + diagnostics.awareness
        np.testing.assert_allclose(achieved[[2, 3, 4, 5]], expected[[2, 3, 4, 5]], atol=1e-9)


def test_one_controller_step_delivers_the_flatness_demand(
    params: VehicleParams, make_lemniscate: LemniscateFactory,
) -> None:
    lem = make_lemniscate()
    ref = lem(1.7)
    x = ref.state13()
    x[0:3] += np.array([0.1, -0.05, 0.08])  # some tracking error, so ν carries feedback too
    u_act = np.array([ref.thrust, 0.001, -0.002, 0.0005])
    control = controller(params, u_act)
    u_cmd = control.step_from_state(x, None, ref).copy()
    assert not control.saturated
    np.testing.assert_allclose(control.nu, virtual_input_flatness(x, ref, ControllerConfig().flatness, params),
                               rtol=1e-13, atol=1e-13)
    achieved = acceleration_rows(x, u_cmd, params)
    np.testing.assert_allclose(achieved[2:6], control.nu[2:6], atol=1e-9)
    np.testing.assert_allclose(control.u_act, actuator_step(u_act, u_cmd, DT, params), atol=0)
    np.testing.assert_array_equal(control.u_cmd, u_cmd)


def test_on_the_reference_the_command_is_the_flat_wrench(
    params: VehicleParams, make_lemniscate: LemniscateFactory,
) -> None:
    """Zero error: thrust = m|a + g e_z| - drag_z, torque = J ω̇ + ω × J ω + D_ω ω (Euler)."""
    ref = make_lemniscate()(3.3)
    u_cmd = controller(params, hover_wrench(params)).step_from_state(ref.state13(), None, ref)
    drag_z = aero_force(ref.body_velocity, params)[2]
    w = ref.body_rates
    inertia = params.inertia_matrix
    torque = inertia @ ref.body_angular_acceleration + np.cross(w, inertia @ w)
    torque += params.rotational_damping * w
    np.testing.assert_allclose(u_cmd[0], ref.thrust - drag_z, rtol=1e-11)
    np.testing.assert_allclose(u_cmd[1:], torque, atol=1e-11)


def test_indi_equals_ndi_when_the_model_is_affine(params: VehicleParams) -> None:
    """With ẋ̂ from the model at u_{k-1} and constant ĝ, the increment cancels u_{k-1}."""
    rng = np.random.default_rng(7)
    x = moving_state(7)
    nu = rng.normal(size=6)
    ndi = np.linalg.pinv(acceleration_input_jacobian(x, np.zeros(4), params)) @ (
        nu - acceleration_rows(x, np.zeros(4), params)
    )
    for _ in range(3):
        u_cmd, _ = indi_command(x, feasible_wrench(params, rng), nu, None, params)
        np.testing.assert_allclose(u_cmd, ndi, rtol=1e-12, atol=1e-12)


def test_ea_changes_the_command_by_minus_pinv_offdiag_correlation_xdot(params: VehicleParams) -> None:
    rng = np.random.default_rng(11)
    x = moving_state(11)
    u_prev = feasible_wrench(params, rng)
    nu = rng.normal(size=6)
    sigma = correlated_covariance(11)
    baseline, diag_b = indi_command(x, u_prev, nu, None, params)
    aware, diag_e = indi_command(x, u_prev, nu, sigma, params)
    xdot = acceleration_rows(x, u_prev, params)
    corr = correlation_matrix(sigma)
    offdiag = corr - np.diag(np.diag(corr))
    pinv = np.linalg.pinv(acceleration_input_jacobian(x, u_prev, params))
    np.testing.assert_allclose(aware - baseline, -pinv @ offdiag @ xdot, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(diag_e.values[D_EA_CHANGE:D_EA_CHANGE + 4], -pinv @ offdiag @ xdot, rtol=1e-10,
                               atol=1e-12)  # the diagnostics report the change per channel
    assert diag_b.mode == "baseline" and diag_b.awareness_norm == 0.0 and math.isnan(diag_b.det_correlation)
    assert diag_e.mode == "ea"
    assert diag_e.awareness_norm == pytest.approx(np.linalg.norm(offdiag @ xdot))
    assert diag_e.det_correlation == pytest.approx(np.linalg.det(corr))
    # Uncorrelated errors: EA is the nominal law, whatever the variances.
    diagonal, diag_d = indi_command(x, u_prev, nu, np.diag(rng.uniform(1e-8, 1.0, size=6)), params)
    np.testing.assert_array_equal(diagonal, baseline)
    assert diag_d.det_correlation == 1.0


def test_cached_pseudo_inverse_is_correct(params: VehicleParams) -> None:
    rng = np.random.default_rng(5)
    for seed in range(5):
        x = moving_state(seed)
        u = feasible_wrench(params, rng)
        fresh = np.linalg.pinv(acceleration_input_jacobian(x, u, params))
        np.testing.assert_allclose(pinv_at(x, u, params), fresh, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(constant_input_pinv(params), fresh, rtol=1e-12, atol=1e-15)


def test_state_dependent_jacobian_is_not_cached_and_indi_converges_quadratically(params: VehicleParams) -> None:
    """With the induced-drag correction (k_V > 0) ĝ depends on (x, u): one step is exact to first order."""
    drag = dataclasses.replace(params, induced_drag_coefficient=2e-4)
    x = moving_state(3)
    x[5] = 3.0  # axial inflow
    u_prev = np.array([drag.hover_thrust, 0.01, -0.01, 0.002])
    fresh = np.linalg.pinv(acceleration_input_jacobian(x, u_prev, drag))
    np.testing.assert_allclose(pinv_at(x, u_prev, drag), fresh, rtol=1e-12)
    assert not np.allclose(pinv_at(x, 1.3 * u_prev, drag), fresh, rtol=1e-6)
    xdot = acceleration_rows(x, u_prev, drag)
    direction = np.array([0.0, 0.0, 1.0, 1.0, -1.0, 0.5])
    residuals = []
    for eps in (1e-1, 1e-2):
        nu = xdot + eps * direction
        u_cmd, _ = indi_command(x, u_prev, nu, None, drag)
        residuals.append(np.linalg.norm((acceleration_rows(x, u_cmd, drag) - nu)[2:]))
    assert residuals[0] > 0.0
    assert residuals[1] < residuals[0] / 50.0  # O(eps^2)


@pytest.mark.parametrize("virtual_input", ["lqr", "flatness"])
@pytest.mark.parametrize("mode", ["baseline", "ea"])
def test_huge_demand_saturates_within_rotor_limits(
    params: VehicleParams, make_hover: HoverFactory, virtual_input: str, mode: str,
) -> None:
    ref = make_hover(position=(1e4, -3e4, 5e4), yaw=2.5)
    attitude = quat_from_euler_zyx(np.array([0.8, -0.6, 0.1]))
    x = make_state(np.zeros(3), np.array([30.0, -20.0, 10.0]), attitude, np.array([5.0, -4.0, 3.0]))
    control = controller(params, hover_wrench(params), mode=mode, virtual_input=virtual_input)
    u_before = control.u_act.copy()
    u_cmd = control.step_from_state(x, correlated_covariance(), ref).copy()
    thrusts = wrench_to_rotor_thrusts(u_cmd, params)
    assert control.saturated and control.diagnostics[D_SATURATED] == 1.0
    assert control.ea_active == (mode == "ea")
    assert np.all(thrusts >= -1e-9) and np.all(thrusts <= params.max_rotor_thrust + 1e-9)
    assert not is_saturated(u_cmd, params)
    np.testing.assert_allclose(control.u_act, actuator_step(u_before, u_cmd, DT, params))
    assert not is_saturated(control.u_act, params)


def test_mode_switch_takes_effect_at_the_next_step(params: VehicleParams, make_lemniscate: LemniscateFactory) -> None:
    ref = make_lemniscate()(4.4)
    x = ref.state13()
    sigma = correlated_covariance(2)
    u0 = np.array([ref.thrust, 0.0, 0.0, 0.0])
    base = controller(params, u0)
    switched = controller(params, u0)
    assert base.mode == switched.mode == Mode.BASELINE
    switched.mode = Mode("ea")  # as the node does on a parameter change: applies at the next step

    u_base = base.step_from_state(x, sigma, ref).copy()
    nu_base = base.nu.copy()
    u_ea = switched.step_from_state(x, sigma, ref).copy()
    assert not base.ea_active and switched.ea_active
    assert base.diagnostics[D_EA] == 0.0 and switched.diagnostics[D_EA] == 1.0
    assert base.awareness_norm == 0.0 and switched.awareness_norm > 0.0
    assert base.det_correlation == pytest.approx(switched.det_correlation)  # monitored in both modes
    assert base.det_correlation == pytest.approx(np.linalg.det(correlation_matrix(sigma)))
    assert not np.allclose(u_base, u_ea)
    # Switching back: the same inputs give the nominal command again (from the current actuator model).
    switched.mode = Mode.BASELINE
    u_act = switched.u_act.copy()
    u_back = switched.step_from_state(x, sigma, ref)
    assert not switched.ea_active
    expected, diagnostics = indi_command(x, u_act, nu_base, None, params)
    assert not diagnostics.saturated
    np.testing.assert_allclose(u_back, expected, atol=1e-12)


def odometry_of(x: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """An odometry vector (85) with pose x̂ and twist covariance Σ (pose covariance left zero)."""
    odometry = np.zeros(ODOM_SIZE)
    state_to_odometry_into(x, odometry)
    odometry[ODOM_TWIST_COVARIANCE] = sigma.reshape(36)
    return odometry


def test_step_on_message_vectors_is_step_from_state(params: VehicleParams, make_lemniscate: LemniscateFactory) -> None:
    """step(odometry, setpoint) reads x̂ and Σ = twist.covariance from the odometry vector."""
    ref = make_lemniscate()(2.2)
    x = ref.state13()
    x[0:3] += (0.05, 0.02, -0.03)
    sigma = correlated_covariance(4)
    u0 = np.array([ref.thrust, 0.0, 0.0, 0.0])
    from_state = controller(params, u0, mode="ea")
    from_messages = controller(params, u0, mode="ea")
    for _ in range(3):
        expected = from_state.step_from_state(x, sigma, ref).copy()
        np.testing.assert_array_equal(from_messages.step(odometry_of(x, sigma), ref.setpoint()), expected)
        np.testing.assert_array_equal(from_messages.u_act, from_state.u_act)
        np.testing.assert_array_equal(from_messages.diagnostics, from_state.diagnostics)


def test_the_estimators_odometry_carries_the_covariance_the_controller_uses(
    params: VehicleParams, make_hover: HoverFactory,
) -> None:
    """The Σ the EA term sees is the estimator's twist covariance (v^B, ω^B) (nav_msgs/Odometry layout)."""
    from ea_estimator.config import EstimatorConfig
    from ea_estimator.ekf import Estimator

    rng = np.random.default_rng(9)
    estimator = Estimator(DT, params, EstimatorConfig(), x0=moving_state(9), u_act0=hover_wrench(params))
    a = rng.normal(size=(12, 12))
    estimator.covariance[:] = 1e-4 * (a @ a.T + 0.1 * np.eye(12))
    ref = make_hover()
    by_message = controller(params, hover_wrench(params), mode="ea")
    by_state = controller(params, hover_wrench(params), mode="ea")
    u = by_message.step(estimator.odometry(), ref.setpoint())
    twist = np.r_[3:6, 9:12]
    np.testing.assert_array_equal(
        u, by_state.step_from_state(estimator.x, estimator.covariance[np.ix_(twist, twist)], ref))
    assert by_message.awareness_norm > 0.0


def test_ea_needs_a_valid_covariance_but_baseline_tolerates_a_bad_one(
    params: VehicleParams, make_hover: HoverFactory,
) -> None:
    ref = make_hover()
    x = hover_state(np.array([0.0, 0.0, 1.0]))
    aware = controller(params, hover_wrench(params), mode="ea")
    before = (aware.u_act.copy(), aware.u_cmd.copy(), aware.diagnostics.copy())
    bad = np.eye(6)
    bad[3, 3] = 0.0
    with pytest.raises(ValueError, match=r"variance \[3, 3\] = 0\.0 \(omega_x\) must be positive"):
        aware.step_from_state(x, bad, ref)
    # an odometry without covariances (all zero) is refused in EA mode, naming the first entry
    with pytest.raises(ValueError, match=r"variance \[0, 0\] = 0\.0 \(v_x\)"):
        aware.step(odometry_of(x, np.zeros((6, 6))), ref.setpoint())
    for kept, now in zip(before, (aware.u_act, aware.u_cmd, aware.diagnostics), strict=True):
        np.testing.assert_array_equal(now, kept)  # a refused step changes nothing
    nan = np.eye(6)
    nan[1, 4] = np.nan
    with pytest.raises(ValueError, match=r"entry \[1, 4\] = nan is not finite"):
        aware.step_from_state(x, nan, ref)
    nominal = controller(params, hover_wrench(params))
    nominal.step_from_state(x, bad, ref)
    assert math.isnan(nominal.det_correlation) and not nominal.ea_active


def test_lqr_has_no_lateral_position_or_velocity_feedback(params: VehicleParams, make_hover: HoverFactory) -> None:
    """Rows v̇_x, v̇_y are unactuated: the lateral parts of ν = -K ε̂ never reach the command."""
    ref = make_hover(position=(0.0, 0.0, 1.0))
    gain = lqr_gain(ControllerConfig().lqr)
    on_ref = hover_state(np.array([0.0, 0.0, 1.0]))
    offset = on_ref.copy()
    offset[0:2] = (3.0, -2.0)

    def command(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        control = controller(params, hover_wrench(params), virtual_input="lqr")
        u = control.step_from_state(x, None, ref).copy()
        np.testing.assert_allclose(control.nu, virtual_input_lqr(gain, x, ref), rtol=1e-13, atol=1e-13)
        return u, control.nu.copy()

    u_on, nu_on = command(on_ref)
    u_off, nu_off = command(offset)
    assert not np.allclose(nu_on[0:2], nu_off[0:2])  # K does couple ξ_x, ξ_y into ν_x, ν_y ...
    np.testing.assert_allclose(u_off, u_on, atol=1e-12)  # ... but the command ignores them
    low = on_ref.copy()
    low[2] = 0.8
    u_low, _ = command(low)
    assert u_low[0] > u_on[0]  # altitude is fed back


@pytest.mark.parametrize("period", [1, 2, 5, 10])
@pytest.mark.parametrize("lag", ["exact", "euler"])
def test_a_control_period_of_n_steps_holds_the_command_over_n_dt(
    make_lemniscate: LemniscateFactory, period: int, lag: str,
) -> None:
    """With controller.period_steps = N the actuator model advances by N·dt per step (the command is held
    over N physics steps): exactly N single steps of the lag u ← u + α (u_cmd - u), α = 1 - e^(-dt/τ)
    (vehicle.actuator_lag = exact) or dt/τ (euler, the public code), i.e. what the plant delivers."""
    params = VehicleParams(actuator_lag=ActuatorLag(lag))
    lem = make_lemniscate()
    u0 = np.array([lem(0.0).thrust, 0.002, -0.001, 0.0005])
    held = controller(params, u0, period_steps=period)
    every_step = controller(params, u0)
    assert held.dt == pytest.approx(period * DT)
    tau = params.actuator_time_constant
    alpha = 1.0 - math.exp(-DT / tau) if lag == "exact" else DT / tau
    expected = u0.copy()
    x, u_plant = lem(0.0).state13(), u0.copy()
    for control_step in range(3):
        ref = lem(control_step * period * DT)
        every_step.u_act[:] = held.u_act  # the same model state: the command does not depend on the period
        u_cmd = held.step_from_state(x, None, ref).copy()
        np.testing.assert_array_equal(u_cmd, every_step.step_from_state(x, None, ref))
        for _ in range(period):  # the exact lag, one physics step at a time, and the plant holding u_cmd
            expected = expected + alpha * (u_cmd - expected)
            x, u_plant = propagate(x, u_plant, u_cmd, DT, params)
        np.testing.assert_allclose(held.u_act, expected, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(held.u_act, u_plant, rtol=0.0, atol=1e-12)


def test_controller_init_validates_and_reads_the_initial_conditions(params: VehicleParams) -> None:
    with pytest.raises(ValueError, match="4 entries"):
        Controller(DT, params, ControllerConfig(), u_act0=np.zeros(3))
    with pytest.raises(ValueError, match=r"(?i)mode 'aware' is not one of baseline, ea"):
        Controller(DT, params, dataclasses.replace(ControllerConfig(), mode="aware"))  # type: ignore[arg-type]
    control = Controller(DT, params, dataclasses.replace(ControllerConfig(), mode=Mode.EA),
                         InitialConditions(command=(9.0, 0.0, 0.0, 0.0)))
    assert control.mode == Mode.EA and isinstance(control.mode, Mode)
    np.testing.assert_array_equal(control.u_act, [9.0, 0.0, 0.0, 0.0])
    assert control.u_cmd is not control.u_act
    np.testing.assert_array_equal(control.u_cmd, control.u_act)
    given = np.array([9.5, 0.0, 0.0, 0.0])
    owned = Controller(DT, params, ControllerConfig(), u_act0=given)
    given[0] = 1.0
    assert owned.u_act[0] == 9.5
