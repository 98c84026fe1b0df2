"""Block NEES: χ² statistics on synthetic Gaussian errors, and world-axis attitude handling."""

from __future__ import annotations

import numpy as np
from ea_bringup.consistency import ConsistencySummary, block_nees, summarize_consistency
from ea_model.rotations import quat_from_euler_zyx, quat_to_rotmat
from ea_model.state import hover_state, retract


def test_block_nees_of_consistent_errors_is_chi_square_six() -> None:
    rng = np.random.default_rng(0)
    n = 4000
    x_hat = np.array([hover_state(yaw=0.3) for _ in range(n)])
    for x in x_hat:
        x[6:10] = quat_from_euler_zyx(np.array([0.2, -0.1, 0.7]))
    a = rng.normal(size=(12, 12))
    body_cov = 1e-3 * (a @ a.T + 12 * np.eye(12))  # correlated, like an EKF's
    rotation = quat_to_rotmat(x_hat[0, 6:10])
    x_true = np.array([retract(x, rng.multivariate_normal(np.zeros(12), body_cov)) for x in x_hat])
    pose_index = np.r_[0:3, 6:9]
    twist_index = np.r_[3:6, 9:12]
    to_world = np.eye(6)
    to_world[3:6, 3:6] = rotation
    pose_cov = to_world @ body_cov[np.ix_(pose_index, pose_index)] @ to_world.T
    twist_cov = body_cov[np.ix_(twist_index, twist_index)]
    pose, twist = block_nees(x_true, x_hat, np.repeat(pose_cov[None], n, 0), np.repeat(twist_cov[None], n, 0))
    summary = summarize_consistency(pose, twist)
    # mean of 4000 χ²₆ samples: 6 ± 3·sqrt(12/4000) ≈ 6 ± 0.16 (small-angle retraction adds ~1e-3)
    assert abs(summary.pose_nees_mean - 6.0) < 0.2 and abs(summary.twist_nees_mean - 6.0) < 0.2
    assert 0.93 < summary.pose_in_band < 0.97 and 0.93 < summary.twist_in_band < 0.97
    # an overconfident covariance is caught
    pose, _ = block_nees(x_true, x_hat, np.repeat(0.5 * pose_cov[None], n, 0), np.repeat(twist_cov[None], n, 0))
    assert summarize_consistency(pose, twist).pose_nees_mean > 11.0
    low, high = ConsistencySummary.band()
    assert round(low, 3) == 1.237 and round(high, 2) == 14.45
