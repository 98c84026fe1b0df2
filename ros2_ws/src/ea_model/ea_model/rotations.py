"""Rotations: Hamilton unit quaternions, rotation matrices, ZYX Euler angles, SO(3) exp/log.

Conventions (eq:quat_def): q = (q0, q1, q2, q3) = (w, x, y, z), scalar first, maps body B to
inertial I, so R(q) v^B = v^I. ROS messages order quaternions (x, y, z, w); the nodes convert.
ZYX Euler angles Theta = (roll phi, pitch theta, yaw psi) with R = Rz(psi) Ry(theta) Rx(phi).

Every function here is a compiled kernel (callable from Python and from other kernels); the
``*_into`` forms write into a caller-provided array (the hot path allocates nothing). The
``*_many`` forms take stacked (N, ...) arrays (analysis over whole flights).
"""

from __future__ import annotations

import math

import numpy as np

from ea_model.jit import kernel


@kernel
def skew(v: np.ndarray) -> np.ndarray:
    """[v]x, so that skew(a) @ b == cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@kernel
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@kernel
def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p ⊙ q."""
    pw, px, py, pz = p[0], p[1], p[2], p[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    return np.array([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ])


@kernel
def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """q*, the inverse of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


@kernel
def quat_normalize_into(q: np.ndarray, out: np.ndarray) -> None:
    """out = q / |q| with the scalar part made non-negative (q and -q are the same rotation)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 0.0 and n < math.inf):
        raise ValueError("quaternion has no direction (zero, infinite or NaN norm)")
    scale = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    for i in range(4):
        out[i] = q[i] * scale


@kernel
def quat_normalize(q: np.ndarray) -> np.ndarray:
    """q / |q| with the scalar part made non-negative (q and -q are the same rotation)."""
    out = np.empty(4)
    quat_normalize_into(np.asarray(q, dtype=np.float64), out)
    return out


@kernel
def quat_to_rotmat_into(q: np.ndarray, rotation: np.ndarray) -> None:
    """rotation = R(q) in SO(3) for a unit quaternion (body to inertial)."""
    quat_components_to_rotmat_into(q[0], q[1], q[2], q[3], rotation)


