"""The full reference at one instant: flat outputs with derivatives and the flatness-derived state.

Shared by ``ea_reference`` (which produces it) and ``ea_controller`` (which tracks it), and
carried on /reference by the graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ea_model.rotations import rotmat_to_quat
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
