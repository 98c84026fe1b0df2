"""Block NEES: χ² statistics on synthetic Gaussian errors, world-axis attitude handling, degenerate rows; the numpy
state differences against the compiled kernel, the stored χ² bands against scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_analysis.consistency import (
    CHI2_BANDS,
    ConsistencySummary,
    block_nees,
    record_block_nees,
    state_differences,
    summarize_consistency,
)
from ea_flight.record import FlightRecord
from ea_model.rotations import quat_from_euler_zyx, quat_to_rotmat
from ea_model.state import (
    ODOM_POSE_COVARIANCE,
    ODOM_TWIST_COVARIANCE,
    difference,
    difference_many,
    hover_state,
    retract,
    state_to_odometry_into,
)

POSE_INDEX = np.r_[0:3, 6:9]
TWIST_INDEX = np.r_[3:6, 9:12]


def consistent_samples(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x_true, x_hat, pose_cov, twist_cov): truths drawn around a tilted, yawed estimate from a correlated 12x12
    body-frame covariance; the pose block rotated to world axes as /odom carries it."""
    rng = np.random.default_rng(seed)
    x_hat = np.array([hover_state(yaw=0.3) for _ in range(n)])
    x_hat[:, 6:10] = quat_from_euler_zyx(np.array([0.2, -0.1, 0.7]))
    a = rng.normal(size=(12, 12))
    body_cov = 1e-3 * (a @ a.T + 12 * np.eye(12))  # correlated, like an EKF's
    rotation = quat_to_rotmat(x_hat[0, 6:10])
    x_true = np.array([retract(x, rng.multivariate_normal(np.zeros(12), body_cov)) for x in x_hat])
    to_world = np.eye(6)
    to_world[3:6, 3:6] = rotation
    pose_cov = to_world @ body_cov[np.ix_(POSE_INDEX, POSE_INDEX)] @ to_world.T
    twist_cov = body_cov[np.ix_(TWIST_INDEX, TWIST_INDEX)]
    return x_true, x_hat, np.repeat(pose_cov[None], n, 0), np.repeat(twist_cov[None], n, 0)


def test_block_nees_of_consistent_errors_is_chi_square_six() -> None:
    x_true, x_hat, pose_cov, twist_cov = consistent_samples(4000)
    pose, twist = block_nees(x_true, x_hat, pose_cov, twist_cov)
    summary = summarize_consistency(pose, twist)
    # mean of 4000 χ²₆ samples: 6 ± 3·sqrt(12/4000) ≈ 6 ± 0.16 (small-angle retraction adds ~1e-3)
    assert abs(summary.pose_nees_mean - 6.0) < 0.2 and abs(summary.twist_nees_mean - 6.0) < 0.2
    assert 0.93 < summary.pose_in_band < 0.97 and 0.93 < summary.twist_in_band < 0.97
    # an overconfident covariance is caught
    pose, _ = block_nees(x_true, x_hat, 0.5 * pose_cov, twist_cov)
    assert summarize_consistency(pose, twist).pose_nees_mean > 11.0
    low, high = ConsistencySummary.band()
    assert round(low, 3) == 1.237 and round(high, 2) == 14.45


def test_attitude_error_is_tested_about_world_axes() -> None:
    # The estimate is rolled 90° about x; the truth differs by a small rotation about the BODY y axis, which
    # after the roll is the WORLD z axis. Only world z is uncertain: NEES = θ² / σ² if the error is rotated
    # to world axes, and huge if it were taken in body axes.
    x_hat = hover_state()
    x_hat[6:10] = quat_from_euler_zyx(np.array([math.pi / 2, 0.0, 0.0]))
    theta, sigma = 0.01, 0.02
    x_true = retract(x_hat, np.r_[np.zeros(6), 0.0, theta, 0.0, np.zeros(3)])
    pose_cov = np.diag([1.0, 1.0, 1.0, 1e-12, 1e-12, sigma**2])
    pose, twist = block_nees(x_true[None], x_hat[None], pose_cov[None], np.eye(6)[None])
    assert pose[0] == pytest.approx((theta / sigma) ** 2, rel=1e-6)
    assert twist[0] == pytest.approx(0.0, abs=1e-20)


