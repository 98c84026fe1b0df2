"""Rotations: Hamilton unit quaternions, rotation matrices, ZYX Euler angles, SO(3) exp/log.

Conventions (eq:quat_def): q = (q0, q1, q2, q3) = (w, x, y, z), scalar first, maps body B to
inertial I, so R(q) v^B = v^I. ROS messages order quaternions (x, y, z, w); the nodes convert.
ZYX Euler angles Theta = (roll phi, pitch theta, yaw psi) with R = Rz(psi) Ry(theta) Rx(phi).
"""

from __future__ import annotations

import math

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """[v]x, so that skew(a) @ b == cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (written out: np.cross costs ~20 µs per call on tiny arrays)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product p ⊙ q."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.array([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """q*, the inverse of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """q / |q| with the scalar part made non-negative (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not n > 0.0 or not math.isfinite(n):
        raise ValueError(f"quaternion {q} has no direction (norm {n})")
    return q / n if q[0] >= 0.0 else -q / n


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """R(q) in SO(3) for a unit quaternion (body to inertial)."""
    w, x, y, z = q
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


def rotmat_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's numerically stable branch)."""
    m = rotation
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    return quat_normalize(q)


def rotmat_from_euler_zyx(euler: np.ndarray) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi) for euler = (phi, theta, psi)."""
    phi, theta, psi = euler
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def euler_zyx_from_rotmat(rotation: np.ndarray) -> np.ndarray:
    """(phi, theta, psi) of R = Rz Ry Rx; theta in [-pi/2, pi/2], phi and psi in (-pi, pi]."""
    sin_theta = -rotation[2, 0]
    theta = math.asin(max(-1.0, min(1.0, sin_theta)))
    phi = math.atan2(rotation[2, 1], rotation[2, 2])
    psi = math.atan2(rotation[1, 0], rotation[0, 0])
    return np.array([phi, theta, psi])


def quat_from_euler_zyx(euler: np.ndarray) -> np.ndarray:
    """Unit quaternion of ZYX Euler angles."""
    half = 0.5 * np.asarray(euler, dtype=float)
    cf, sf = math.cos(half[0]), math.sin(half[0])
    ct, st = math.cos(half[1]), math.sin(half[1])
    cp, sp = math.cos(half[2]), math.sin(half[2])
    return quat_normalize(np.array([
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    ]))


def euler_zyx_from_quat(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles of a unit quaternion."""
    return euler_zyx_from_rotmat(quat_to_rotmat(q))


def quat_exp(rotation_vector: np.ndarray) -> np.ndarray:
    """Exp map R^3 -> S^3: the unit quaternion of a rotation by |phi| about phi/|phi|."""
    angle = math.sqrt(float(rotation_vector @ rotation_vector))
    if angle < 1e-8:
        # Second-order series keeps the map smooth (and exact to double precision) near zero.
        return quat_normalize(np.array([1.0 - angle * angle / 8.0, *(0.5 * rotation_vector)]))
    axis = rotation_vector / angle
    return np.array([math.cos(0.5 * angle), *(math.sin(0.5 * angle) * axis)])


def quat_log(q: np.ndarray) -> np.ndarray:
    """Log map S^3 -> R^3 (rotation vector with |phi| <= pi)."""
    q = quat_normalize(q)
    vector_norm = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if vector_norm < 1e-12:
        return 2.0 * q[1:]
    angle = 2.0 * math.atan2(vector_norm, q[0])
    return angle * q[1:] / vector_norm


def so3_exp(rotation_vector: np.ndarray) -> np.ndarray:
    """Exp: R^3 -> SO(3) (Rodrigues)."""
    return quat_to_rotmat(quat_exp(rotation_vector))


def so3_log(rotation: np.ndarray) -> np.ndarray:
    """Log: SO(3) -> R^3."""
    return quat_log(rotmat_to_quat(rotation))


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """Wrap to (-pi, pi]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def small_angle_rotmat(rotation_vector: np.ndarray) -> np.ndarray:
    """First-order map I + [phi]x, valid for |phi| << 1 rad."""
    return np.eye(3) + skew(rotation_vector)
