"""ea_analysis.frequency (trims, closed-loop linearization, DARE gate, margins), its page and the provenance stamp.

The linear model is checked against central finite differences of the nonlinear one-step map (which
runs the shipped controller and the plant's RK4), the trim against a force/moment balance written
out here, the DARE against one step of the filter recursion, the margins against a textbook loop.
"""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import warnings
from collections.abc import Iterator
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg
from ea_analysis import frequency as fr
from ea_analysis.frequency_page import write_frequency_page
from ea_bag import provenance
from ea_controller.config import ControllerConfig
from ea_flight.flight_config import FlightConfig, flight_config
from ea_model.dynamics import aero_force, aero_moment
from ea_model.rotations import quat_to_rotmat

TURN_RATE = 0.3


@pytest.fixture(scope="module")
def flight() -> FlightConfig:
    return flight_config("paper_text")


@pytest.fixture(autouse=True)
def _quiet() -> Iterator[None]:
    with warnings.catch_warnings():  # python-control: frd extrapolation, discrete-time margins
        warnings.simplefilter("ignore")
        yield


def _controller(flight: FlightConfig, law: str, **changes: object) -> ControllerConfig:
    return dataclasses.replace(flight.controller, virtual_input=law, **changes)


def test_hover_trim_is_level_with_thrust_m_g(flight: FlightConfig) -> None:
    params = flight.vehicle
    turn = fr.plant_trim(0.0, 0.0, params)
    np.testing.assert_allclose(turn.u, [params.mass * params.gravity, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(quat_to_rotmat(turn.x0[6:10]), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("speed", [2.0, 16.0])
def test_trim_balances_forces_and_moments(flight: FlightConfig, speed: float) -> None:
    params = flight.vehicle
    turn = fr.plant_trim(speed, TURN_RATE, params)
    assert fr.trim_residual(turn, params) < 1e-9
    ref = fr.turn_reference(turn, 0.0, params)
    np.testing.assert_allclose(ref.velocity, [speed, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ref.rotation @ ref.body_rates, [0.0, 0.0, TURN_RATE], atol=1e-12)
    # Newton in the world frame: R (T e_z + f_drag(v^B)) - m g e_z = m Ω e_z × ξ̇ (centripetal), written out here.
    rotation = quat_to_rotmat(turn.x0[6:10])
    body_force = np.array([0.0, 0.0, turn.u[0]]) + aero_force(turn.x0[3:6], params)
    centripetal = np.cross([0.0, 0.0, TURN_RATE], [speed, 0.0, 0.0])
    np.testing.assert_allclose(rotation @ body_force - [0.0, 0.0, params.mass * params.gravity],
                               params.mass * centripetal, atol=1e-9)
    # Euler: τ + τ_damping = ω × J ω at constant body rates.
    omega = turn.x0[10:13]
    inertia = np.diag(params.inertia)
    np.testing.assert_allclose(turn.u[1:4] + aero_moment(omega, params), np.cross(omega, inertia @ omega),
                               atol=1e-12)
    # bank of a coordinated turn: tan φ ≈ VΩ/g (exact without drag; drag tilts mostly in pitch)
    assert math.degrees(math.atan2(speed * TURN_RATE, params.gravity)) == pytest.approx(
        -math.degrees(math.atan2(rotation[2, 1], rotation[2, 2])), abs=0.5)


@pytest.mark.parametrize(("law", "ea", "period_steps"),
                         [("flatness", False, 1), ("flatness", True, 1), ("lqr", False, 1), ("flatness", False, 2)])
def test_linearization_matches_finite_differences(flight: FlightConfig, law: str, ea: bool,
                                                  period_steps: int) -> None:
    params, dt = flight.vehicle, flight.settings.dt
    controller = _controller(flight, law, period_steps=period_steps)
    ref = fr.plant_trim(11.3, TURN_RATE, params)
    op, residual = fr.closed_loop_equilibrium(ref, controller, params, dt)
    assert residual < 1e-10
    sigma = corr = None
    if ea:
        sigma, _ = fr.steady_state_twist_covariance(op, flight.sensors, flight.estimator.process_noise_std,
                                                    params, dt)
        corr = fr.correlation_matrix(sigma)
    lin = fr.linearize_closed_loop(op, ref, controller, corr, params, dt)
    assert lin.dt == pytest.approx(period_steps * dt)
    fd = fr.finite_difference_step_jacobian(op, ref, controller, sigma, params, dt)
    eye = np.eye(fr.Z_DIM)
    err = np.linalg.norm((fd - eye) - (lin.a_cl - eye)) / np.linalg.norm(lin.a_cl - eye)
    assert err < 1e-5


def test_lqr_equilibrium_is_the_plant_trim(flight: FlightConfig) -> None:
    """LQR has no lateral feedback and the trim reference is exact: the CL fixed point is the trim itself."""
    params, dt = flight.vehicle, flight.settings.dt
    ref = fr.plant_trim(6.67, TURN_RATE, params)
    op, _ = fr.closed_loop_equilibrium(ref, _controller(flight, "lqr"), params, dt)
    np.testing.assert_allclose(fr.to_turn_coords(op.x0, op.u, ref, 0.0), np.zeros(fr.Z_DIM), atol=1e-9)


def test_baseline_flatness_stable_at_low_speed(flight: FlightConfig) -> None:
    params, dt = flight.vehicle, flight.settings.dt
    controller = _controller(flight, "flatness")
    ref = fr.plant_trim(2.0, TURN_RATE, params)
    op, _ = fr.closed_loop_equilibrium(ref, controller, params, dt)
    lin = fr.linearize_closed_loop(op, ref, controller, None, params, dt)
    assert np.max(np.abs(lin.poles)) < 1.0  # Schur (discrete time)


def test_diagonal_sigma_gives_baseline_poles(flight: FlightConfig) -> None:
    params, dt = flight.vehicle, flight.settings.dt
    controller = _controller(flight, "flatness")
    ref = fr.plant_trim(6.67, TURN_RATE, params)
    op, _ = fr.closed_loop_equilibrium(ref, controller, params, dt)
    sigma = np.diag([1e-2, 2e-3, 5e-4, 1e-5, 3e-5, 7e-6])
    base = fr.linearize_closed_loop(op, ref, controller, None, params, dt)
    ea = fr.linearize_closed_loop(op, ref, controller, fr.correlation_matrix(sigma), params, dt)
    np.testing.assert_array_equal(ea.a_cl, base.a_cl)
    np.testing.assert_allclose(np.sort_complex(ea.poles), np.sort_complex(base.poles), atol=0, rtol=0)


def test_dare_covariance_is_a_fixed_point_of_the_filter_recursion(flight: FlightConfig) -> None:
    params, dt = flight.vehicle, flight.settings.dt
    ref = fr.plant_trim(16.0, TURN_RATE, params)
    sigma, post = fr.steady_state_twist_covariance(ref, flight.sensors, flight.estimator.process_noise_std,
                                                   params, dt)
    assert np.all(np.linalg.eigvalsh(post) > 0)
    np.testing.assert_allclose(sigma, sigma.T)
    np.testing.assert_array_equal(sigma, post[np.ix_([3, 4, 5, 9, 10, 11], [3, 4, 5, 9, 10, 11])])
    # one Kalman predict + update from P⁺ returns P⁺ (written out here, not control.dare)
    jac_f, _ = fr.plant_error_jacobians(ref, params)
    phi = scipy.linalg.expm(jac_f * dt)
    models = fr.sensor_models(ref, flight.sensors, params, dt)
    h = np.vstack([m.jacobian for m in models])
    r = np.diag(np.repeat([m.per_step_variance for m in models], 3))
    q = np.diag(np.repeat(np.square(flight.estimator.process_noise_std), 3))
    prior = phi @ post @ phi.T + q
    gain = prior @ h.T @ np.linalg.inv(h @ prior @ h.T + r)
    again = (np.eye(12) - gain @ h) @ prior
    scale = 1.0 / np.sqrt(np.diag(post))  # compare in correlation units: every block on its own scale
    assert np.max(np.abs(scale[:, None] * (again - post) * scale[None, :])) < 1e-6
    # the 10 Hz, 1.5 m position fix is worth a per-step measurement of variance 100 · 1.5²
    position = next(m for m in models if m.name == "position")
    assert position.period_steps == 100
    assert position.per_step_variance == pytest.approx(100 * 1.5**2)


def test_margins_textbook_plant() -> None:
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
    gm_f, _, pm_f, _ = fr.margins(loop, np.logspace(-2, 2, 4000))
    assert gm_f == pytest.approx(gm_db_hand, abs=1e-2)
    assert pm_f == pytest.approx(pm_hand, abs=1e-2)


def test_bandwidth_first_order() -> None:
    omega = np.logspace(-2, 3, 5000)
    mag = 1.0 / np.sqrt(1.0 + (omega / 5.0) ** 2)
    assert fr.bandwidth(mag, omega, 1.0) == pytest.approx(5.0, rel=1e-3)


def test_frequency_page_of_one_point(tmp_path: Path) -> None:
    command = "./scripts/freq.py --presets paper_code --laws lqr --velocities 16"
    result = write_frequency_page(tmp_path, command, presets=["paper_code"], laws=["lqr"], velocities=[16.0])
    text = result.page.read_text()
    assert text.startswith("# Frozen-time frequency-domain analysis")
    assert f"Generated by `{command}` at git revision `" in text
    assert "| paper_code | lqr | 16 |" in text
    assert [p.name for p in result.figures] == ["root_locus_paper_code_lqr.png", "bode_paper_code_lqr.png"]
    for png in result.figures:
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"(figures/frequency/{png.name})" in text
    assert [row["channel"] for row in result.table] == list(fr.CHANNELS)
    # paper_code measures every state at 1 kHz: Σ̄ is nearly diagonal and EA equals baseline to many digits
    point = result.results[("paper_code", "lqr", 16.0)]
    assert point.max_offdiag_correlation < 1e-3
    for row in result.table:
        assert row["ea"]["gain_margin_db"] == pytest.approx(row["baseline"]["gain_margin_db"], rel=1e-4)


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=Path(__file__).resolve().parents[4], capture_output=True, text=True,
                          check=True).stdout.strip()


def test_provenance_names_the_checkout_of_the_source_tree(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = Path(_git("rev-parse", "--show-toplevel"))
    assert root == provenance.ROOT
    revision = provenance.git_revision()
    assert re.fullmatch(r"[0-9a-f]{40}( \(modified\))?", revision)
    assert revision.split()[0] == _git("rev-parse", "HEAD")
    assert provenance.stamp("./x.py --a 1") == (f"Generated by `./x.py --a 1` at git revision `{revision}`; "
                                                "nothing on this page is hand-edited.")
    # an install tree outside any checkout: no source root; then the CWD's checkout, else 'unknown'
    assert provenance.source_root(tmp_path / "lib" / "ea_analysis" / "provenance.py") is None
    monkeypatch.setattr(provenance, "ROOT", None)
    monkeypatch.chdir(root / "docs")
    assert provenance.git_revision().split()[0] == _git("rev-parse", "HEAD")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))
    assert provenance.git_revision() == "unknown"