@kernel
def quat_components_to_rotmat_into(w: float, x: float, y: float, z: float, rotation: np.ndarray) -> None:
    """rotation = R(q) in SO(3) for the unit quaternion q = (w, x, y, z) given as scalars (body to inertial)."""
    rotation[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    rotation[0, 1] = 2.0 * (x * y - w * z)
    rotation[0, 2] = 2.0 * (x * z + w * y)
    rotation[1, 0] = 2.0 * (x * y + w * z)
    rotation[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    rotation[1, 2] = 2.0 * (y * z - w * x)
    rotation[2, 0] = 2.0 * (x * z - w * y)
    rotation[2, 1] = 2.0 * (y * z + w * x)
    rotation[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@kernel
def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """R(q) in SO(3) for a unit quaternion (body to inertial)."""
    rotation = np.empty((3, 3))
    quat_to_rotmat_into(q, rotation)
    return rotation


@kernel
def rotmat_to_quat_into(m: np.ndarray, out: np.ndarray) -> None:
    """out = unit quaternion (w >= 0) of a rotation matrix (Shepperd's numerically stable branch)."""
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        out[0], out[1], out[2], out[3] = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (
            m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        out[0], out[1], out[2], out[3] = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (
            m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        out[0], out[1], out[2], out[3] = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (
            m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        out[0], out[1], out[2], out[3] = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (
            m[1, 2] + m[2, 1]) / s, 0.25 * s
    quat_normalize_into(out, out)


@kernel
def rotmat_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix."""
    out = np.empty(4)
    rotmat_to_quat_into(rotation, out)
    return out


@kernel
def rotmat_from_euler_zyx(euler: np.ndarray) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi) for euler = (phi, theta, psi)."""
    phi, theta, psi = euler[0], euler[1], euler[2]
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


@kernel
def euler_zyx_from_rotmat_into(rotation: np.ndarray, out: np.ndarray) -> None:
    """out = (phi, theta, psi) of R = Rz Ry Rx; theta in [-pi/2, pi/2], phi and psi in (-pi, pi]."""
    sin_theta = -rotation[2, 0]
    out[1] = math.asin(max(-1.0, min(1.0, sin_theta)))
    out[0] = math.atan2(rotation[2, 1], rotation[2, 2])
    out[2] = math.atan2(rotation[1, 0], rotation[0, 0])


@kernel
def euler_zyx_from_rotmat(rotation: np.ndarray) -> np.ndarray:
    """(phi, theta, psi) of R = Rz Ry Rx."""
    out = np.empty(3)
    euler_zyx_from_rotmat_into(rotation, out)
    return out


@kernel
def quat_from_euler_zyx(euler: np.ndarray) -> np.ndarray:
    """Unit quaternion of ZYX Euler angles."""
    cf, sf = math.cos(0.5 * euler[0]), math.sin(0.5 * euler[0])
    ct, st = math.cos(0.5 * euler[1]), math.sin(0.5 * euler[1])
    cp, sp = math.cos(0.5 * euler[2]), math.sin(0.5 * euler[2])
    return quat_normalize(np.array([
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    ]))


@kernel
def euler_zyx_from_quat(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles of a unit quaternion."""
    return euler_zyx_from_rotmat(quat_to_rotmat(q))


@kernel
def quat_exp_into(rotation_vector: np.ndarray, out: np.ndarray) -> None:
    """out = Exp(phi): the unit quaternion of a rotation by |phi| about phi/|phi|."""
    x, y, z = rotation_vector[0], rotation_vector[1], rotation_vector[2]
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-8:
        # Second-order series keeps the map smooth (and exact to double precision) near zero.
        out[0], out[1], out[2], out[3] = 1.0 - angle * angle / 8.0, 0.5 * x, 0.5 * y, 0.5 * z
        quat_normalize_into(out, out)
        return
    half = math.sin(0.5 * angle) / angle
    out[0], out[1], out[2], out[3] = math.cos(0.5 * angle), half * x, half * y, half * z


@kernel
def quat_exp(rotation_vector: np.ndarray) -> np.ndarray:
    """Exp map R^3 -> S^3."""
    out = np.empty(4)
    quat_exp_into(np.asarray(rotation_vector, dtype=np.float64), out)
    return out


@kernel
def quat_log_into(q: np.ndarray, out: np.ndarray) -> None:
    """out = Log(q): the rotation vector (|phi| <= pi) of a quaternion (normalized first)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not (n > 0.0 and n < math.inf):
        raise ValueError("quaternion has no direction (zero, infinite or NaN norm)")
    scale = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    w, x, y, z = q[0] * scale, q[1] * scale, q[2] * scale, q[3] * scale
    vector_norm = math.sqrt(x * x + y * y + z * z)
    if vector_norm < 1e-12:
        out[0], out[1], out[2] = 2.0 * x, 2.0 * y, 2.0 * z
        return
    factor = 2.0 * math.atan2(vector_norm, w) / vector_norm
    out[0], out[1], out[2] = factor * x, factor * y, factor * z


@kernel
def quat_log(q: np.ndarray) -> np.ndarray:
    """Log map S^3 -> R^3 (rotation vector with |phi| <= pi)."""
    out = np.empty(3)
    quat_log_into(np.asarray(q, dtype=np.float64), out)
    return out


@kernel
def relative_rotation_vector_into(q_from: np.ndarray, q_to: np.ndarray, out: np.ndarray) -> None:
    """out = Log(q_from* ⊙ q_to): the body-frame rotation from q_from to q_to."""
    aw, ax, ay, az = q_from[0], -q_from[1], -q_from[2], -q_from[3]
    bw, bx, by, bz = q_to[0], q_to[1], q_to[2], q_to[3]
    relative = np.empty(4)
    relative[0] = aw * bw - ax * bx - ay * by - az * bz
    relative[1] = aw * bx + ax * bw + ay * bz - az * by
    relative[2] = aw * by - ax * bz + ay * bw + az * bx
    relative[3] = aw * bz + ax * by - ay * bx + az * bw
    quat_log_into(relative, out)


def so3_exp(rotation_vector: np.ndarray) -> np.ndarray:
    """Exp: R^3 -> SO(3) (Rodrigues)."""
    return quat_to_rotmat(quat_exp(np.asarray(rotation_vector, dtype=float)))


def so3_log(rotation: np.ndarray) -> np.ndarray:
    """Log: SO(3) -> R^3."""
    return quat_log(rotmat_to_quat(np.asarray(rotation, dtype=float)))


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap to (-pi, pi] (scalars or arrays, plain numpy)."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def small_angle_rotmat(rotation_vector: np.ndarray) -> np.ndarray:
    """First-order map I + [phi]x, valid for |phi| << 1 rad."""
    return np.eye(3) + skew(np.asarray(rotation_vector, dtype=float))


@kernel
def euler_zyx_from_quat_many(quaternions: np.ndarray) -> np.ndarray:
    """(N, 3) ZYX Euler angles of (N, 4) unit quaternions."""
    n = quaternions.shape[0]
    out = np.empty((n, 3))
    rotation = np.empty((3, 3))
    for i in range(n):
        quat_to_rotmat_into(quaternions[i], rotation)
        euler_zyx_from_rotmat_into(rotation, out[i])
    return out


@kernel
def quat_to_rotmat_many(quaternions: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) unit quaternions."""
    n = quaternions.shape[0]
    out = np.empty((n, 3, 3))
    for i in range(n):
        quat_to_rotmat_into(quaternions[i], out[i])
    return out


@kernel
def rotmat_to_quat_many(rotations: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w >= 0) of (N, 3, 3) rotation matrices."""
    n = rotations.shape[0]
    out = np.empty((n, 4))
    for i in range(n):
        rotmat_to_quat_into(rotations[i], out[i])
    return out
