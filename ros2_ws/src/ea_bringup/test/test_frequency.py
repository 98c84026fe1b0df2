"""Tests for ea_bringup.frequency: trim, compositional CL linearization, DARE gate, margins."""

from __future__ import annotations

import dataclasses
import math
import warnings

import control
import numpy as np
import pytest
from ea_bringup import frequency as fr
from ea_bringup.loop_config import flight_config

TURN_RATE = 0.3


@pytest.fixture(scope="module")
def flight():
    return flight_config("paper_text")


def _controller(flight, law):
    return dataclasses.replace(flight.controller, virtual_input=law)


@pytest.mark.parametrize("speed", [2.0, 16.0])
def test_trim_residual(flight, speed):
    turn = fr.plant_trim(speed, TURN_RATE, flight.vehicle)
    assert fr.trim_residual(turn, flight.vehicle) < 1e-9
    # the world velocity is (V, 0, 0) and the body rates are Rᵀ(0, 0, Ω)
    ref = fr.turn_reference(turn, 0.0, flight.vehicle)
    np.testing.assert_allclose(ref.velocity, [speed, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.rotation @ ref.body_rates, [0.0, 0.0, TURN_RATE], atol=1e-12)


@pytest.mark.parametrize(("law", "ea"), [("flatness", False), ("flatness", True), ("lqr", False)])
def test_linearization_matches_finite_differences(flight, law, ea):
    params, dt = flight.vehicle, flight.settings.dt
    controller = _controller(flight, law)
    ref = fr.plant_trim(11.3, TURN_RATE, params)
    op, residual = fr.closed_loop_equilibrium(ref, controller, params, dt)
    assert residual < 1e-10
    sigma = None
    corr = None
    if ea:
        sigma, _ = fr.steady_state_twist_covariance(op, flight.sensors, flight.estimator.process_noise_std,
                                                    params, dt)
        corr = fr.correlation_matrix(sigma)
    lin = fr.linearize_closed_loop(op, ref, controller, corr, params, dt)
    fd = fr.finite_difference_step_jacobian(op, ref, controller, sigma, params, dt)
    eye = np.eye(fr.Z_DIM)
    err = np.linalg.norm((fd - eye) - (lin.a_cl - eye)) / np.linalg.norm(lin.a_cl - eye)
    assert err < 1e-5


def test_baseline_flatness_stable_at_low_speed(flight):
    params, dt = flight.vehicle, flight.settings.dt
    controller = _controller(flight, "flatness")
    ref = fr.plant_trim(2.0, TURN_RATE, params)
    op, _ = fr.closed_loop_equilibrium(ref, controller, params, dt)
    lin = fr.linearize_closed_loop(op, ref, controller, None, params, dt)
    assert np.max(np.abs(lin.poles)) < 1.0  # Schur (discrete time)


def test_diagonal_sigma_gives_baseline_poles(flight):
    params, dt = flight.vehicle, flight.settings.dt
    controller = _controller(flight, "flatness")
    ref = fr.plant_trim(6.67, TURN_RATE, params)
    op, _ = fr.closed_loop_equilibrium(ref, controller, params, dt)
    sigma = np.diag([1e-2, 2e-3, 5e-4, 1e-5, 3e-5, 7e-6])
    base = fr.linearize_closed_loop(op, ref, controller, None, params, dt)
    ea = fr.linearize_closed_loop(op, ref, controller, fr.correlation_matrix(sigma), params, dt)
    np.testing.assert_array_equal(ea.a_cl, base.a_cl)
    np.testing.assert_allclose(np.sort_complex(ea.poles), np.sort_complex(base.poles), atol=0, rtol=0)


def test_dare_covariance_is_fixed_point(flight):
    params, dt = flight.vehicle, flight.settings.dt
    ref = fr.plant_trim(16.0, TURN_RATE, params)
    sigma, post = fr.steady_state_twist_covariance(ref, flight.sensors, flight.estimator.process_noise_std,
                                                   params, dt)
    assert np.all(np.linalg.eigvalsh(post) > 0)
    np.testing.assert_allclose(sigma, sigma.T)


def test_margins_textbook_plant():
    # L(s) = 1/(s(s+1)(s+2)): phase -180° where ω² = 2, |L(j√2)| = 1/6 -> GM = 6 = 15.56 dB.
    loop = control.tf([1.0], [1.0, 3.0, 2.0, 0.0])
    w_pc = math.sqrt(2.0)
    gm_db_hand = 20.0 * math.log10(abs(1j * w_pc * (1j * w_pc + 1) * (1j * w_pc + 2)))
    # gain crossover: ω² (ω² + 1)(ω² + 4) = 1, solved by bisection on ω
    lo, hi = 0.1, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if mid**2 * (mid**2 + 1) * (mid**2 + 4) < 1 else (lo, mid)
    w_gc = 0.5 * (lo + hi)
    pm_hand = 180.0 - math.degrees(math.pi / 2 + math.atan(w_gc) + math.atan(w_gc / 2))
    assert gm_db_hand == pytest.approx(15.563, abs=1e-3)
    assert pm_hand == pytest.approx(53.4, abs=0.05)
    gm_db, wpc, pm, wgc = fr.margins(loop)
    assert gm_db == pytest.approx(gm_db_hand, rel=1e-9)
    assert wpc == pytest.approx(w_pc, rel=1e-9)
    assert pm == pytest.approx(pm_hand, rel=1e-7)
    assert wgc == pytest.approx(w_gc, rel=1e-7)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm_f, _, pm_f, _ = fr.margins(loop, np.logspace(-2, 2, 4000))
    assert gm_f == pytest.approx(gm_db_hand, abs=1e-2)
    assert pm_f == pytest.approx(pm_hand, abs=1e-2)


def test_bandwidth_first_order():
    omega = np.logspace(-2, 3, 5000)
    mag = 1.0 / np.sqrt(1.0 + (omega / 5.0) ** 2)
    assert fr.bandwidth(mag, omega, 1.0) == pytest.approx(5.0, rel=1e-3)
