"""Quadrotor physical parameters (paper Table t:params plus the reference code's drag and limits).

:class:`VehicleParams` is the schema section ``vehicle.``; kernels read the same numbers from
:attr:`VehicleParams.packed` (one float64 array, indices ``P_*`` below) and the rotor allocation
from :attr:`VehicleParams.allocation` / :attr:`VehicleParams.allocation_inverse`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property

import numpy as np

from ea_model.config import ConfigError, spec


class Saturation(StrEnum):
    """What limits the delivered wrench: the four rotors' thrust range, or a per-component box (public code)."""

    ROTOR = "rotor"
    WRENCH_BOX = "wrench_box"


class ActuatorLag(StrEnum):
    """First-order actuator lag: exact exponential inside the step, or the public code's forward Euler."""

    EXACT = "exact"
    EULER = "euler"


class DampingLaw(StrEnum):
    """Rotational damping: linear in the body rates (−D_ω ω), or scaled by the speed (−D_ω ‖v‖ ω, public code)."""

    LINEAR = "linear"
    SPEED_SCALED = "speed_scaled"


RPM_TO_RAD_S = 2.0 * math.pi / 60.0

# Indices into VehicleParams.packed (compile-time constants for the kernels).
P_MASS = 0
P_GRAVITY = 1
P_INERTIA = 2  # 2, 3, 4: J_xx, J_yy, J_zz
P_INERTIA_INV = 5  # 5, 6, 7
P_ARM = 8
P_THRUST_CONSTANT = 9
P_TORQUE_CONSTANT = 10
P_MAX_ROTOR_THRUST = 11
P_DRAG = 12  # 12, 13, 14: c_V per body axis
P_DAMPING = 15  # 15, 16, 17: D_omega diagonal
P_INDUCED_DRAG = 18
P_TAU = 19
P_SATURATION = 20  # 0 rotor limits, 1 wrench box
P_BOX_THRUST = 21  # 21, 22: thrust range of the wrench box [N]
P_BOX_TORQUE = 23  # 23, 24, 25: |tau| limits of the wrench box [N m]
P_LAG_EULER = 26  # 0 exact lag, 1 forward Euler
P_DAMPING_SPEED_SCALED = 27  # 0 linear damping, 1 scaled by the speed
P_EXTERNAL_FORCE = 28  # 28, 29, 30: body-frame force the model does not know [N] (the plant's disturbance)
P_EXTERNAL_TORQUE = 31  # 31, 32, 33: body-frame torque [N m]
PACKED_SIZE = 34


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
    actuator_lag: ActuatorLag = spec(
        ActuatorLag.EXACT,
        "exact: u_act(s) = u + (u_act - u) exp(-s/tau) inside the step; euler: the public code's "
        "u_act <- u_act + (dt/tau)(u - u_act), that new value held over the step (plant, EKF and controller alike)",
    )
    saturation: Saturation = spec(
        Saturation.ROTOR,
        "rotor: rotor thrusts within [0, k_T Omega_max^2] with thrust-first priority; wrench_box: each "
        "component clipped to box_thrust_range / box_torque_limit (the public code's u_sat.m)",
    )
    box_thrust_range: tuple[float, ...] = spec(
        (0.5, 19.0098), "wrench_box: collective thrust range [min, max] [N] (public code: [0.5, 2 m g])",
        minimum=0.0, length=2,
    )
    box_torque_limit: tuple[float, ...] = spec(
        (0.98163, 0.98163, 0.14724),
        "wrench_box: |tau_x|, |tau_y|, |tau_z| limits [N m] (public code: (T_max - 0.5)(l/2) sin(pi/4), and 0.15 "
        "of it for yaw)", minimum=0.0, length=3,
    )
    rotational_damping_law: DampingLaw = spec(
        DampingLaw.LINEAR,
        "linear: tau_aero = -D_omega omega (eq:aero_moment); speed_scaled: -D_omega |v^B| omega (the public "
        "code's f_x_u.m, no damping at hover)",
    )

    def __post_init__(self) -> None:
        low, high = self.box_thrust_range
        if not low < high:
            raise ConfigError(f"parameter 'vehicle.box_thrust_range' = {list(self.box_thrust_range)}: expected "
                              "[min, max] with min < max")

    def scaled(self, *, mass: float = 1.0, inertia: float = 1.0, drag: float = 1.0,
               thrust_constant: float = 1.0) -> VehicleParams:
        """These parameters with mass, inertia, drag areas and k_T multiplied by the given factors."""
        return dataclasses.replace(
            self, mass=self.mass * mass, inertia=tuple(j * inertia for j in self.inertia),
            drag_area_xy=self.drag_area_xy * drag, drag_area_z=self.drag_area_z * drag,
            thrust_constant=self.thrust_constant * thrust_constant)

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
        """The most collective thrust the actuators deliver [N]: all four rotors at Omega_max, 4 k_T Omega_max^2
        (``saturation: rotor``), or the top of ``box_thrust_range`` (``wrench_box``, the public code's u_sat.m)."""
        if self.saturation == Saturation.WRENCH_BOX:
            return float(self.box_thrust_range[1])
        return 4.0 * self.max_rotor_thrust

    @cached_property
    def hover_thrust(self) -> float:
        """Collective thrust m g that holds hover [N]."""
        return self.mass * self.gravity

    @cached_property
    def gravity_world(self) -> np.ndarray:
        """g^I in ENU: (0, 0, -g)."""
        return np.array([0.0, 0.0, -self.gravity])

    @cached_property
    def allocation(self) -> np.ndarray:
        """M with u = M T: wrench (collective thrust, tau_x, tau_y, tau_z) of the rotor thrusts T (see mixer)."""
        d = self.arm_length / math.sqrt(2.0)
        c = self.torque_constant / self.thrust_constant
        matrix = np.array([
            [1.0, 1.0, 1.0, 1.0],
            [-d, -d, d, d],
            [-d, d, d, -d],
            [-c, c, -c, c],
        ])
        matrix.setflags(write=False)
        return matrix

    @cached_property
    def allocation_inverse(self) -> np.ndarray:
        """M^-1: rotor thrusts of a wrench."""
        inverse = np.linalg.inv(self.allocation)
        inverse.setflags(write=False)
        return inverse

    @cached_property
    def packed(self) -> np.ndarray:
        """The constants the kernels read, at the ``P_*`` indices (read-only)."""
        out = np.zeros(PACKED_SIZE)
        out[P_MASS] = self.mass
        out[P_GRAVITY] = self.gravity
        out[P_INERTIA:P_INERTIA + 3] = self.inertia
        out[P_INERTIA_INV:P_INERTIA_INV + 3] = 1.0 / np.asarray(self.inertia, dtype=float)
        out[P_ARM] = self.arm_length
        out[P_THRUST_CONSTANT] = self.thrust_constant
        out[P_TORQUE_CONSTANT] = self.torque_constant
        out[P_MAX_ROTOR_THRUST] = self.max_rotor_thrust
        out[P_DRAG:P_DRAG + 3] = self.translational_drag
        out[P_DAMPING:P_DAMPING + 3] = self.rotational_damping
        out[P_INDUCED_DRAG] = self.induced_drag_coefficient
        out[P_TAU] = self.actuator_time_constant
        out[P_SATURATION] = 1.0 if self.saturation == Saturation.WRENCH_BOX else 0.0
        out[P_BOX_THRUST:P_BOX_THRUST + 2] = self.box_thrust_range
        out[P_BOX_TORQUE:P_BOX_TORQUE + 3] = self.box_torque_limit
        out[P_LAG_EULER] = 1.0 if self.actuator_lag == ActuatorLag.EULER else 0.0
        out[P_DAMPING_SPEED_SCALED] = 1.0 if self.rotational_damping_law == DampingLaw.SPEED_SCALED else 0.0
        out.setflags(write=False)
        return out
