"""Estimator consistency from what a recording carries: marginal NEES of the pose and of the twist.

/odom carries the 6x6 pose covariance (position, attitude about world axes) and the 6x6 twist
covariance (v^B, omega^B) but not their cross terms. The NEES of a sub-vector under its marginal
covariance is exactly chi-square with the sub-vector's dimension, so each block is tested on its own
(6 degrees of freedom each) — no approximation of the missing cross terms is needed.

Batched over a whole flight: the errors x ⊖ x̂ of every row come from ``ea_model.state.difference_many``
and the quadratic forms e^T P^-1 e from one stacked ``numpy.linalg.solve`` over the (N, 6, 6) covariances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ea_flight.record import FlightRecord
from ea_model.rotations import quat_to_rotmat_many
from ea_model.state import ODOM_POSE_COVARIANCE, ODOM_TWIST_COVARIANCE, QUAT, difference_many
from scipy.special import chdtri

BLOCK_DOF = 6


@dataclass(frozen=True)
class ConsistencySummary:
    """Run-averaged NEES of pose and twist with the share of steps inside the per-step 95 % band."""

    pose_nees_mean: float
    twist_nees_mean: float
    pose_in_band: float
    twist_in_band: float
    dof: int = BLOCK_DOF

    @staticmethod
    def band(dof: int = BLOCK_DOF, confidence: float = 0.95) -> tuple[float, float]:
        """Per-step two-sided χ² band: the χ²_dof quantiles of tail and 1 − tail (scipy.special's inverse
        survival function ``chdtri``: scipy.stats, same numbers, costs most of a second to import)."""
        tail = 0.5 * (1.0 - confidence)
        return float(chdtri(dof, 1.0 - tail)), float(chdtri(dof, tail))


def quadratic_forms(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """e_k^T P_k^-1 e_k of (N, d) errors under (N, d, d) covariances; NaN for rows with a non-finite or
    singular covariance (or error)."""
    n = errors.shape[0]
    out = np.full(n, np.nan)
    finite = np.all(np.isfinite(errors), axis=1) & np.all(np.isfinite(covariances), axis=(1, 2))
    if not np.any(finite):
        return out
    e, p = errors[finite], covariances[finite]
    try:
        solved = np.linalg.solve(p, e[..., None])[..., 0]
    except np.linalg.LinAlgError:  # some P singular: pseudo-inverse for all (rank-deficient rows → NaN below)
        solved = np.einsum("nij,nj->ni", np.linalg.pinv(p), e)
        singular = np.linalg.matrix_rank(p) < p.shape[-1]
        solved[singular] = np.nan
    out[finite] = np.einsum("ni,ni->n", e, solved)
    return out


def block_nees(
    x_true: np.ndarray, x_hat: np.ndarray, pose_cov: np.ndarray, twist_cov: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step (pose NEES, twist NEES) for (N, 13) states and (N, 6, 6) covariances."""
    x_true = np.ascontiguousarray(x_true, dtype=float)
    x_hat = np.ascontiguousarray(x_hat, dtype=float)
    delta = difference_many(x_true, x_hat)
    rotation = quat_to_rotmat_many(np.ascontiguousarray(x_hat[:, QUAT]))
    world_attitude = np.einsum("nij,nj->ni", rotation, delta[:, 6:9])  # R = Exp(R̂ δθ) R̂
    pose_error = np.concatenate([delta[:, 0:3], world_attitude], axis=1)
    twist_error = np.concatenate([delta[:, 3:6], delta[:, 9:12]], axis=1)
    return quadratic_forms(pose_error, np.asarray(pose_cov)), quadratic_forms(twist_error, np.asarray(twist_cov))


def record_block_nees(record: FlightRecord) -> tuple[np.ndarray, np.ndarray]:
    """Per-row (pose NEES, twist NEES) of a FlightRecord: truth vs /odom under /odom's own covariances."""
    n = len(record)
    pose_cov = record.odometry[:, ODOM_POSE_COVARIANCE].reshape(n, BLOCK_DOF, BLOCK_DOF)
    twist_cov = record.odometry[:, ODOM_TWIST_COVARIANCE].reshape(n, BLOCK_DOF, BLOCK_DOF)
    return block_nees(record.x_true, record.x_hat, pose_cov, twist_cov)


def summarize_consistency(pose_nees: np.ndarray, twist_nees: np.ndarray) -> ConsistencySummary:
    """Means and in-band fractions over the steps with a finite NEES (expected: mean 6, 95 % of steps in
    band); nan where no step has one."""
    low, high = ConsistencySummary.band()

    def mean(values: np.ndarray) -> float:
        finite = values[np.isfinite(values)]
        return float(np.mean(finite)) if finite.size else float("nan")

    def inside(values: np.ndarray) -> float:
        finite = values[np.isfinite(values)]
        return float(np.mean((finite >= low) & (finite <= high))) if finite.size else float("nan")

    return ConsistencySummary(mean(pose_nees), mean(twist_nees), inside(pose_nees), inside(twist_nees))
