"""The reference generator of the control loop: y_ref^(0:r)(t) (eq:ref_diff) plus the flatness state.

``make_reference(config, params)`` resolves the configuration once (period from the mean speed, the
generator for the kind and start mode) and returns a :class:`Reference`, whose ``at(t)`` gives the
:class:`ea_model.reference_state.ReferenceState` the controller tracks (its highest derivatives
feed the virtual input, eq:virtual_inp) and whose ``sample(times)`` gives the same quantities for a
batch of times at once (plots, reports, tests).

Vehicle parameters: only the mass (thrust = m c) and gravity enter. They are fixed at construction
(``make_reference(config, params)``, default ``VehicleParams()``) and can be overridden per call
with ``at(t, params)``.

Start modes apply to the lemniscate only: ``hover`` and ``lateral_step`` start at rest by
construction, so ``start`` is ignored for them (a time-scaling ramp would only delay the step).

``reference.construction`` picks how attitude, body velocity and rates follow from the flat outputs:
``flatness`` (exact, :mod:`ea_reference.flatness`) or ``paper_code`` (the public code's f_Trajectory.m,
:mod:`ea_reference.paper_code`); position, velocity, acceleration, jerk, snap, the flat yaw and the
thrust m |ξ̈ + g e_z| are the same in both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from ea_model.params import VehicleParams
from ea_model.reference_state import (
    SETPOINT_ACCELERATION,
    SETPOINT_BODY_ANGULAR_ACCELERATION,
    SETPOINT_BODY_RATES,
    SETPOINT_ORIENTATION_XYZW,
    SETPOINT_POSITION,
    SETPOINT_SIZE,
    SETPOINT_VELOCITY,
    ReferenceState,
)
from ea_model.rotations import rotmat_to_quat_many

from ea_reference._ops import ARRAY, SCALAR, Num, Ops, Vec
from ea_reference.config import ReferenceConfig, ReferenceConstruction, ReferenceKind, ReferenceStart, YawMode
from ea_reference.flatness import flat_attitude
from ea_reference.paper_code import code_attitude
from ea_reference.summary import ReferenceSummary as ReferenceSummary  # re-exported: the summary moved there
from ea_reference.summary import reference_summary as reference_summary
from ea_reference.summary import resolved_period as resolved_period
from ea_reference.trajectories import (
    PositionJet,
    YawJet,
    compose_position,
    compose_yaw,
    hover_jet,
    lateral_step_jet,
    lemniscate_jet,
    lemniscate_tangent_yaw,
    time_scaling_jet,
)

FlatFunction = Callable[[Num, Ops], tuple[PositionJet, YawJet]]


@dataclass(frozen=True)
class FlatOutputs:
    """The flat outputs and their derivatives at one instant (inertial ENU)."""

    time: float
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: float
    yaw_rate: float
    yaw_acceleration: float


@dataclass(frozen=True)
class ReferenceSamples:
    """The fields of :class:`ReferenceState` for N times, stacked: vectors (N, 3), R (N, 3, 3)."""

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acceleration: np.ndarray
    rotation: np.ndarray
    euler: np.ndarray
    body_velocity: np.ndarray
    body_rates: np.ndarray
    body_angular_acceleration: np.ndarray
    thrust: np.ndarray

    def __len__(self) -> int:
        return len(self.time)

    def state(self, i: int) -> ReferenceState:
        """Sample ``i`` as a ReferenceState."""
        return ReferenceState(
            time=float(self.time[i]),
            position=self.position[i].copy(),
            velocity=self.velocity[i].copy(),
            acceleration=self.acceleration[i].copy(),
            jerk=self.jerk[i].copy(),
            snap=self.snap[i].copy(),
            yaw=float(self.yaw[i]),
            yaw_rate=float(self.yaw_rate[i]),
            yaw_acceleration=float(self.yaw_acceleration[i]),
            rotation=self.rotation[i].copy(),
            euler=self.euler[i].copy(),
            body_velocity=self.body_velocity[i].copy(),
            body_rates=self.body_rates[i].copy(),
            body_angular_acceleration=self.body_angular_acceleration[i].copy(),
            thrust=float(self.thrust[i]),
        )


def _flat_function(config: ReferenceConfig, period: float | None) -> FlatFunction:
    """The generator t -> (position jet, yaw jet) for the configured kind and start mode."""
    center = config.center_xyz
    if config.kind == ReferenceKind.HOVER:
        def hover(t: Num, ops: Ops) -> tuple[PositionJet, YawJet]:
            zero = ops.zeros_like(t)
            return hover_jet(t, center, ops), (zero, zero, zero)

        return hover
    if config.kind == ReferenceKind.LATERAL_STEP:
        v, t0 = config.step_velocity_mps, config.step_start_s
        dur, rise = config.step_duration_s, config.step_rise_s

        def step(t: Num, ops: Ops) -> tuple[PositionJet, YawJet]:
            zero = ops.zeros_like(t)
            return lateral_step_jet(t, center, v, t0, dur, rise, ops), (zero, zero, zero)

        return step

    assert period is not None
    amplitude = config.amplitude_xyz
    tangent = config.yaw_mode == YawMode.TANGENT

    def curve(s: Num, ops: Ops) -> tuple[PositionJet, YawJet]:
        # Jet of the lemniscate in its own parameter s; yaw from the path tangent (well defined
        # even where the time scaling stops the vehicle).
        jet = lemniscate_jet(s, period, amplitude, center, ops)
        if tangent:
            return jet, lemniscate_tangent_yaw(jet[1], jet[2], jet[3], ops)
        zero = ops.zeros_like(s)
        return jet, (zero, zero, zero)

    if config.start == ReferenceStart.ON_REFERENCE:
        return curve
    ramp = config.ramp_duration_s

    def from_hover(t: Num, ops: Ops) -> tuple[PositionJet, YawJet]:
        tau = time_scaling_jet(t, ramp, ops)
        jet, yaw = curve(tau[0], ops)
        return compose_position(jet, tau), compose_yaw(yaw, tau)

    return from_hover


def _stack(v: Vec, n: int) -> np.ndarray:
    return np.column_stack([np.broadcast_to(np.asarray(c, dtype=float), (n,)) for c in v])


@dataclass(frozen=True)
class Reference:
    """A configured reference; see the module docstring. Build with :func:`make_reference`."""

    config: ReferenceConfig
    params: VehicleParams = field(default_factory=VehicleParams)
    period_s: float | None = field(init=False)  # resolved lemniscate period, None otherwise
    _flat: FlatFunction = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        period = resolved_period(self.config)
        object.__setattr__(self, "period_s", period)
        object.__setattr__(self, "_flat", _flat_function(self.config, period))

    def flat_outputs(self, t: float) -> FlatOutputs:
        """y_ref^(0:r)(t) of eq:ref_diff: position to snap and yaw to yaw acceleration."""
        t = float(t)
        (p, v, a, j, s), (psi, dpsi, ddpsi) = self._flat(t, SCALAR)
        return FlatOutputs(
            t, np.array(p), np.array(v), np.array(a), np.array(j), np.array(s),
            float(psi), float(dpsi), float(ddpsi),
        )

    def at(self, t: float, params: VehicleParams | None = None) -> ReferenceState:
        """The full reference at time ``t`` [s] (flat outputs and flatness state).

        Raises ValueError if the flat outputs demand free fall (no thrust direction).
        """
        vehicle = self.params if params is None else params
        t = float(t)
        if self.config.construction == ReferenceConstruction.PAPER_CODE:  # pointwise differences: one vectorized row
            return self.sample(np.array([t]), vehicle).state(0)
        (p, v, a, j, s), (psi, dpsi, ddpsi) = self._flat(t, SCALAR)
        att = flat_attitude(a, j, s, psi, dpsi, ddpsi, vehicle.gravity, SCALAR)
        b1, b2, b3 = att.b1, att.b2, att.b3
        rotation = np.array([
            [b1[0], b2[0], b3[0]],
            [b1[1], b2[1], b3[1]],
            [b1[2], b2[2], b3[2]],
        ])
        # ZYX angles of R (as ea_model.rotations.euler_zyx_from_rotmat, inlined for speed).
        euler = np.array([
            math.atan2(b2[2], b3[2]),
            math.asin(max(-1.0, min(1.0, -b1[2]))),
            math.atan2(b1[1], b1[0]),
        ])
        body_velocity = np.array([
            b1[0] * v[0] + b1[1] * v[1] + b1[2] * v[2],
            b2[0] * v[0] + b2[1] * v[1] + b2[2] * v[2],
            b3[0] * v[0] + b3[1] * v[1] + b3[2] * v[2],
        ])
        return ReferenceState(
            time=t,
            position=np.array(p),
            velocity=np.array(v),
            acceleration=np.array(a),
            jerk=np.array(j),
            snap=np.array(s),
            yaw=float(psi),
            yaw_rate=float(dpsi),
            yaw_acceleration=float(ddpsi),
            rotation=rotation,
            euler=euler,
            body_velocity=body_velocity,
            body_rates=np.array(att.body_rates),
            body_angular_acceleration=np.array(att.body_angular_acceleration),
            thrust=vehicle.mass * att.specific_thrust,
        )

    def sample(self, times: np.ndarray, params: VehicleParams | None = None) -> ReferenceSamples:
        """:meth:`at` for every time in the 1-D array ``times``, vectorized."""
        vehicle = self.params if params is None else params
        t = np.asarray(times, dtype=float).reshape(-1)
        n = t.shape[0]
        (p, v, a, j, s), (psi, dpsi, ddpsi) = self._flat(t, ARRAY)
        velocity = _stack(v, n)
        if self.config.construction == ReferenceConstruction.PAPER_CODE:
            code = code_attitude(self._flat, t, vehicle.gravity, self.config.gradient_step_s)
            acceleration = _stack(a, n)
            lift = acceleration + np.array([0.0, 0.0, vehicle.gravity])
            rotation, euler, body_velocity = code.rotation, code.euler, code.body_velocity
            body_rates, body_angular_acceleration = code.body_rates, code.body_angular_acceleration
            specific_thrust: Num = np.sqrt(np.sum(lift * lift, axis=1))
        else:
            att = flat_attitude(a, j, s, psi, dpsi, ddpsi, vehicle.gravity, ARRAY)
            b1, b2, b3 = _stack(att.b1, n), _stack(att.b2, n), _stack(att.b3, n)
            rotation = np.stack([b1, b2, b3], axis=-1)
            euler = np.column_stack([
                np.arctan2(b2[:, 2], b3[:, 2]),
                np.arcsin(np.clip(-b1[:, 2], -1.0, 1.0)),
                np.arctan2(b1[:, 1], b1[:, 0]),
            ])
            body_velocity = np.einsum("nji,nj->ni", rotation, velocity)
            body_rates, body_angular_acceleration = _stack(att.body_rates, n), _stack(att.body_angular_acceleration, n)
            specific_thrust = att.specific_thrust
        return ReferenceSamples(
            time=t,
            position=_stack(p, n),
            velocity=velocity,
            acceleration=_stack(a, n),
            jerk=_stack(j, n),
            snap=_stack(s, n),
            yaw=np.broadcast_to(np.asarray(psi, dtype=float), (n,)).copy(),
            yaw_rate=np.broadcast_to(np.asarray(dpsi, dtype=float), (n,)).copy(),
            yaw_acceleration=np.broadcast_to(np.asarray(ddpsi, dtype=float), (n,)).copy(),
            rotation=rotation,
            euler=euler,
            body_velocity=body_velocity,
            body_rates=body_rates,
            body_angular_acceleration=body_angular_acceleration,
            thrust=vehicle.mass * np.broadcast_to(np.asarray(specific_thrust, dtype=float), (n,)),
        )


SETPOINT_BLOCK_STEPS = 1024
"""Steps per block of :class:`SetpointTable` (blocks start at multiples of it, counted from k = 0)."""


def setpoint_vectors(samples: ReferenceSamples) -> np.ndarray:
    """(N, 19) setpoint vectors (SETPOINT_* layout of ea_model.reference_state) of stacked reference samples."""
    out = np.empty((len(samples), SETPOINT_SIZE))
    out[:, SETPOINT_POSITION] = samples.position
    quaternions = rotmat_to_quat_many(np.ascontiguousarray(samples.rotation))
    out[:, SETPOINT_ORIENTATION_XYZW] = quaternions[:, [1, 2, 3, 0]]
    out[:, SETPOINT_VELOCITY] = samples.velocity
    out[:, SETPOINT_BODY_RATES] = samples.body_rates
    out[:, SETPOINT_ACCELERATION] = samples.acceleration
    out[:, SETPOINT_BODY_ANGULAR_ACCELERATION] = samples.body_angular_acceleration
    return out


class SetpointTable:
    """The reference's setpoint vectors at t_k = k dt, what /reference carries and the controller reads.

    Evaluated vectorized (:meth:`Reference.sample`) in blocks of SETPOINT_BLOCK_STEPS aligned to
    k = 0, so every consumer (the ROS-free loop, the reference node) gets bit-identical vectors for
    the same step whatever order it asks in.
    """

    def __init__(self, reference: Reference, dt: float) -> None:
        self.reference = reference
        self.dt = dt
        self._block = -1
        self._table = np.empty((0, SETPOINT_SIZE))

    def at(self, k: int) -> np.ndarray:
        """The setpoint vector of step k (a row view of the current block)."""
        block, row = divmod(k, SETPOINT_BLOCK_STEPS)
        if block != self._block:
            steps = np.arange(block * SETPOINT_BLOCK_STEPS, (block + 1) * SETPOINT_BLOCK_STEPS)
            self._table = setpoint_vectors(self.reference.sample(steps * self.dt))
            self._block = block
        return self._table[row]


def make_reference(config: ReferenceConfig, params: VehicleParams | None = None) -> Reference:
    """The reference described by ``config`` for a vehicle with ``params`` (default VehicleParams())."""
    return Reference(config, VehicleParams() if params is None else params)
