"""The geometric SE(3) tracking controller (Lee, Leok & McClamroch 2010, "Geometric tracking control of a
quadrotor UAV on SE(3)"; the GC row of t:paradigms), on the INDI controller's reference, mixer and saturation.

Frames as in the rest of the stack: world ENU (e_3 up), body FLU, R body to world; Lee's NED law then reads
(his force and moment laws with e_3 up and f along +b_3)
  e_x = x̂ - x_d,  e_v = R̂ v̂^B - ẋ_d                                   (world position and velocity errors)
  A   = -k_x e_x - k_v e_v + m g e_3 + m ẍ_d,       f = A · R̂ e_3
  b_3d = A/|A|,  b_2d = b_3d × b_1d / |b_3d × b_1d|,  R_d = [b_2d × b_3d, b_2d, b_3d]
  e_R = ½ (R_dᵀ R̂ - R̂ᵀ R_d)^∨,  e_Ω = Ω̂ - R̂ᵀ R_d Ω_d
  M   = -k_R e_R - k_Ω e_Ω + Ω̂ × JΩ̂ - J(Ω̂^ R̂ᵀ R_d Ω_d - R̂ᵀ R_d Ω̇_d)
with k_x = m diag(K_p), k_v = m diag(K_v), k_R = J diag(K_R), k_Ω = J diag(K_Ω) (``controller.geometric``:
per-axis, mass- and inertia-normalised gains; J is diagonal, so these are Lee's gain matrices) and m, J the
controller's model (``controller.model`` scales them, as for INDI). Choices the paper leaves open:

* b_1d is the reference attitude's body x axis, R_ref e_1 (the setpoint carries R_ref, not a yaw): Lee's
  projection of it onto the plane normal to b_3d. On the reference (b_3d = R_ref e_3) this gives R_d = R_ref
  exactly, so the setpoint's body rates and angular acceleration (those of R_ref) are Ω_d and Ω̇_d of R_d
  there; off the reference they are used as they are (Lee differentiates R_d itself, feedback included).
  RotorPy's SE3Control projects the level heading c_1 = (cos ψ, sin ψ, 0) instead: the two coincide for a
  level reference (R_ref = Rz(ψ)) and differ by a rotation about b_3d for a tilted one.
* |A| is capped at ``geometric.max_thrust_fraction`` of the rotors' 4 T_max, altitude first, as the
  flatness law caps its thrust vector (not in Lee's law; D_THRUST_CAPPED flags it): a demand beyond the
  rotors would otherwise leave no torque to steer the thrust. Inside the cap the law is Lee's exactly.
* No drag or rotational-damping compensation (Lee's law has none; INDI's model inversion has them).

Estimation awareness (``controller.mode = ea``; section "Estimation-Aware Control Synthesis"):

* additive: Δ(η) = (I - Σ̄) ẋ̂ (eq:EA_act, eq:corr) with ẋ̂ = (v̇^B, ω̇^B) of the model at (x̂_k, u_{k-1})
  (``controller.xdot_source``, as INDI), injected into the force and moment feed-forward as the DF and FL
  rows of t:paradigms add Δ(η) to the nominal input: A += m R̂ Δ_v (Δ_v is a body acceleration),
  M += J Δ_ω. Since Σ̄ has a unit diagonal, Δ = -offdiag(Σ̄) ẋ̂ vanishes for uncorrelated errors.
* parametric: the GC row's K(η): K_p and K_v scaled by s(η) = ``ea_controller.awareness.gain_scale``.

Baseline is the plain law. The controller's actuator model u_act, the diagnostics vector, ``observe``,
``mode`` and ``step_from_state`` are those of :class:`ea_controller.indi.Controller`; the kernels are in
:mod:`ea_controller.geometric_kernels`.
"""

from __future__ import annotations

