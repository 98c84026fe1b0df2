"""The reference at one instant: flat outputs with derivatives and the flatness-derived state.

``ea_reference`` produces it; what travels to the controller (over /reference in the graph, as an
array in the ROS-free loop) is its *setpoint vector* (:mod:`ea_model.vectors`: position, attitude
quaternion, world velocity, body rates, world acceleration, body angular acceleration). The
controller derives everything else it needs from that vector (:func:`reference_from_setpoint`), so
both backends see the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ea_model.params import VehicleParams
from ea_model.rotations import euler_zyx_from_quat_many, quat_to_rotmat_many, rotmat_to_quat
from ea_model.state import make_state

# trajectory_msgs/MultiDOFJointTrajectory with one point: transforms[0] (translation, rotation x, y, z, w),
# velocities[0] (linear = world velocity, angular = body rates), accelerations[0] (linear = world
# acceleration, angular = body angular acceleration)
SETPOINT_POSITION = slice(0, 3)
SETPOINT_ORIENTATION_XYZW = slice(3, 7)
SETPOINT_VELOCITY = slice(7, 10)
SETPOINT_BODY_RATES = slice(10, 13)
SETPOINT_ACCELERATION = slice(13, 16)
SETPOINT_BODY_ANGULAR_ACCELERATION = slice(16, 19)
SETPOINT_SIZE = 19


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

    def setpoint(self) -> np.ndarray:
        """The setpoint vector (19) this reference travels as."""
        out = np.empty(SETPOINT_SIZE)
        out[SETPOINT_POSITION] = self.position
        q = rotmat_to_quat(np.ascontiguousarray(self.rotation))
        out[SETPOINT_ORIENTATION_XYZW] = (q[1], q[2], q[3], q[0])
        out[SETPOINT_VELOCITY] = self.velocity
        out[SETPOINT_BODY_RATES] = self.body_rates
        out[SETPOINT_ACCELERATION] = self.acceleration
        out[SETPOINT_BODY_ANGULAR_ACCELERATION] = self.body_angular_acceleration
        return out


def setpoint_quaternions(setpoints: np.ndarray) -> np.ndarray:
    """(N, 4) attitude quaternions (w, x, y, z) of (N, 19) setpoint vectors."""
    xyzw = np.atleast_2d(setpoints)[:, SETPOINT_ORIENTATION_XYZW]
    return np.ascontiguousarray(np.concatenate([xyzw[:, 3:4], xyzw[:, 0:3]], axis=1))


def setpoint_state12(setpoints: np.ndarray) -> np.ndarray:
    """(N, 12) paper reference states (xi, v^B = R^T xi_dot, Theta, omega^B) of (N, 19) setpoints."""
    setpoints = np.atleast_2d(setpoints)
    quaternions = setpoint_quaternions(setpoints)
    rotation = quat_to_rotmat_many(quaternions)
    body_velocity = np.einsum("nji,nj->ni", rotation, setpoints[:, SETPOINT_VELOCITY])
    euler = euler_zyx_from_quat_many(quaternions)
    return np.concatenate([setpoints[:, SETPOINT_POSITION], body_velocity, euler, setpoints[:, SETPOINT_BODY_RATES]],
                          axis=1)


def reference_from_setpoint(time: float, setpoint: np.ndarray, params: VehicleParams) -> ReferenceState:
    """Rebuild a ReferenceState from a setpoint vector: R from the quaternion, v^B = R^T v, Euler angles
    and yaw from R, thrust = m |a + g e_z|; jerk, snap and the yaw derivatives are not carried (zero)."""
    setpoint = np.asarray(setpoint, dtype=float)
    quaternion = setpoint_quaternions(setpoint)
    rotation = quat_to_rotmat_many(quaternion)[0]
    euler = euler_zyx_from_quat_many(quaternion)[0]
    velocity = setpoint[SETPOINT_VELOCITY].copy()
    acceleration = setpoint[SETPOINT_ACCELERATION].copy()
    thrust_vector = acceleration + np.array([0.0, 0.0, params.gravity])
    return ReferenceState(
        time=float(time),
        position=setpoint[SETPOINT_POSITION].copy(),
        velocity=velocity,
        acceleration=acceleration,
        jerk=np.zeros(3),
        snap=np.zeros(3),
        yaw=float(euler[2]),
        yaw_rate=0.0,
        yaw_acceleration=0.0,
        rotation=rotation,
        euler=euler,
        body_velocity=rotation.T @ velocity,
        body_rates=setpoint[SETPOINT_BODY_RATES].copy(),
        body_angular_acceleration=setpoint[SETPOINT_BODY_ANGULAR_ACCELERATION].copy(),
        thrust=params.mass * float(np.linalg.norm(thrust_vector)),
    )
