"""Confidence intervals against textbook cases."""

from __future__ import annotations

import pytest
from ea_bringup.statistics import mean_interval, paired_difference_interval, relative_improvement_interval

# Cushny & Peebles' hypnotic data ("Student" 1908; R's `sleep`): extra hours of sleep for 10 patients
# under two drugs. The paired t interval of drug 2 − drug 1 is the textbook (0.700, 2.460), t = 4.06.
DRUG1 = [0.7, -1.6, -0.2, -1.2, -0.1, 3.4, 3.7, 0.8, 0.0, 2.0]
DRUG2 = [1.9, 0.8, 1.1, 0.1, -0.1, 4.4, 5.5, 1.6, 4.6, 3.4]


def test_paired_interval_matches_student_sleep_data() -> None:
    interval = paired_difference_interval(DRUG1, DRUG2)
    assert interval.mean == pytest.approx(1.58)
    assert interval.low == pytest.approx(0.700, abs=5e-4)
    assert interval.high == pytest.approx(2.460, abs=5e-4)
    assert interval.n == 10


def test_mean_interval_of_a_constant_has_zero_width_and_single_sample_is_degenerate() -> None:
    assert mean_interval([2.0, 2.0, 2.0]).low == pytest.approx(2.0)
    single = mean_interval([3.0])
    assert (single.low, single.high, single.n) == (3.0, 3.0, 1)


def test_relative_improvement_sign_and_size() -> None:
    interval = relative_improvement_interval([2.0, 4.0], [1.0, 2.0])  # EA halves the error on both seeds
    assert interval.mean == pytest.approx(50.0)
    assert interval.low == pytest.approx(50.0) and interval.high == pytest.approx(50.0)
    with pytest.raises(ValueError, match="differ in size"):
        paired_difference_interval([1.0], [1.0, 2.0])