import numpy as np
from ea_model.params import VehicleParams
from ea_model.settings import InitialConditions
from ea_model.state import (
    ODOM_ANGULAR,
    ODOM_LINEAR,
    ODOM_TWIST_COVARIANCE,
    STATE_DIM,
    state_from_odometry_into,
)
from ea_model.timing import StateSource

from ea_controller.awareness import covariance_error, gain_scale
from ea_controller.config import ControllerConfig, GeometricConfig, Mode, XdotSource
from ea_controller.control_kernels import OK, sensor_acceleration_into
from ea_controller.diagnostics import D_EA, D_GAIN_SCALE
from ea_controller.geometric_kernels import (
    F_DESIRED,
    FRAMES_SHAPE,
    GEOMETRIC_GAINS_SIZE,
    MATRICES_SHAPE,
    V_ERRORS,
    VECTORS_SHAPE,
    geometric_step_kernel,
    geometric_wrench_into,
)
from ea_controller.indi import Controller


class GeometricController(Controller):
    """Lee's SE(3) tracking law (module docstring) with the INDI controller's contract: :meth:`step` returns
    the saturated u_cmd = (f [N], τ_x, τ_y, τ_z [N m]), advances the actuator model u_act and fills
    ``diagnostics`` (det Σ̄, Σ̄ statistics, D_SATURATED, D_EA, D_DELTA_NORM, D_EA_CHANGE, D_THRUST_CAPPED,
    D_GAIN_SCALE). ``unsaturated`` holds the last command before the rotor saturation, ``nu`` the demanded
    world acceleration A/m - g e_3 and body angular acceleration J⁻¹(M - Ω × JΩ)."""

    def __init__(self, dt: float, params: VehicleParams, config: ControllerConfig,
                 initial: InitialConditions | None = None, *, u_act0: np.ndarray | None = None,
                 filter_actuator: bool = True) -> None:
        """Start with the actuator model at ``initial.command`` (or ``u_act0``); gains from config.geometric."""
        super().__init__(dt, params, config, initial, u_act0=u_act0, filter_actuator=filter_actuator)
        self._geometric_gains = np.array(config.geometric.packed)  # writable: one kernel signature with K(η)
        self._scaled_geometric_gains = np.array(self._geometric_gains)  # K(η), written at every parametric step
        self._flies_on_truth = config.state_source == StateSource.TRUTH
        self._x_hat = np.zeros(STATE_DIM)
        self._matrices = np.zeros(MATRICES_SHAPE)
        self._vectors = np.zeros(VECTORS_SHAPE)
        self._frames = np.zeros(FRAMES_SHAPE)
        self._thrust_vector = np.zeros(3)
        self._nominal = np.zeros(4)
        self.unsaturated = self.u_cmd.copy()

    @property
    def desired_attitude(self) -> np.ndarray:
        """R_d of the last step (3x3, body to world; a view of the workspace)."""
        return self._frames[F_DESIRED]

    @property
    def attitude_error(self) -> np.ndarray:
        """e_R of the last step (3; a view)."""
        return self._vectors[V_ERRORS, 0:3]

    @property
    def rate_error(self) -> np.ndarray:
        """e_Ω of the last step (3; a view)."""
        return self._vectors[V_ERRORS, 3:6]

    def _xdot(self, state: np.ndarray) -> tuple[bool, np.ndarray]:
        """(ẋ̂ given, u_{k-1}) for ``controller.xdot_source`` exactly as INDI's step prepares them: the model at
        u_act (False), the backward difference of the estimates, or the low-passed IMU with the low-passed
        actuator state. ẋ̂ enters the geometric law only through the additive awareness term."""
        if self._source == XdotSource.OBSERVER:
            given = False
            if self._has_previous:  # backward difference of the body velocity and rates over one control period
                self.xdot[0:3] = (state[ODOM_LINEAR] - self._previous_state[ODOM_LINEAR]) / self.dt
                self.xdot[3:6] = (state[ODOM_ANGULAR] - self._previous_state[ODOM_ANGULAR]) / self.dt
                given = True
            self._previous_state[:] = state
            self._has_previous = True
            return given, self.u_act
        if self._source == XdotSource.SENSOR:
            if not self._observed:
                raise ValueError("controller.xdot_source = sensor: observe() the step's IMU sample before step()")
            state_from_odometry_into(state, self._sensor_state)
            sensor_acceleration_into(self._sensor_state, self._filtered[0:3], self._filtered[3:6],
                                     self.params.packed, self.xdot)
            self._u_base[:] = self._filtered[6:10] if self._filter_actuator else self.u_act
            return True, self._u_base
        return False, self.u_act

    def step(self, odometry: np.ndarray, setpoint: np.ndarray, truth: np.ndarray | None = None) -> np.ndarray:
        """cmd_k from the estimate (odometry vector: x̂ and Σ) and the setpoint vector (the INDI contract).

        ``truth`` is flown on instead of x̂ when ``config.state_source = truth`` (Σ still from ``odometry``).
        Returns ``u_cmd`` (the controller's array: copy it to keep it). In additive EA mode an invalid Σ
        raises ValueError naming the entry (nothing changes then); without a valid Σ det Σ̄ is NaN.
        """
        state = odometry
        if self._flies_on_truth:
            if truth is None:
                raise ValueError("controller.state_source = truth needs the ground truth at every control step")
            state = truth
        given, u_base = self._xdot(state)
        ea = self._mode == Mode.EA
        gains = self._geometric_gains
        scale = 1.0
        if ea and self._parametric:  # K(η): K_p, K_v backed off (ea_controller.awareness.gain_scale)
            scale = gain_scale(odometry[ODOM_TWIST_COVARIANCE], self.config.parametric)
            gains = self._scaled_geometric_gains
            np.multiply(self._geometric_gains[0:6], scale, out=gains[0:6])  # K_p, K_v
        p = self.params
        code, row, column = geometric_step_kernel(
            state, odometry, setpoint, ea and not self._parametric, gains, p.packed, p.allocation,
            p.allocation_inverse, self.physics_dt, given, self.xdot, u_base,
            0 if self._source == XdotSource.SENSOR else self.config.period_steps, self._x_hat, self._matrices,
            self._vectors, self._frames, self._thrust_vector, self._nominal, self.unsaturated, self.u_act,
            self.u_cmd, self.nu, self.diagnostics)
        if code != OK:
            raise covariance_error(code, row, column, odometry[ODOM_TWIST_COVARIANCE].reshape(6, 6))
        self.diagnostics[D_GAIN_SCALE] = scale
        if ea:
            self.diagnostics[D_EA] = 1.0
        return self.u_cmd


