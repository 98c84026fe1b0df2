"""Estimator consistency from what a recording carries: marginal NEES of the pose and of the twist.

/odom carries the 6x6 pose covariance (position, attitude about world axes) and the 6x6 twist
covariance (v^B, omega^B) but not their cross terms. The NEES of a sub-vector under its marginal
covariance is exactly chi-square with the sub-vector's dimension, so each block is tested on its own
(6 degrees of freedom each) — no approximation of the missing cross terms is needed.

Batched over a whole flight in plain numpy (no compiled kernel, no scipy on the scoring path): the errors
x ⊖ x̂ of every row come from :func:`state_differences` (``ea_model.state.difference_many`` in numpy, the
same numbers) and the quadratic forms e^T P^-1 e from one stacked ``numpy.linalg.solve`` over the (N, 6, 6)
covariances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ea_flight.record import FlightRecord
from ea_model.state import (
    ERR_ATT,
    ERR_POS,
    ERR_RATE,
    ERR_VEL,
    ERROR_DIM,
    ODOM_POSE_COVARIANCE,
    ODOM_TWIST_COVARIANCE,
    POS,
    QUAT,
    RATE,
    VEL,
)

from ea_analysis.metrics import quat_to_rotmat_rows

BLOCK_DOF = 6

#: ``ConsistencySummary.band(dof, confidence)`` as scipy.special's ``chdtri`` gives it, for the bands the
#: reports use (checked against scipy, bit for bit, in test_analysis_consistency.py): scipy.special costs
#: about half a second to import, as long as reading and scoring a whole 20 s flight. Other bands call scipy.
CHI2_BANDS: dict[tuple[int, float], tuple[float, float]] = {
    (6, 0.95): (1.237344245791203, 14.44937533544792),
}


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
        survival function ``chdtri``; the common bands from :data:`CHI2_BANDS`)."""
        known = CHI2_BANDS.get((dof, confidence))
        if known is not None:
            return known
        from scipy.special import chdtri  # heavy (~0.5 s): only for a band CHI2_BANDS does not hold

        tail = 0.5 * (1.0 - confidence)
        return float(chdtri(dof, 1.0 - tail)), float(chdtri(dof, tail))


def rotation_vectors_between(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """(N, 3) Log(q_from* ⊙ q_to): the body-frame rotation vectors (|φ| <= π) from one (N, 4) unit-quaternion
    track to another (``ea_model.rotations.relative_rotation_vector_into`` row by row, in numpy).

    The product is normalized first (scalar part made non-negative); a row without a finite, non-zero norm
    (a NaN quaternion) gives NaN (the kernel raises for it).
    """
    aw, ax, ay, az = q_from[:, 0], -q_from[:, 1], -q_from[:, 2], -q_from[:, 3]  # q_from*
    bw, bx, by, bz = (q_to[:, i] for i in range(4))
    rw = aw * bw - ax * bx - ay * by - az * bz
    rx = aw * bx + ax * bw + ay * bz - az * by
    ry = aw * by - ax * bz + ay * bw + az * bx
    rz = aw * bz + ax * by - ay * bx + az * bw
    norm = np.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    valid = (norm > 0.0) & (norm < np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(rw >= 0.0, 1.0 / norm, -1.0 / norm)
        w, x, y, z = rw * scale, rx * scale, ry * scale, rz * scale
        vector_norm = np.sqrt(x * x + y * y + z * z)
        small = vector_norm < 1e-12  # Log ≈ 2 (x, y, z) near the identity
        factor = np.where(small, 2.0, 2.0 * np.arctan2(vector_norm, w) / vector_norm)
    out = np.column_stack([factor * x, factor * y, factor * z])
    out[~valid] = np.nan
    return out


def state_differences(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
    """(N, 12) errors x_i ⊖ x_ref_i of two (N, 13) state tracks (attitude error on the right, eq:jacobians):
    ``ea_model.state.difference_many`` in numpy."""
    out = np.empty((x.shape[0], ERROR_DIM))
    out[:, ERR_POS] = x[:, POS] - x_ref[:, POS]
    out[:, ERR_VEL] = x[:, VEL] - x_ref[:, VEL]
    out[:, ERR_ATT] = rotation_vectors_between(x_ref[:, QUAT], x[:, QUAT])
    out[:, ERR_RATE] = x[:, RATE] - x_ref[:, RATE]
    return out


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
    """Per-step (pose NEES, twist NEES) for (N, 13) states and (N, 6, 6) covariances.

    The pose error is (position error, attitude error about world axes R̂ δθ, R = Exp(R̂ δθ) R̂), the frame
    of /odom's pose covariance; the twist error is (v^B error, ω^B error).
    """
    x_true = np.asarray(x_true, dtype=float)
    x_hat = np.asarray(x_hat, dtype=float)
    delta = state_differences(x_true, x_hat)
    rotation = quat_to_rotmat_rows(x_hat[:, QUAT])
    world_attitude = np.einsum("nij,nj->ni", rotation, delta[:, ERR_ATT])
    pose_error = np.concatenate([delta[:, ERR_POS], world_attitude], axis=1)
    twist_error = np.concatenate([delta[:, ERR_VEL], delta[:, ERR_RATE]], axis=1)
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
