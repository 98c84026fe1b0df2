"""INDI and estimation-aware INDI (eq:u_EA), with saturation and the controller's actuator model.

One step at t_k, from the estimate x̂_k, the twist covariance Σ_k and the reference:
  ν_k      virtual input (``virtual_input``: LQR or flatness law)
  ẋ̂_k      = (v̇^B, ω̇^B) of the model at (x̂_k, u_{k-1})
  Δ(η_k)   = (I - Σ̄_k) ẋ̂_k in EA mode, 0 in baseline mode (eq:EA_act, eq:corr)
  u_k      = u_{k-1} + ĝ^† (ν_k - ẋ̂_k + Δ(η_k))                       (eq:u_EA)
with ĝ = ∂(v̇^B, ω̇^B)/∂u at (x̂_k, u_{k-1}) (6x4; its v̇_x, v̇_y rows are zero) and u_{k-1} the
controller's *model* of the delivered wrench: its own saturated commands passed through the
modelled first-order lag (ea_model.integrator.actuator_step, the map the plant uses). u_k is then
saturated through the rotor limits (ea_model.mixer.saturate_wrench) and held for one control period.

Note (it matters for interpreting the results): ẋ̂_k is computed from the model at u_{k-1}, not
measured, and with k_V = 0 the model is affine in u with constant ĝ: ẋ̂_k = f_drift(x̂_k) + ĝ u_{k-1}.
Hence ĝ^† ĝ = I₄ (ĝ has full column rank), the increment cancels u_{k-1} exactly for *every* u_{k-1}
and the baseline command is sat(NDI), u_k = sat(ĝ^†(ν_k - f_drift(x̂_k))), inside saturation and out
of it (u_{k-1} only enters the next step through the actuator model's lag, which the cancellation
removes too). The incremental form brings no robustness to model error here. EA changes the command
only by ĝ^†(I - Σ̄)ẋ̂ = -ĝ^† offdiag(Σ̄) ẋ̂, because Σ̄ has a unit diagonal; with uncorrelated
estimation errors EA and baseline coincide. Only the rows v̇_z and ω̇ of Δ reach the command (ĝ^†
discards v̇_x, v̇_y), but those rows mix in ẋ̂_x, ẋ̂_y.

:class:`Controller` holds the controller's state in preallocated arrays (``u_act``, ``u_cmd``,
``nu``, ``diagnostics``) that :meth:`Controller.step` updates in place; the kernels are in
:mod:`ea_controller.control_kernels`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from ea_model.config import ConfigError
from ea_model.dynamics import acceleration_rows
from ea_model.integrator import actuator_step_into
from ea_model.jacobians import acceleration_input_jacobian
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState
from ea_model.sensor_suite import (
    IMU_ANGULAR_VELOCITY,
    IMU_ANGULAR_VELOCITY_COVARIANCE,
    IMU_LINEAR_ACCELERATION,
    IMU_LINEAR_ACCELERATION_COVARIANCE,
)
from ea_model.settings import InitialConditions
from ea_model.state import (
    INPUT_DIM,
    ODOM_ANGULAR,
    ODOM_LINEAR,
    ODOM_SIZE,
    ODOM_TWIST_COVARIANCE,
    hover_state,
    state_from_odometry_into,
    state_to_odometry_into,
)
from ea_model.timing import StateSource

from ea_controller.awareness import awareness_term, covariance_error, gain_scale
from ea_controller.config import Awareness, ControllerConfig, Mode, VirtualInputLaw, XdotSource
from ea_controller.control_kernels import (
    LAW_FLATNESS,
    LAW_LQR,
    OK,
    butterworth_step_into,
    controller_step_kernel,
    indi_command_kernel,
    sensor_acceleration_into,
)
from ea_controller.diagnostics import (
    D_DELTA_NORM,
    D_DET_CORRELATION,
    D_EA,
    D_GAIN_SCALE,
    D_SATURATED,
    DIAGNOSTICS_SIZE,
)
from ea_controller.virtual_input import lqr_gain


@lru_cache(maxsize=16)
def constant_input_pinv(params: VehicleParams) -> np.ndarray:
    """ĝ^† (4x6) for k_V = 0, where the effective wrench is u itself and ĝ does not depend on (x, u)."""
    pinv = np.linalg.pinv(acceleration_input_jacobian(hover_state(), np.zeros(INPUT_DIM), params))
    pinv.setflags(write=False)
    return pinv


@dataclass(frozen=True)
class Diagnostics:
    """What one INDI command computation reports (see :func:`indi_command`)."""

    det_correlation: float  # det(Σ̄); NaN when no (valid) covariance was available
    awareness_norm: float  # ‖Δ(η)‖ (0 in baseline mode)
    mode: Mode
    saturated: bool  # some rotor thrust of the unsaturated command left [0, T_max]
    nu: np.ndarray = field(default_factory=lambda: np.zeros(6))  # virtual input ν (6)
    awareness: np.ndarray = field(default_factory=lambda: np.zeros(6))  # Δ(η) (6)
    values: np.ndarray = field(default_factory=lambda: np.zeros(DIAGNOSTICS_SIZE))  # the kernel's vector


def indi_command(x_hat: np.ndarray, u_act: np.ndarray, nu: np.ndarray, sigma_twist: np.ndarray | None,
                 params: VehicleParams) -> tuple[np.ndarray, Diagnostics]:
    """Unsaturated u_k = u_{k-1} + ĝ^†(ν - ẋ̂ + Δ) (eq:u_EA); EA when Σ is given, baseline if None.

    ``u_act`` is u_{k-1}, the actuator-state model. An invalid Σ (zero, negative or non-finite
    variance) raises ValueError naming the entry.
    """
    x_hat = np.asarray(x_hat, dtype=float)
    ea = sigma_twist is not None
    covariance = np.eye(6) if sigma_twist is None else np.asarray(sigma_twist, dtype=float).reshape(6, 6)
    unsaturated, values = np.empty(4), np.empty(DIAGNOSTICS_SIZE)
    code, row, column = indi_command_kernel(x_hat, np.asarray(u_act, dtype=float), np.asarray(nu, dtype=float),
                                            covariance, ea, params.packed, params.allocation,
                                            params.allocation_inverse, constant_input_pinv(params), False,
                                            np.zeros(6), unsaturated, values)
    if code != OK:
        raise covariance_error(code, row, column, covariance)
    awareness = awareness_term(covariance, acceleration_rows(x_hat, u_act, params)) if ea else np.zeros(6)
    if not ea:
        values[D_DET_CORRELATION] = math.nan
    return unsaturated, Diagnostics(
        det_correlation=float(values[D_DET_CORRELATION]), awareness_norm=float(values[D_DELTA_NORM]),
        mode=Mode.EA if ea else Mode.BASELINE, saturated=bool(values[D_SATURATED]), nu=np.array(nu, dtype=float),
        awareness=awareness, values=values)


NO_LQR_GAIN = np.zeros((6, 12))
"""The LQR gain slot of the flatness law (the kernel reads the gain only for LAW_LQR; a controller copies it)."""
NO_LQR_GAIN.setflags(write=False)


class Controller:
    """The (EA-)INDI controller of one flight; ``mode`` may be changed between steps (it applies at the next).

    ``config.xdot_source`` chooses ẋ̂ (see ea_controller.config): with ``observer`` the controller keeps the
    state of its last step; with ``sensor`` it low-passes the IMU and its actuator model at every physics
    step (:meth:`observe`, called once per step before :meth:`step`) and the increment starts from the
    low-passed actuator state (the synchronisation every INDI implementation needs).
    ``config.model`` scales the parameters of the controller's model (mismatch); the plant and the
    estimator keep the true ones. ``filter_actuator=False`` (tests only) leaves the actuator state
    unfiltered in the sensor-based law, to show what the synchronisation buys.
    """

    def __init__(self, dt: float, params: VehicleParams, config: ControllerConfig,
                 initial: InitialConditions | None = None, *, u_act0: np.ndarray | None = None,
                 filter_actuator: bool = True) -> None:
        """Start with the actuator model at ``initial.command`` (or ``u_act0``)."""
        u0 = np.asarray((initial or InitialConditions()).command if u_act0 is None else u_act0, dtype=float)
        if u0.shape != (INPUT_DIM,):
            raise ValueError(f"u_act0 must have {INPUT_DIM} entries; got shape {u0.shape}")
        self.physics_dt = dt
        self.dt = dt * config.period_steps  # the command is held over one control period
        self.true_params = params
        self.params = config.model.apply(params)  # the controller's model of the vehicle
        self.config = config
        self.mode = config.mode
        self.u_act = u0.copy()
        self.u_cmd = u0.copy()
        self.nu = np.zeros(6)
        self.diagnostics = np.zeros(DIAGNOSTICS_SIZE)
        self.xdot = np.zeros(6)  # ẋ̂ of the last step when it did not come from the model
        self._law = LAW_LQR if config.virtual_input == VirtualInputLaw.LQR else LAW_FLATNESS
        # Writable copies: the kernel then has one signature (and one cache entry) for the nominal gains and for
        # the parametric K(η) written at every EA step (numba types a read-only array differently).
        self._gains = np.array(config.flatness.packed)
        self._lqr_gain = np.array(lqr_gain(config.lqr) if self._law == LAW_LQR else NO_LQR_GAIN)
        self._parametric = config.awareness == Awareness.PARAMETRIC
        self._scaled_gains = self._gains.copy()  # parametric awareness: K(η)
        self._scaled_lqr_gain = self._lqr_gain.copy()
        self._pinv = constant_input_pinv(self.params)
        self._odometry = np.zeros(ODOM_SIZE)
        self._source = XdotSource(config.xdot_source)
        self._previous_state = np.zeros(ODOM_SIZE)
        self._has_previous = False
        self._filter_actuator = filter_actuator
        if self._source == XdotSource.SENSOR:
            self._b, self._a = butterworth_coefficients(config.sensor_filter_cutoff_hz, dt)
            self._memory = np.zeros((2, 10))
            self._raw = np.zeros(10)  # specific force (3), differentiated gyro (3), actuator state (4)
            self._filtered = np.zeros(10)
            self._previous_gyro = np.zeros(3)
            self._previous_gyro_step = -1  # the physics step of the last gyro sample (-1: none yet)
            self._observed = 0
            self._sensor_state = np.empty(13)
            self._u_base = u0.copy()

    @property
    def mode(self) -> Mode:
        """baseline | ea: the mode of the next step (set it to switch in flight)."""
        return self._mode

    @mode.setter
    def mode(self, value: Mode | str) -> None:
        if value not in tuple(m.value for m in Mode):
            raise ValueError(f"controller mode {value!r} is not one of {', '.join(m.value for m in Mode)}")
        self._mode = Mode(value)

    def observe(self, imu: np.ndarray | None) -> None:
        """Sensor-based ẋ̂ only: one physics step's IMU sample (the /imu vector; None when there is none) into the
        low-pass filter, with the actuator model advanced to this step. A no-op for the other sources."""
        if self._source != XdotSource.SENSOR:
            return
        if self._observed:  # the actuator model over the last physics step, under the command held then
            actuator_step_into(self.u_act, self.u_cmd, self.physics_dt, self.params.packed, self.u_act)
        raw = self._raw
        if (imu is not None and imu[IMU_ANGULAR_VELOCITY_COVARIANCE.start] >= 0.0
                and imu[IMU_LINEAR_ACCELERATION_COVARIANCE.start] >= 0.0):  # gyro and accelerometer provided (REP-145)
            raw[0:3] = imu[IMU_LINEAR_ACCELERATION]
            if self._previous_gyro_step >= 0:  # ω̇ over the time since the last gyro sample (IMU rate ≤ step rate)
                raw[3:6] = (imu[IMU_ANGULAR_VELOCITY] - self._previous_gyro) / (
                    (self._observed - self._previous_gyro_step) * self.physics_dt)
            self._previous_gyro[:] = imu[IMU_ANGULAR_VELOCITY]
            self._previous_gyro_step = self._observed
        raw[6:10] = self.u_act  # missing samples hold the last raw values (zero-order hold)
        if not self._observed:  # start the filter at rest on the first sample (no start-up transient)
            self._memory[0] = raw * (1.0 - self._b[0])
            self._memory[1] = raw * (self._b[2] - self._a[2])
        butterworth_step_into(self._b, self._a, self._memory, raw, self._filtered)
        self._observed += 1

    def step(self, odometry: np.ndarray, setpoint: np.ndarray, truth: np.ndarray | None = None) -> np.ndarray:
        """cmd_k from the estimate (an odometry vector: x̂ and the twist covariance Σ) and the setpoint vector.

        ``truth`` (odometry vector of the true state) is flown on instead of x̂ when
        ``config.state_source = truth``; Σ always comes from ``odometry``. Returns ``u_cmd`` (the
        controller's array: copy it to keep it). In EA mode an invalid Σ raises ValueError naming the
        entry (nothing changes then); in baseline mode det Σ̄ is NaN.
        """
        state = odometry
        if self.config.state_source == StateSource.TRUTH:
            if truth is None:
                raise ValueError("controller.state_source = truth needs the ground truth at every control step")
            state = truth
        given = False
        u_base = self.u_act
        if self._source == XdotSource.OBSERVER:
            if self._has_previous:  # backward difference of the body velocity and rates over one control period
                self.xdot[0:3] = (state[ODOM_LINEAR] - self._previous_state[ODOM_LINEAR]) / self.dt
                self.xdot[3:6] = (state[ODOM_ANGULAR] - self._previous_state[ODOM_ANGULAR]) / self.dt
                given = True
            self._previous_state[:] = state
            self._has_previous = True
        elif self._source == XdotSource.SENSOR:
            if not self._observed:
                raise ValueError("controller.xdot_source = sensor: observe() the step's IMU sample before step()")
            x_state = self._sensor_state
            state_from_odometry_into(state, x_state)
            sensor_acceleration_into(x_state, self._filtered[0:3], self._filtered[3:6], self.params.packed,
                                     self.xdot)
            given = True
            if self._filter_actuator:
                self._u_base[:] = self._filtered[6:10]
            else:
                self._u_base[:] = self.u_act
            u_base = self._u_base
        p = self.params
        ea = self.mode == Mode.EA
        gains, lqr = self._gains, self._lqr_gain
        scale = 1.0
        if ea and self._parametric:  # K(η): the translational gains backed off (ea_controller.awareness.gain_scale)
            scale = gain_scale(odometry[ODOM_TWIST_COVARIANCE], self.config.parametric)
            gains, lqr = self._scaled_gains, self._scaled_lqr_gain
            gains[0:6] = self._gains[0:6] * scale  # K_p, K_v
            lqr[:, 0:6] = self._lqr_gain[:, 0:6] * scale  # the LQR's position and velocity columns
        code, row, column = controller_step_kernel(
            state, odometry, setpoint, ea and not self._parametric, self._law, gains, lqr, p.packed,
            p.allocation, p.allocation_inverse, self._pinv, self.physics_dt, given, self.xdot, u_base,
            0 if self._source == XdotSource.SENSOR else self.config.period_steps, self.u_act, self.u_cmd, self.nu,
            self.diagnostics)
        if code != OK:
            raise covariance_error(code, row, column, odometry[ODOM_TWIST_COVARIANCE].reshape(6, 6))
        self.diagnostics[D_GAIN_SCALE] = scale
        if ea:
            self.diagnostics[D_EA] = 1.0
        return self.u_cmd

    def step_from_state(self, x_hat: np.ndarray, sigma_twist: np.ndarray | None, reference: ReferenceState
                        ) -> np.ndarray:
        """:meth:`step` from a 13-state, a 6x6 Σ (None: identity) and a ReferenceState (tests, analysis)."""
        state_to_odometry_into(np.asarray(x_hat, dtype=float), self._odometry)
        self._odometry[ODOM_TWIST_COVARIANCE] = (np.eye(6) if sigma_twist is None
                                                 else np.asarray(sigma_twist, dtype=float)).reshape(36)
        return self.step(self._odometry, reference.setpoint())

    @property
    def det_correlation(self) -> float:
        """det Σ̄ of the last step (NaN without a valid Σ)."""
        return float(self.diagnostics[D_DET_CORRELATION])

    @property
    def awareness_norm(self) -> float:
        """‖Δ(η)‖ applied at the last step (0 in baseline mode)."""
        return float(self.diagnostics[D_DELTA_NORM])

    @property
    def saturated(self) -> bool:
        """Some rotor of the last unsaturated command left [0, T_max]."""
        return bool(self.diagnostics[D_SATURATED])

    @property
    def ea_active(self) -> bool:
        """The last step ran in EA mode."""
        return bool(self.diagnostics[D_EA])


def butterworth_coefficients(cutoff_hz: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the 2nd-order Butterworth low-pass at ``cutoff_hz`` sampled every ``dt`` (bilinear transform)."""
    from scipy.signal import butter  # scipy.signal only for xdot_source = sensor: not on every node's import

    nyquist = 0.5 / dt
    if not 0.0 < cutoff_hz < nyquist:
        raise ConfigError(f"parameter 'controller.sensor_filter_cutoff_hz' = {cutoff_hz!r}: allowed (0, "
                          f"{nyquist:g}) Hz (below the Nyquist frequency of the {1 / dt:g} Hz samples)")
    b, a = butter(2, cutoff_hz, btype="low", fs=1.0 / dt)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def butterworth_group_delay_s(cutoff_hz: float) -> float:
    """Low-frequency group delay of the 2nd-order Butterworth low-pass, √2 / (2π f_c) [s]."""
    return math.sqrt(2.0) / (2.0 * math.pi * cutoff_hz)


def hover_wrench(params: VehicleParams) -> np.ndarray:
    """(m g, 0, 0, 0): a natural initial actuator state."""
    return np.array([params.hover_thrust, 0.0, 0.0, 0.0])
