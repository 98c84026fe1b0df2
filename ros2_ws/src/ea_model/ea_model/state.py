"""State layout (eq:states), the 12-dimensional error coordinates, and the stack's state convention.

Full state x in R^13: inertial position xi^I (ENU `world`), body velocity v^B (FLU `base_link`),
unit quaternion q (body to world, scalar first), body rates omega^B.

Error coordinates delta in R^12 (eq:jacobians): (delta xi, delta v^B, delta theta, delta omega^B)
with the attitude error on the right, R = R_hat Exp(delta theta), i.e. expressed in the body frame.

State convention (plant, EKF and controller alike): each component owns preallocated float64
arrays (``x``, ``P``, ``u_act``, ...) that its step updates **in place**; a step returns nothing
(or a view of a preallocated output). Callers that need a snapshot copy it. Kernels take their
inputs and outputs as arrays and allocate nothing on the hot path; the allocating functions
below (``retract``, ``difference``, ...) are for tests and analysis.

The layout constants (``STATE_DIM``, ``POS`` ... ``RATE``, ``ERR_*``) and the state's wire form, the
odometry vector (``ODOM_*``, :func:`states_from_odometry`), live here; importing this module compiles
nothing and imports no numba (``ea_model.jit`` compiles a kernel at its first call), so readers of
recordings use it too.
"""

from __future__ import annotations

import numpy as np

from ea_model.jit import kernel
from ea_model.rotations import (
    euler_zyx_from_quat_many,
    quat_exp_into,
    quat_from_euler_zyx,
    quat_normalize,
    quat_normalize_into,
    relative_rotation_vector_into,
)

STATE_DIM = 13
ERROR_DIM = 12
INPUT_DIM = 4

POS = slice(0, 3)
VEL = slice(3, 6)
QUAT = slice(6, 10)  # (w, x, y, z), scalar first
RATE = slice(10, 13)

ERR_POS = slice(0, 3)
ERR_VEL = slice(3, 6)
ERR_ATT = slice(6, 9)
ERR_RATE = slice(9, 12)

# Rows (v_dot^B, omega_dot^B) of the error-state derivative: the acceleration rows INDI inverts.
ACCEL_ROWS = np.r_[3:6, 9:12]

HOVER_AT_ORIGIN = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

# --- nav_msgs/Odometry: pose.pose.position, pose.pose.orientation (x, y, z, w), pose.covariance (6x6 row
# major), twist.twist.linear, twist.twist.angular, twist.covariance (6x6 row major)

ODOM_POSITION = slice(0, 3)
ODOM_ORIENTATION_XYZW = slice(3, 7)
ODOM_POSE_COVARIANCE = slice(7, 43)
ODOM_LINEAR = slice(43, 46)
ODOM_ANGULAR = slice(46, 49)
ODOM_TWIST_COVARIANCE = slice(49, 85)
ODOM_SIZE = 85

#: Where (w, x, y, z) sit in a message's (x, y, z, w) quaternion.
WXYZ_FROM_XYZW = (3, 0, 1, 2)


def states_from_odometry(odometry: np.ndarray) -> np.ndarray:
    """(N, 13) states (q = (w, x, y, z)) of (N, 85) odometry vectors (a single vector gives (1, 13))."""
    odometry = np.atleast_2d(odometry)
    out = np.empty((odometry.shape[0], STATE_DIM))
    out[:, POS] = odometry[:, ODOM_POSITION]
    out[:, VEL] = odometry[:, ODOM_LINEAR]
    out[:, QUAT] = odometry[:, ODOM_ORIENTATION_XYZW][:, WXYZ_FROM_XYZW]
    out[:, RATE] = odometry[:, ODOM_ANGULAR]
    return out


@kernel
def state_from_odometry_into(odometry: np.ndarray, x: np.ndarray) -> None:
    """x (13-state, q = (w, x, y, z)) from an odometry vector."""
    for i in range(3):
        x[i] = odometry[i]
        x[3 + i] = odometry[43 + i]
        x[10 + i] = odometry[46 + i]
    x[6] = odometry[6]
    x[7] = odometry[3]
    x[8] = odometry[4]
    x[9] = odometry[5]


@kernel
def state_to_odometry_into(x: np.ndarray, odometry: np.ndarray) -> None:
    """The pose and twist of an odometry vector from a 13-state (covariances untouched)."""
    for i in range(3):
        odometry[i] = x[i]
        odometry[43 + i] = x[3 + i]
        odometry[46 + i] = x[10 + i]
    odometry[3] = x[7]
    odometry[4] = x[8]
    odometry[5] = x[9]
    odometry[6] = x[6]