def test_rows_without_a_usable_covariance_are_left_out() -> None:
    x_true, x_hat, pose_cov, twist_cov = consistent_samples(3, seed=1)
    pose_cov[1] = np.nan
    twist_cov[2] = 0.0  # singular
    pose, twist = block_nees(x_true, x_hat, pose_cov, twist_cov)
    assert np.isfinite(pose[[0, 2]]).all() and math.isnan(pose[1])
    assert np.isfinite(twist[[0, 1]]).all() and math.isnan(twist[2])
    summary = summarize_consistency(pose, twist)
    assert summary.pose_nees_mean == pytest.approx(np.mean(pose[[0, 2]]))
    empty = summarize_consistency(np.full(2, np.nan), np.full(2, np.nan))
    assert math.isnan(empty.pose_nees_mean) and math.isnan(empty.twist_in_band)


def test_record_block_nees_reads_the_covariances_odom_carries() -> None:
    x_true, x_hat, pose_cov, twist_cov = consistent_samples(200, seed=2)
    record = FlightRecord.allocate(200, 0.001)
    record.x_true[:] = x_true
    for i in range(200):
        state_to_odometry_into(x_hat[i], record.odometry[i])
    record.odometry[:, ODOM_POSE_COVARIANCE] = pose_cov.reshape(200, 36)
    record.odometry[:, ODOM_TWIST_COVARIANCE] = twist_cov.reshape(200, 36)
    pose, twist = record_block_nees(record)
    # independently: one row at a time, e^T P^-1 e with the world-axis attitude error
    for k in (0, 57, 199):
        rotation = quat_to_rotmat(x_hat[k, 6:10])
        delta = difference(x_true[k], x_hat[k])
        e = np.r_[delta[0:3], rotation @ delta[6:9]]
        assert pose[k] == pytest.approx(e @ np.linalg.inv(pose_cov[k]) @ e, rel=1e-9)
        e = np.r_[delta[3:6], delta[9:12]]
        assert twist[k] == pytest.approx(e @ np.linalg.inv(twist_cov[k]) @ e, rel=1e-9)


def test_band_holds_95_percent_of_chi_square_six() -> None:
    # independent of the quantile function: the closed-form χ²₆ CDF, 1 − e^(−x/2) (1 + x/2 + x²/8)
    def cdf(x: float) -> float:
        h = x / 2.0
        return 1.0 - math.exp(-h) * (1.0 + h + h * h / 2.0)

    low, high = ConsistencySummary.band()
    assert cdf(low) == pytest.approx(0.025, abs=1e-12) and cdf(high) == pytest.approx(0.975, abs=1e-12)


def random_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 13) states with random positions, velocities, rates and unit quaternions of either sign."""
    x = rng.normal(0.0, 2.0, (n, 13))
    q = rng.normal(size=(n, 4))
    x[:, 6:10] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return x


def test_state_differences_equal_the_kernel_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    x, x_ref = random_states(4000, rng), random_states(4000, rng)
    x[:5] = x_ref[:5]  # identical attitudes: the small-angle branch, Log ≈ 2 (x, y, z)
    x[5:10, 6:10] = x_ref[5:10, 6:10] + 1e-14 * rng.normal(size=(5, 4))
    x[10:15, 6:10] = -x_ref[10:15, 6:10]  # q and -q: the same rotation
    x[15:20, 6:10] = [1.0, 0.0, 0.0, 0.0]
    x_ref[15:20, 6:10] = [0.0, 1.0, 0.0, 0.0]  # a half turn: |Log| = π
    assert np.array_equal(state_differences(x, x_ref), difference_many(x, x_ref))


def test_state_differences_of_a_nan_quaternion_are_nan() -> None:
    x, x_ref = random_states(3, np.random.default_rng(12)), random_states(3, np.random.default_rng(13))
    x[1, 6:10] = np.nan  # the kernel raises; the numpy form leaves the row NaN and the others exact
    x[2, 6:10] = 0.0
    delta = state_differences(x, x_ref)
    assert np.all(np.isnan(delta[1:, 6:9])) and np.array_equal(delta[0], difference(x[0], x_ref[0]))
    assert np.array_equal(delta[:, 0:3], x[:, 0:3] - x_ref[:, 0:3])


def test_stored_chi_square_bands_are_scipys() -> None:
    from scipy.special import chdtri

    for (dof, confidence), band in CHI2_BANDS.items():
        tail = 0.5 * (1.0 - confidence)
        assert band == (float(chdtri(dof, 1.0 - tail)), float(chdtri(dof, tail)))
    tail = 0.5 * (1.0 - 0.9)
    assert ConsistencySummary.band(4, 0.9) == (float(chdtri(4, 1.0 - tail)), float(chdtri(4, tail)))  # not stored
