"""State layout (eq:states) and the 12-dimensional error coordinates used by EKF and Jacobians.

Full state x in R^13: inertial position xi^I (ENU `world`), body velocity v^B (FLU `base_link`),
unit quaternion q (body to world, scalar first), body rates omega^B.

Error coordinates delta in R^12 (eq:jacobians): (delta xi, delta v^B, delta theta, delta omega^B)
with the attitude error on the right, R = R_hat Exp(delta theta), i.e. expressed in the body frame.
"""

from __future__ import annotations

import numpy as np

from ea_model.rotations import (
    euler_zyx_from_quat,
    quat_conjugate,
    quat_exp,
    quat_from_euler_zyx,
    quat_log,
    quat_multiply,
    quat_normalize,
)

STATE_DIM = 13
ERROR_DIM = 12
INPUT_DIM = 4

POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)
RATE = slice(10, 13)

ERR_POS = slice(0, 3)
ERR_VEL = slice(3, 6)
ERR_ATT = slice(6, 9)
ERR_RATE = slice(9, 12)

# Rows (v_dot^B, omega_dot^B) of the error-state derivative: the acceleration rows INDI inverts.
ACCEL_ROWS = np.r_[3:6, 9:12]


def make_state(
    position: np.ndarray, body_velocity: np.ndarray, quaternion: np.ndarray, body_rates: np.ndarray
) -> np.ndarray:
    """Pack (xi^I, v^B, q, omega^B) into the 13-vector, normalizing q."""
    x = np.empty(STATE_DIM)
    x[POS] = position
    x[VEL] = body_velocity
    x[QUAT] = quat_normalize(quaternion)
    x[RATE] = body_rates
    return x


def hover_state(position: np.ndarray | None = None, yaw: float = 0.0) -> np.ndarray:
    """At rest at ``position`` with heading ``yaw``."""
    p = np.zeros(3) if position is None else np.asarray(position, dtype=float)
    return make_state(p, np.zeros(3), quat_from_euler_zyx(np.array([0.0, 0.0, yaw])), np.zeros(3))


def retract(x: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """x ⊕ delta: apply a 12-dim error to a 13-dim state (attitude on the right)."""
    out = x.copy()
    out[POS] += delta[ERR_POS]
    out[VEL] += delta[ERR_VEL]
    out[QUAT] = quat_normalize(quat_multiply(x[QUAT], quat_exp(delta[ERR_ATT])))
    out[RATE] += delta[ERR_RATE]
    return out


def difference(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
    """x ⊖ x_ref: the 12-dim error delta with x = x_ref ⊕ delta."""
    delta = np.empty(ERROR_DIM)
    delta[ERR_POS] = x[POS] - x_ref[POS]
    delta[ERR_VEL] = x[VEL] - x_ref[VEL]
    delta[ERR_ATT] = quat_log(quat_multiply(quat_conjugate(x_ref[QUAT]), x[QUAT]))
    delta[ERR_RATE] = x[RATE] - x_ref[RATE]
    return delta


def to_euler_state(x: np.ndarray) -> np.ndarray:
    """The paper's 12-state (xi^I, v^B, Theta = (phi, theta, psi), omega^B) of a 13-state."""
    return np.concatenate([x[POS], x[VEL], euler_zyx_from_quat(x[QUAT]), x[RATE]])
