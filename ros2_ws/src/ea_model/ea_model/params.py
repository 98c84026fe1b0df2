"""Quadrotor physical parameters (paper Table t:params plus the reference code's drag and limits).

The defaults mirror ``config/*.yaml`` (section ``vehicle``) and ``params/parameters.csv`` in this
package, which is a copy of the paper's table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ea_model.config import spec

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class VehicleParams:
    """Rigid body, rotor and aerodynamic constants of the quadrotor (SI units)."""

    mass: float = spec(0.9689, "vehicle mass m [kg]", minimum=0.0, exclusive_minimum=True)
    gravity: float = spec(9.81, "gravitational acceleration g [m/s^2]", minimum=0.0)
    inertia: tuple[float, ...] = spec(
        (0.0159, 0.0140, 0.0279), "principal moments of inertia J_xx, J_yy, J_zz [kg m^2]",
        minimum=0.0, exclusive_minimum=True, length=3,
    )
    arm_length: float = spec(0.15, "moment arm l [m]", minimum=0.0, exclusive_minimum=True)
    thrust_constant: float = spec(
        6.01e-6, "rotor thrust constant k_T [kg m/rad^2]", minimum=0.0, exclusive_minimum=True
    )
    torque_constant: float = spec(
        6.33e-8, "rotor torque constant k_M [kg m^2/rad^2]", minimum=0.0, exclusive_minimum=True
    )
    max_rotor_speed_rpm: float = spec(
        8000.0, "maximum rotor speed [rpm]; sets the per-rotor thrust limit k_T Omega_max^2",
        minimum=0.0, exclusive_minimum=True,
    )
    air_density: float = spec(1.225, "air density rho [kg/m^3]", minimum=0.0)
    drag_area_xy: float = spec(0.010, "cross-section A_xy for drag [m^2]", minimum=0.0)
    drag_area_z: float = spec(0.055, "cross-section A_z for drag [m^2]", minimum=0.0)
    induced_drag_coefficient: float = spec(
        0.0, "inflow coefficient k_V of the induced-drag thrust correction [kg/rad] (0 = off)",
        minimum=0.0,
    )
    actuator_time_constant: float = spec(
        0.005, "first-order actuator lag tau [s]", minimum=0.0, exclusive_minimum=True
    )

    @cached_property
    def inertia_matrix(self) -> np.ndarray:
        """J, diagonal 3x3 [kg m^2]."""
        return np.diag(np.asarray(self.inertia, dtype=float))

    @cached_property
    def inertia_inverse(self) -> np.ndarray:
        """J^-1."""
        return np.diag(1.0 / np.asarray(self.inertia, dtype=float))

    @cached_property
    def translational_drag(self) -> np.ndarray:
        """c_V = 0.5 rho [A_xy, A_xy, 1.5 A_z] of eq:aero_thrust (per body axis) [kg/m]."""
        return 0.5 * self.air_density * np.array(
            [self.drag_area_xy, self.drag_area_xy, 1.5 * self.drag_area_z]
        )

    @cached_property
    def rotational_damping(self) -> np.ndarray:
        """Diagonal of D_omega = 0.5 rho [A_xy, A_xy, 0.3 A_z] l^2 of eq:aero_moment."""
        return 0.5 * self.air_density * np.array(
            [self.drag_area_xy, self.drag_area_xy, 0.3 * self.drag_area_z]
        ) * self.arm_length**2

    @cached_property
    def max_rotor_speed(self) -> float:
        """Omega_max [rad/s]."""
        return self.max_rotor_speed_rpm * RPM_TO_RAD_S

    @cached_property
    def max_rotor_thrust(self) -> float:
        """Per-rotor thrust limit k_T Omega_max^2 [N] (eq:thrust_single at the max speed)."""
        return self.thrust_constant * self.max_rotor_speed**2

    @cached_property
    def max_collective_thrust(self) -> float:
        """All four rotors at Omega_max: 4 k_T Omega_max^2 [N]."""
        return 4.0 * self.max_rotor_thrust

    @cached_property
    def hover_thrust(self) -> float:
        """Collective thrust m g that holds hover [N]."""
        return self.mass * self.gravity

    @cached_property
    def gravity_world(self) -> np.ndarray:
        """g^I in ENU: (0, 0, -g)."""
        return np.array([0.0, 0.0, -self.gravity])