def make_state(
    position: np.ndarray, body_velocity: np.ndarray, quaternion: np.ndarray, body_rates: np.ndarray
) -> np.ndarray:
    """Pack (xi^I, v^B, q, omega^B) into the 13-vector, normalizing q."""
    x = np.empty(STATE_DIM)
    x[POS] = position
    x[VEL] = body_velocity
    x[QUAT] = quat_normalize(np.asarray(quaternion, dtype=float))
    x[RATE] = body_rates
    return x


def hover_state(position: np.ndarray | None = None, yaw: float = 0.0) -> np.ndarray:
    """At rest at ``position`` with heading ``yaw``."""
    p = np.zeros(3) if position is None else np.asarray(position, dtype=float)
    return make_state(p, np.zeros(3), quat_from_euler_zyx(np.array([0.0, 0.0, yaw])), np.zeros(3))


@kernel
def retract_into(x: np.ndarray, delta: np.ndarray, out: np.ndarray) -> None:
    """out = x ⊕ delta: a 12-dim error applied to a 13-dim state (attitude on the right). ``out`` may be ``x``."""
    rotation = np.empty(4)
    quat_exp_into(delta[6:9], rotation)
    w, qx, qy, qz = x[6], x[7], x[8], x[9]
    rw, rx, ry, rz = rotation[0], rotation[1], rotation[2], rotation[3]
    for i in range(3):
        out[i] = x[i] + delta[i]
        out[3 + i] = x[3 + i] + delta[3 + i]
        out[10 + i] = x[10 + i] + delta[9 + i]
    out[6] = w * rw - qx * rx - qy * ry - qz * rz
    out[7] = w * rx + qx * rw + qy * rz - qz * ry
    out[8] = w * ry - qx * rz + qy * rw + qz * rx
    out[9] = w * rz + qx * ry - qy * rx + qz * rw
    quat_normalize_into(out[6:10], out[6:10])


@kernel
def difference_into(x: np.ndarray, x_ref: np.ndarray, out: np.ndarray) -> None:
    """out = x ⊖ x_ref: the 12-dim error delta with x = x_ref ⊕ delta."""
    for i in range(3):
        out[i] = x[i] - x_ref[i]
        out[3 + i] = x[3 + i] - x_ref[3 + i]
        out[9 + i] = x[10 + i] - x_ref[10 + i]
    relative_rotation_vector_into(x_ref[6:10], x[6:10], out[6:9])


def retract(x: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """x ⊕ delta (allocating)."""
    out = np.empty(STATE_DIM)
    retract_into(np.asarray(x, dtype=float), np.asarray(delta, dtype=float), out)
    return out


def difference(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
    """x ⊖ x_ref (allocating)."""
    out = np.empty(ERROR_DIM)
    difference_into(np.asarray(x, dtype=float), np.asarray(x_ref, dtype=float), out)
    return out


@kernel
def difference_many(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
    """(N, 12) errors x_i ⊖ x_ref_i of two (N, 13) state tracks."""
    out = np.empty((x.shape[0], ERROR_DIM))
    for i in range(x.shape[0]):
        difference_into(x[i], x_ref[i], out[i])
    return out


def to_euler_state(x: np.ndarray) -> np.ndarray:
    """The paper's 12-state (xi^I, v^B, Theta = (phi, theta, psi), omega^B) of a 13-state (or (N, 13) states)."""
    states = np.atleast_2d(np.asarray(x, dtype=float))
    out = np.concatenate([states[:, POS], states[:, VEL], euler_zyx_from_quat_many(np.ascontiguousarray(
        states[:, QUAT])), states[:, RATE]], axis=1)
    return out[0] if np.ndim(x) == 1 else out


__all__ = [
    "ACCEL_ROWS",
    "ERROR_DIM",
    "ERR_ATT",
    "ERR_POS",
    "ERR_RATE",
    "ERR_VEL",
    "HOVER_AT_ORIGIN",
    "INPUT_DIM",
    "ODOM_ANGULAR",
    "ODOM_LINEAR",
    "ODOM_ORIENTATION_XYZW",
    "ODOM_POSE_COVARIANCE",
    "ODOM_POSITION",
    "ODOM_SIZE",
    "ODOM_TWIST_COVARIANCE",
    "POS",
    "QUAT",
    "RATE",
    "STATE_DIM",
    "VEL",
    "difference",
    "difference_into",
    "difference_many",
    "hover_state",
    "make_state",
    "retract",
    "retract_into",
    "state_from_odometry_into",
    "state_to_odometry_into",
    "states_from_odometry",
    "to_euler_state",
]
