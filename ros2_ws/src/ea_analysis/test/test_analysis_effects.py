"""EA's effect in the paper's form with its paired bootstrap, Holm and TOST (ea_analysis.effects), against closed
forms: Holm's worked step-down, the ratio of means, the delta method's interval for large samples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_analysis.effects import (
    Verdict,
    difference_of_effects,
    holm,
    paired_effect,
    paper_form,
    paper_form_interval,
    with_holm,
)


def test_holm_step_down_by_hand() -> None:
    # sorted: 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 -> monotone: 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    adjusted = holm([0.01, math.nan, 0.02])
    assert adjusted[0] == pytest.approx(0.02) and math.isnan(adjusted[1]) and adjusted[2] == pytest.approx(0.02)


def test_paper_form_is_the_change_of_the_mean_not_the_mean_of_changes() -> None:
    baseline, ea = np.array([1.0, 3.0]), np.array([0.5, 3.0])
    assert paper_form(baseline, ea) == pytest.approx(12.5)  # 100 (2 - 1.75) / 2
    assert paired_effect(np.array([1.0, 3.0, 2.0]), np.array([0.5, 3.0, 2.0])).per_seed.mean == \
        pytest.approx(100 / 6)  # (50 + 0 + 0) / 3
    constant = paper_form_interval([1.0, 2.0, 4.0, 8.0], [0.9, 1.8, 3.6, 7.2])  # every resample: exactly 10 %
    assert constant.mean == pytest.approx(10.0) and constant.low == pytest.approx(10.0)
    assert constant.high == pytest.approx(10.0)


def test_bootstrap_interval_matches_the_delta_method_for_many_seeds() -> None:
    rng = np.random.default_rng(0)
    n = 400
    baseline = 0.1 + 0.02 * rng.standard_normal(n)
    ea = baseline * 0.97 + 0.004 * rng.standard_normal(n)
    got = paper_form_interval(baseline, ea)
    # delta method for 100 (1 - ē / b̄): gradient (ē / b̄², -1 / b̄) · 100 on the covariance of the means
    b, e = baseline.mean(), ea.mean()
    gradient = 100.0 * np.array([e / b**2, -1.0 / b])
    half = 1.959964 * math.sqrt(gradient @ np.cov(np.vstack([baseline, ea])) @ gradient / n)
    assert got.mean == pytest.approx(100 * (1 - e / b))
    assert got.low == pytest.approx(got.mean - half, abs=0.15 * half)
    assert got.high == pytest.approx(got.mean + half, abs=0.15 * half)


def test_verdicts_better_worse_equivalent_inconclusive() -> None:
    rng = np.random.default_rng(1)
    baseline = 0.1 + 0.01 * rng.standard_normal(20)
    better = baseline * 0.9 + 1e-4 * rng.standard_normal(20)
    worse = baseline * 1.1 + 1e-4 * rng.standard_normal(20)
    same = baseline * (1.0 + 1e-4 * rng.standard_normal(20))
    noisy = baseline + 0.03 * rng.standard_normal(20)
    effects = with_holm([paired_effect(baseline, e) for e in (better, worse, same, noisy)])
    assert [e.verdict for e in effects[:3]] == [Verdict.BETTER, Verdict.WORSE, Verdict.EQUIVALENT]
    assert effects[3].verdict == Verdict.INCONCLUSIVE  # ±30 % noise: neither different nor within ±2 %
    assert all(e.p_holm >= e.p_value for e in effects)


def test_difference_of_effects_between_filters() -> None:
    rng = np.random.default_rng(2)
    baseline = 0.1 + 0.01 * rng.standard_normal(20)
    ea = baseline * 0.95 + 1e-3 * rng.standard_normal(20)
    same = difference_of_effects(baseline, ea, baseline, ea)
    assert same.mean == 0.0 and same.low <= 0.0 <= same.high
    shifted = difference_of_effects(baseline, ea, baseline, baseline * 0.85)
    assert shifted.mean == pytest.approx(15.0 - paper_form(baseline, ea)) and shifted.low > 0.0
