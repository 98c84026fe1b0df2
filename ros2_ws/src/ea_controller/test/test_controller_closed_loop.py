"""Closed loop with the exact state (x̂ = x) on the ea_model plant (RK4 + actuator lag).

The plant here is ``ea_model.integrator.propagate`` (no disturbance), the controller
:class:`ea_controller.indi.Controller` stepped with ``step_from_state``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from ea_controller.config import ControllerConfig, LqrConfig, Mode, VirtualInputLaw
from ea_controller.indi import Controller
from ea_model.integrator import propagate
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState
from ea_model.rotations import quat_from_euler_zyx
from ea_model.state import make_state, to_euler_state

HoverFactory = Callable[..., ReferenceState]
LemniscateFactory = Callable[..., Any]  # conftest.Lemniscate (a conftest cannot be imported by name)


def simulate(
    params: VehicleParams, cfg: ControllerConfig, x0: np.ndarray, reference: Callable[[float], ReferenceState],
    duration: float, dt: float, sigma: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]:
    """Plant and controller with x̂ = x; the controller's actuator model starts at the plant's.

    Returns (times, Euler 12-states, position errors, times of the saturated steps).
    """
    x = x0.copy()
    ref = reference(0.0)
    u_act = np.array([ref.thrust, 0.0, 0.0, 0.0])
    controller = Controller(dt, params, cfg, u_act0=u_act)
    times: list[float] = []
    states: list[np.ndarray] = []
    errors: list[np.ndarray] = []
    saturated: list[float] = []
    for k in range(round(duration / dt)):
        t = k * dt
        u_cmd = controller.step_from_state(x, sigma, ref).copy()
        if controller.saturated:
            saturated.append(t)
        x, u_act = propagate(x, u_act, u_cmd, dt, params)
        np.testing.assert_allclose(controller.u_act, u_act, rtol=0, atol=1e-12)  # the model is exact here
        ref = reference(t + dt)  # the reference of the next step
        times.append(t + dt)
        states.append(to_euler_state(x))
        errors.append(x[0:3] - ref.position)
    return np.array(times), np.array(states), np.array(errors), saturated


def test_flatness_recovers_hover_without_overshoot(params: VehicleParams, make_hover: HoverFactory) -> None:
    target = make_hover(position=(0.0, 0.0, 1.0))
    x0 = make_state(np.array([1.0, -0.5, 1.3]), np.array([0.2, 0.0, -0.1]),
                    quat_from_euler_zyx(np.array([0.05, -0.04, 0.03])), np.array([0.1, -0.1, 0.05]))
    _, states, errors, saturated = simulate(
        params, ControllerConfig(), x0, lambda t: target, duration=6.0, dt=1e-3
    )
    # The 1 m step asks for a ~0.3 rad tilt at once: the rotors saturate only in that first transient.
    assert max(saturated) < 0.1
    initial = np.array([1.0, -0.5, 0.3])
    # Position loop ω_n = 2 rad/s, ζ = 1: no overshoot beyond a few percent of the initial offset.
    for axis in range(3):
        overshoot = np.max(-np.sign(initial[axis]) * errors[:, axis])
        assert overshoot < 0.05 * abs(initial[axis]), f"axis {axis} overshoots by {overshoot:.3f} m"
    assert np.linalg.norm(errors[-1]) < 5e-3
    assert np.max(np.abs(states[-1, 6:12])) < 1e-2  # level, yaw 0, at rest
    # Attitude much faster than position: the tilt and rates stay small.
    assert np.max(np.abs(states[:, 6:8])) < 0.35


def test_flatness_tracks_a_fast_lemniscate(params: VehicleParams, make_lemniscate: LemniscateFactory) -> None:
    lem = make_lemniscate(period=10.0)
    _, _, errors, saturated = simulate(params, ControllerConfig(), lem(0.0).state13(), lem, 2.0, 1e-3)
    assert not saturated
    assert np.max(np.linalg.norm(errors, axis=1)) < 0.03


def test_ea_with_uncorrelated_covariance_flies_the_nominal_trajectory(
    params: VehicleParams, make_hover: HoverFactory,
) -> None:
    target = make_hover(position=(0.0, 0.0, 1.0))
    x0 = make_state(np.array([0.3, -0.2, 1.1]), np.zeros(3), quat_from_euler_zyx(np.zeros(3)), np.zeros(3))
    base = simulate(params, ControllerConfig(), x0, lambda t: target, 0.5, 1e-3)
    ea_cfg = dataclasses.replace(ControllerConfig(), mode=Mode.EA)
    sigma = np.diag([1e-2, 2e-2, 3e-3, 1e-4, 1e-4, 1e-5])
    aware = simulate(params, ea_cfg, x0, lambda t: target, 0.5, 1e-3, sigma=sigma)
    np.testing.assert_array_equal(aware[1], base[1])


def test_lqr_regulates_altitude_but_not_lateral_position(params: VehicleParams, make_hover: HoverFactory) -> None:
    """Public-code law: z and attitude feedback only. (dt = 0.2 ms: see the yaw test below.)"""
    target = make_hover(position=(0.0, 0.0, 1.0))
    tilt = quat_from_euler_zyx(np.array([0.002, -0.002, 0.0]))
    x0 = make_state(np.array([1.0, -0.5, 1.1]), np.zeros(3), tilt, np.zeros(3))
    cfg = dataclasses.replace(ControllerConfig(), virtual_input=VirtualInputLaw.LQR)
    _, states, errors, saturated = simulate(params, cfg, x0, lambda t: target, 1.0, 2e-4)
    assert not saturated
    # z: poles of s^2 + 34.3 s + 33.3 at -1 and -33 rad/s: after 1 s the error is ~ e^-1 of 0.1 m.
    assert 0.02 < errors[-1, 2] < 0.05
    assert np.all(np.diff(errors[:, 2]) <= 1e-12)  # overdamped: monotone
    assert np.max(np.abs(states[-1, 6:8])) < 0.002  # attitude decays
    # Lateral position is not fed back: with tilt ~ 1e-3 rad it drifts only by the tilt's push.
    assert np.all(np.abs(errors[-1, 0:2] - (1.0, -0.5)) < 0.02)


class RotorSaturationError(AssertionError):
    """The closed loop drove the rotors into saturation (what an unstable sampled loop ends in)."""


def sampled_yaw_loop(params: VehicleParams, lqr: LqrConfig, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(continuous poles, discrete closed-loop matrix) of the LQR yaw loop linearized at hover, sampled at ``dt``.

    Built by hand, not from the controller: yaw ψ̇ = r, J_z ṙ = τ - D_z r, actuator T τ̇ = u - τ; the command
    u_k = J_z ν_k + D_z r_k (INDI at hover is NDI, the damping cancelled by the model) is held over the step,
    with ν = -k_ψ ψ - k_r r the LQR of the double integrator with Bryson weights, in closed form:
    k_ψ = √(q_ψ/ρ), k_r = √(q_r/ρ + 2 k_ψ) (q = 1/tolerance², ρ = 1/budget²). The step map is the exact
    zero-order-hold discretization (matrix exponential of the augmented system).
    """
    from scipy.linalg import expm

    rho = 1.0 / lqr.angular_acceleration_budget[2] ** 2
    k_psi = math.sqrt(1.0 / lqr.angle_tolerance**2 / rho)
    k_r = math.sqrt(1.0 / lqr.rate_tolerance**2 / rho + 2.0 * k_psi)
    j, d, tau = params.inertia[2], params.rotational_damping[2], params.actuator_time_constant
    a = np.array([[0.0, 1.0, 0.0], [0.0, -d / j, 1.0 / j], [0.0, 0.0, -1.0 / tau]])
    b = np.array([[0.0], [0.0], [1.0 / tau]])
    feedback = np.array([[j * k_psi, j * k_r - d, 0.0]])  # u = -feedback @ (ψ, r, τ)
    augmented = np.zeros((4, 4))
    augmented[0:3, 0:3], augmented[0:3, 3:4] = a, b
    step = expm(augmented * dt)
    return np.linalg.eigvals(a - b @ feedback), step[0:3, 0:3] - step[0:3, 3:4] @ feedback


