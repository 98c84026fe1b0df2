"""The full reference at one instant: flat outputs with derivatives and the flatness-derived state.

Shared by ``ea_reference`` (which produces it) and ``ea_controller`` (which tracks it), and
carried on /reference by the graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ea_model.rotations import euler_zyx_from_rotmat, quat_normalize, quat_to_rotmat, rotmat_to_quat
from ea_model.state import make_state


@dataclass(frozen=True)
class ReferenceState:
    """Reference x_ref(t) (eq:ref_diff) and its derivatives; inertial vectors in ENU `world`."""

    time: float
    position: np.ndarray  # xi_ref^I [m]
    velocity: np.ndarray  # xi_dot_ref^I [m/s]
    acceleration: np.ndarray  # [m/s^2]
    jerk: np.ndarray  # [m/s^3]
    snap: np.ndarray  # [m/s^4]
    yaw: float  # psi_ref [rad]
    yaw_rate: float  # [rad/s]
    yaw_acceleration: float  # [rad/s^2]
    rotation: np.ndarray  # R_ref (body to world), from flatness
    euler: np.ndarray  # (phi, theta, psi)_ref, ZYX
    body_velocity: np.ndarray  # v_ref^B = R_ref^T xi_dot_ref
    body_rates: np.ndarray  # omega_ref^B
    body_angular_acceleration: np.ndarray  # omega_dot_ref^B
    thrust: float  # collective thrust m |a + g e_z| [N]

    def state12(self) -> np.ndarray:
        """The paper's 12-state reference (xi, v^B, Theta, omega^B)."""
        return np.concatenate([self.position, self.body_velocity, self.euler, self.body_rates])

    def state13(self) -> np.ndarray:
        """The reference as a 13-state (quaternion attitude), e.g. to start the vehicle on it."""
        return make_state(self.position, self.body_velocity, rotmat_to_quat(self.rotation), self.body_rates)


_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


def reference_from_setpoint(
    time: float,
    position: np.ndarray,
    quaternion: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    body_rates: np.ndarray,
    body_angular_acceleration: np.ndarray,
    params,
) -> ReferenceState:
    """Rebuild a ReferenceState from what /reference carries (position, attitude quaternion
    (w, x, y, z), world velocity and acceleration, body rates and angular acceleration).

    R from the quaternion, v^B = R^T v, Euler angles and yaw from R, thrust = m |a + g e_z|;
    jerk, snap and the yaw derivatives are not carried and are zero.
    """
    q = quat_normalize(np.asarray(quaternion, dtype=float))
    rotation = quat_to_rotmat(q)
    euler = euler_zyx_from_rotmat(rotation)
    v = np.array(velocity, dtype=float)
    a = np.array(acceleration, dtype=float)
    thrust_vector = a + np.array([0.0, 0.0, params.gravity])
    return ReferenceState(
        time=float(time),
        position=np.array(position, dtype=float),
        velocity=v,
        acceleration=a,
        jerk=np.zeros(3),
        snap=np.zeros(3),
        yaw=float(euler[2]),
        yaw_rate=0.0,
        yaw_acceleration=0.0,
        rotation=rotation,
        euler=euler,
        body_velocity=rotation.T @ v,
        body_rates=np.array(body_rates, dtype=float),
        body_angular_acceleration=np.array(body_angular_acceleration, dtype=float),
        thrust=params.mass * float(np.linalg.norm(thrust_vector)),
    )


def setpoint_quaternion(ref: ReferenceState) -> np.ndarray:
    """The reference attitude as the quaternion /reference carries."""
    return rotmat_to_quat(ref.rotation)


def project_to_setpoint(ref: ReferenceState, params) -> ReferenceState:
    """What the controller node sees of ``ref`` after the trip over /reference (same floats)."""
    return reference_from_setpoint(
        ref.time, ref.position, setpoint_quaternion(ref), ref.velocity, ref.acceleration, ref.body_rates,
        ref.body_angular_acceleration, params,
    )
