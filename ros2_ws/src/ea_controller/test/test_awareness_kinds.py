"""The awareness kinds as the uncertainty vanishes (Σ -> c Σ, c -> 0, correlations fixed), and parametric K(η)
against a controller configured with the scaled gains by hand.

The paper's additive Δ(η) = (I - Σ̄) ẋ̂ (eq:EA_act) is a function of the correlation matrix Σ̄ (eq:corr) only: it
does not vanish with the uncertainty. Parametric awareness s(η) = max(s_min, 1 / (1 + η / η_ref)) does: s -> 1.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from ea_controller.awareness import awareness_term, gain_scale, velocity_uncertainty
from ea_controller.config import Awareness, ControllerConfig, FlatnessConfig, Mode, ParametricConfig, VirtualInputLaw
from ea_controller.diagnostics import D_EA, D_GAIN_SCALE
from ea_controller.indi import Controller
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState

LemniscateFactory = Callable[..., Callable[[float], ReferenceState]]  # conftest's make_lemniscate fixture

DT = 0.001
SCALES = (1.0, 1e-3, 1e-6, 1e-12)


def correlated(rng: np.random.Generator) -> np.ndarray:
    """A full-rank 6x6 covariance with strong correlations (velocity std ~0.05 m/s)."""
    a = rng.normal(size=(6, 6))
    return 2.5e-3 * (a @ a.T + 0.5 * np.eye(6)) / 6.0


def test_additive_term_does_not_vanish_with_the_uncertainty() -> None:
    sigma = correlated(np.random.default_rng(3))
    xdot = np.array([0.4, -1.2, 0.3, 2.0, -0.5, 0.1])
    full = awareness_term(sigma, xdot)
    assert np.linalg.norm(full) > 0.1
    for c in SCALES[1:]:
        np.testing.assert_allclose(awareness_term(c * sigma, xdot), full, rtol=1e-9, atol=1e-12)


def test_gain_scale_is_one_without_uncertainty_monotone_and_bounded() -> None:
    config = ParametricConfig(reference_std=0.1, minimum_scale=0.25)
    sigma = correlated(np.random.default_rng(5))
    scales = [gain_scale(c * sigma, config) for c in (0.0, *reversed(SCALES), 1e2, 1e6)]
    assert scales[0] == 1.0 and scales[1] == pytest.approx(1.0, abs=1e-6)
    assert all(a >= b for a, b in itertools.pairwise(scales))  # non-increasing in c
    assert scales[-1] == 0.25 and all(0.25 <= s <= 1.0 for s in scales)
    # closed form: η = sqrt(tr Σ_vv / 3); at η = η_ref the gains are halved
    eta_sigma = np.diag([0.01, 0.02, 0.03, 1.0, 1.0, 1.0])
    assert velocity_uncertainty(eta_sigma) == pytest.approx(math.sqrt(0.02))
    assert gain_scale(eta_sigma, ParametricConfig(reference_std=math.sqrt(0.02), minimum_scale=0.1)) == \
        pytest.approx(0.5)
    assert gain_scale(np.full(36, np.nan), config) == 0.25  # invalid: the cautious side


@pytest.mark.parametrize("uncertainty", [1e-20, 4e-2])
def test_parametric_ea_is_the_law_with_its_translational_gains_scaled(
        params: VehicleParams, make_lemniscate: LemniscateFactory, uncertainty: float) -> None:
    """EA-parametric equals a baseline controller whose K_p, K_v were scaled by s(η) in its configuration (built
    independently); as Σ -> 0 it is the baseline law itself."""
    ref = make_lemniscate()(3.1)
    x = ref.state13()
    x[0:3] += np.array([0.3, -0.2, 0.1])
    x[3:6] += np.array([0.2, 0.1, -0.1])
    sigma = uncertainty * np.eye(6) + 0.5 * uncertainty * np.ones((6, 6))
    parametric = ParametricConfig(reference_std=0.1, minimum_scale=0.25)
    config = ControllerConfig(mode=Mode.EA, awareness=Awareness.PARAMETRIC, parametric=parametric,
                              virtual_input=VirtualInputLaw.FLATNESS)
    u0 = np.array([ref.thrust, 0.0, 0.0, 0.0])
    aware = Controller(DT, params, config, u_act0=u0)
    u_aware = aware.step_from_state(x, sigma, ref).copy()
    s = gain_scale(sigma.reshape(36), parametric)
    assert aware.diagnostics[D_GAIN_SCALE] == s and aware.diagnostics[D_EA] == 1.0
    nominal = FlatnessConfig()
    scaled = dataclasses.replace(nominal, position_gain=tuple(g * s for g in nominal.position_gain),
                                 velocity_gain=tuple(g * s for g in nominal.velocity_gain))
    by_hand = Controller(DT, params, ControllerConfig(mode=Mode.BASELINE, flatness=scaled), u_act0=u0)
    u_hand = by_hand.step_from_state(x, sigma, ref)
    np.testing.assert_array_equal(u_aware, u_hand)
    baseline = Controller(DT, params, ControllerConfig(mode=Mode.BASELINE), u_act0=u0)
    u_base = baseline.step_from_state(x, sigma, ref)
    if uncertainty < 1e-10:  # Σ -> 0: the nominal law
        assert s == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(u_aware, u_base, rtol=1e-6, atol=1e-9)
    else:
        assert s < 0.75 and not np.allclose(u_aware, u_base)