@pytest.mark.xfail(strict=True, raises=RotorSaturationError, reason=(
    "public-code LQR weights give K_ω,z ≈ 3001 1/s: with the 5 ms actuator lag sampled at 1 kHz the "
    "yaw loop (poles ≈ -100 ± 770j rad/s in continuous time) is unstable (spectral radius ≈ 1.04) "
    "and limit-cycles in rotor saturation"
))
def test_lqr_yaw_loop_is_stable_at_one_kilohertz(params: VehicleParams, make_hover: HoverFactory) -> None:
    # The explanation, computed (a wrong one fails this test outright: only RotorSaturationError is expected).
    poles, loop = sampled_yaw_loop(params, LqrConfig(), 1e-3)
    fast = poles[np.argmax(np.abs(poles.imag))]
    assert abs(fast.real + 100.0) < 2.0 and abs(abs(fast.imag) - 770.0) < 5.0  # stable in continuous time
    assert max(abs(np.linalg.eigvals(loop))) == pytest.approx(1.04, abs=0.005)  # unstable sampled at 1 kHz
    _poles, fine = sampled_yaw_loop(params, LqrConfig(), 2e-4)
    assert max(abs(np.linalg.eigvals(fine))) < 1.0  # stable at 0.2 ms (the dt of the altitude test above)
    target = make_hover(position=(0.0, 0.0, 1.0))
    x0 = make_state(np.array([0.0, 0.0, 1.0]), np.zeros(3), quat_from_euler_zyx(np.array([0.0, 0.0, 1e-4])),
                    np.zeros(3))
    cfg = dataclasses.replace(ControllerConfig(), virtual_input=VirtualInputLaw.LQR)
    _, states, _, saturated = simulate(params, cfg, x0, lambda t: target, 1.0, 1e-3)
    if saturated:
        raise RotorSaturationError(f"rotors saturated on {len(saturated)} steps from t = {saturated[0]:.3f} s")
    assert np.max(np.abs(states[-200:, 11])) < 1e-4


def test_flatness_flies_an_infeasible_position_step_upright(params: VehicleParams, make_hover: HoverFactory) -> None:
    # A 20 m lateral jump asks K_p * 20 = 60 m/s^2 at once; the rotors give at most ~14 m/s^2 sideways
    # while holding altitude (thrust-to-weight 1.77). Uncapped, the law tilts past 90 degrees and the
    # vehicle falls; with |f_des| capped, altitude first, it flies the jump with a bounded tilt.
    target = make_hover(position=(0.0, 20.0, 3.0))
    x0 = make_state(np.array([0.0, 0.0, 3.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    _, states, errors, _ = simulate(params, ControllerConfig(), x0, lambda t: target, duration=8.0, dt=1e-3)
    assert np.max(np.abs(states[:, 6:8])) < np.radians(75.0)  # never near inverted
    assert np.max(np.abs(errors[:, 2])) < 0.5  # altitude held within half a metre
    assert np.linalg.norm(errors[-1]) < 0.01  # and it arrives