def geometric_wrench(x_hat: np.ndarray, setpoint: np.ndarray, params: VehicleParams,
                     gains: GeometricConfig | None = None, awareness: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Lee's unsaturated (f, M) at the 13-state ``x_hat`` for a setpoint vector, R_d, and whether |A| was
    capped (allocating; tests and analysis). ``awareness`` = Δ(η) (6; None: the plain law)."""
    config = GeometricConfig() if gains is None else gains
    if config.packed.shape != (GEOMETRIC_GAINS_SIZE,):
        raise ValueError(f"geometric gains: {config.packed.shape[0]} packed values; expected {GEOMETRIC_GAINS_SIZE}")
    delta = np.zeros(6) if awareness is None else np.ascontiguousarray(awareness, dtype=float)
    if delta.shape != (6,):
        raise ValueError(f"awareness must have 6 entries (Δ_v, Δ_ω); got shape {delta.shape}")
    frames, wrench = np.zeros(FRAMES_SHAPE), np.zeros(4)
    capped = geometric_wrench_into(np.ascontiguousarray(x_hat, dtype=float), np.ascontiguousarray(
        setpoint, dtype=float), config.packed, params.packed, delta, frames, np.zeros(3), np.zeros(6), wrench,
        np.zeros(6))
    return wrench, frames[F_DESIRED].copy(), bool(capped)
