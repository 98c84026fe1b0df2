"""(EA-)INDI increment (eq:u_EA), saturation, actuator model and mode switching."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from ea_controller.awareness import correlation_matrix
from ea_controller.config import ControllerConfig
from ea_controller.indi import (
    ControllerState,
    controller_init,
    controller_step,
    hover_wrench,
    indi_command,
    input_pinv,
)
from ea_controller.virtual_input import lqr_gain
from ea_model.dynamics import acceleration_rows, aero_force
from ea_model.integrator import actuator_step
from ea_model.jacobians import acceleration_input_jacobian
from ea_model.mixer import is_saturated, wrench_to_rotor_thrusts
from ea_model.rotations import quat_from_euler_zyx
from ea_model.state import hover_state, make_state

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


def feasible_wrench(params, rng) -> np.ndarray:
    return np.array([params.hover_thrust * rng.uniform(0.8, 1.2), *rng.normal(size=3) * 0.01])


@pytest.mark.parametrize("seed", range(5))
def test_one_step_delivers_the_demand_on_the_actuated_rows(params, seed):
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


def test_one_controller_step_delivers_the_flatness_demand(params, make_lemniscate):
    lem = make_lemniscate()
    ref = lem(1.7)
    x = ref.state13()
    x[0:3] += np.array([0.1, -0.05, 0.08])  # some tracking error, so ν carries feedback too
    u_act = np.array([ref.thrust, 0.001, -0.002, 0.0005])
    state = ControllerState(u_act=u_act, u_cmd=u_act.copy(), mode="baseline")
    u_cmd, new_state, diagnostics = controller_step(state, x, None, ref, ControllerConfig(), params, DT)
    assert not diagnostics.saturated
    achieved = acceleration_rows(x, u_cmd, params)
    np.testing.assert_allclose(achieved[2:6], diagnostics.nu[2:6], atol=1e-9)
    np.testing.assert_allclose(new_state.u_act, actuator_step(u_act, u_cmd, DT, params), atol=0)
    np.testing.assert_array_equal(new_state.u_cmd, u_cmd)


def test_on_the_reference_the_command_is_the_flat_wrench(params, make_lemniscate):
    """Zero error: thrust = m|a + g e_z| - drag_z, torque = J ω̇ + ω × J ω + D_ω ω (Euler)."""
    ref = make_lemniscate()(3.3)
    state = controller_init(hover_wrench(params))
    u_cmd, _, _ = controller_step(state, ref.state13(), None, ref, ControllerConfig(), params, DT)
    drag_z = aero_force(ref.body_velocity, params)[2]
    w = ref.body_rates
    inertia = params.inertia_matrix
    torque = inertia @ ref.body_angular_acceleration + np.cross(w, inertia @ w)
    torque += params.rotational_damping * w
    np.testing.assert_allclose(u_cmd[0], ref.thrust - drag_z, rtol=1e-11)
    np.testing.assert_allclose(u_cmd[1:], torque, atol=1e-11)


def test_indi_equals_ndi_when_the_model_is_affine(params):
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


def test_ea_changes_the_command_by_minus_pinv_offdiag_correlation_xdot(params):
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
    assert diag_b.mode == "baseline" and diag_b.awareness_norm == 0.0 and math.isnan(diag_b.det_correlation)
    assert diag_e.mode == "ea"
    assert diag_e.awareness_norm == pytest.approx(np.linalg.norm(offdiag @ xdot))
    assert diag_e.det_correlation == pytest.approx(np.linalg.det(corr))
    # Uncorrelated errors: EA is the nominal law, whatever the variances.
    diagonal, diag_d = indi_command(x, u_prev, nu, np.diag(rng.uniform(1e-8, 1.0, size=6)), params)
    np.testing.assert_array_equal(diagonal, baseline)
    assert diag_d.det_correlation == 1.0


def test_cached_pseudo_inverse_is_correct(params):
    rng = np.random.default_rng(5)
    for seed in range(5):
        x = moving_state(seed)
        u = feasible_wrench(params, rng)
        fresh = np.linalg.pinv(acceleration_input_jacobian(x, u, params))
        np.testing.assert_allclose(input_pinv(x, u, params), fresh, rtol=1e-12, atol=1e-15)


def test_state_dependent_jacobian_is_not_cached_and_indi_converges_quadratically(params):
    """With the induced-drag correction (k_V > 0) ĝ depends on (x, u): one step is exact to first order."""
    drag = dataclasses.replace(params, induced_drag_coefficient=2e-4)
    x = moving_state(3)
    x[5] = 3.0  # axial inflow
    u_prev = np.array([drag.hover_thrust, 0.01, -0.01, 0.002])
    fresh = np.linalg.pinv(acceleration_input_jacobian(x, u_prev, drag))
    np.testing.assert_allclose(input_pinv(x, u_prev, drag), fresh, rtol=1e-12)
    assert not np.allclose(input_pinv(x, 1.3 * u_prev, drag), fresh, rtol=1e-6)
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
def test_huge_demand_saturates_within_rotor_limits(params, make_hover, virtual_input, mode):
    ref = make_hover(position=(1e4, -3e4, 5e4), yaw=2.5)
    attitude = quat_from_euler_zyx(np.array([0.8, -0.6, 0.1]))
    x = make_state(np.zeros(3), np.array([30.0, -20.0, 10.0]), attitude, np.array([5.0, -4.0, 3.0]))
    cfg = dataclasses.replace(ControllerConfig(), mode=mode, virtual_input=virtual_input)
    state = controller_init(hover_wrench(params), mode)
    u_cmd, new_state, diagnostics = controller_step(state, x, correlated_covariance(), ref, cfg, params, DT)
    thrusts = wrench_to_rotor_thrusts(u_cmd, params)
    assert diagnostics.saturated
    assert np.all(thrusts >= -1e-9) and np.all(thrusts <= params.max_rotor_thrust + 1e-9)
    assert not is_saturated(u_cmd, params)
    np.testing.assert_allclose(new_state.u_act, actuator_step(state.u_act, u_cmd, DT, params))
    assert not is_saturated(new_state.u_act, params)


def test_mode_switch_takes_effect_at_the_next_step(params, make_lemniscate):
    ref = make_lemniscate()(4.4)
    x = ref.state13()
    sigma = correlated_covariance(2)
    baseline_cfg = ControllerConfig()
    ea_cfg = dataclasses.replace(baseline_cfg, mode="ea")
    state = controller_init(np.array([ref.thrust, 0.0, 0.0, 0.0]), "baseline")

    u_base, s_base, d_base = controller_step(state, x, sigma, ref, baseline_cfg, params, DT)
    u_ea, s_ea, d_ea = controller_step(state, x, sigma, ref, ea_cfg, params, DT)
    assert s_base.mode == d_base.mode == "baseline" and s_ea.mode == d_ea.mode == "ea"
    assert d_base.awareness_norm == 0.0 and d_ea.awareness_norm > 0.0
    assert d_base.det_correlation == pytest.approx(d_ea.det_correlation)  # monitored in both modes
    assert not np.allclose(u_base, u_ea)
    # Switching back: the same inputs give the nominal command again.
    u_back, s_back, _ = controller_step(s_ea, x, sigma, ref, baseline_cfg, params, DT)
    assert s_back.mode == "baseline"
    expected, _ = indi_command(x, s_ea.u_act, d_base.nu, None, params)
    np.testing.assert_allclose(u_back, expected, atol=1e-12)


def test_ea_needs_a_covariance_but_baseline_tolerates_a_bad_one(params, make_hover):
    ref = make_hover()
    x = hover_state(np.array([0.0, 0.0, 1.0]))
    state = controller_init(hover_wrench(params), "ea")
    ea_cfg = dataclasses.replace(ControllerConfig(), mode="ea")
    with pytest.raises(ValueError, match="twist covariance"):
        controller_step(state, x, None, ref, ea_cfg, params, DT)
    bad = np.eye(6)
    bad[3, 3] = 0.0
    with pytest.raises(ValueError, match=r"variance \[3, 3\]"):
        controller_step(state, x, bad, ref, ea_cfg, params, DT)
    _, _, diagnostics = controller_step(state, x, bad, ref, ControllerConfig(), params, DT)
    assert math.isnan(diagnostics.det_correlation)


def test_lqr_has_no_lateral_position_or_velocity_feedback(params, make_hover):
    """Rows v̇_x, v̇_y are unactuated: the lateral parts of ν = -K ε̂ never reach the command."""
    ref = make_hover(position=(0.0, 0.0, 1.0))
    cfg = dataclasses.replace(ControllerConfig(), virtual_input="lqr")
    gain = lqr_gain(cfg.lqr)
    state = controller_init(hover_wrench(params))
    on_ref = hover_state(np.array([0.0, 0.0, 1.0]))
    offset = on_ref.copy()
    offset[0:2] = (3.0, -2.0)
    u_on, _, d_on = controller_step(state, on_ref, None, ref, cfg, params, DT, gain)
    u_off, _, d_off = controller_step(state, offset, None, ref, cfg, params, DT, gain)
    assert not np.allclose(d_on.nu[0:2], d_off.nu[0:2])  # K does couple ξ_x, ξ_y into ν_x, ν_y ...
    np.testing.assert_allclose(u_off, u_on, atol=1e-12)  # ... but the command ignores them
    low = on_ref.copy()
    low[2] = 0.8
    u_low, _, _ = controller_step(state, low, None, ref, cfg, params, DT, gain)
    assert u_low[0] > u_on[0]  # altitude is fed back


def test_controller_init_validates():
    with pytest.raises(ValueError, match="4 entries"):
        controller_init(np.zeros(3))
    with pytest.raises(ValueError, match="mode"):
        controller_init(np.zeros(4), "aware")
    state = controller_init(np.array([9.0, 0.0, 0.0, 0.0]), "ea")
    assert state.mode == "ea" and state.u_cmd is not state.u_act
