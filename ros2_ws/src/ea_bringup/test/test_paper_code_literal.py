"""Our stack in its ``paper_code_literal`` preset flies the public code's numerics: checked against the port.

The oracle is ``paper_code_port.py`` (this folder): an independent numpy port of the paper's public MATLAB code
with its own Euler-angle 12-state loop, written from the .m files, importing nothing from ``ea_*``. Both fly
one T = 20 s cycle of the code's lemniscate, seed 0, baseline and EA, with the *same noise sequence*:

* ours: ``run_closed_loop(flight_config("paper_code_literal", ...))``, T + dt long so that its rows are the
  port's samples t_k = k dt, k = 0 … 20000;
* the port: our draws regenerated here from the stack's named streams (``ea_model.randomness.stream``:
  "plant.process" 12 normals per step, "sensor.gyro|attitude|position|velocity" 3 per sample, every sensor
  sampling every step from step 0) and converted to the code's coordinates (ξ, v^B, Θ ZYX Euler, ω^B), using
  our flight's true attitudes where the conversion needs them: the process disturbance δθ (body rotation
  vector, x ← x ⊕ w after each RK4 step) becomes δΘ = Θ(R_k) − Θ(R_k Exp(−δθ)) with R_k our true attitude
  after it; the attitude-sensor noise (q ⊗ Exp(σ z)) becomes Θ(R_k Exp(σ z)) − Θ(R_k); position, body
  velocity and rate noise are additive in both. Euler angles and rotations here come from scipy.

The preset now does the three things the code does differently from the stack's other presets (issue #24;
``test_paper_code_as_published.py`` flies it against the port *as published*, noise-free):

1. the reference: ``reference.construction: paper_code`` builds f_Trajectory.m's (its roll/pitch split, not
   ZYX-exact: up to 0.0082° at T = 20 s, and numerical rates); the port is still handed our setpoints as arrays
   (``run_port_batch(reference=...)``), which now equal its own to 1e-11 rad/s, so that this test isolates the
   filter. (With the exact flatness reference the true positions differed by 16.7 mm RMS: the code's lateral
   channel is open loop, so a reference attitude offset is double-integrated.)
2. the first sample: ``estimator.first_update_step: 1``: like the code, our EKF fuses from sample 1 (the samples
   of step 0 are dropped; 0.284 mm RMS when it fused them);
3. the yaw innovation: ``estimator.attitude_residual: paper_code_unwrapped_yaw`` adds the 2π the code's unwrapped
   Euler yaw residual (S_Solve.m 34, quirk 2) carries when the previous measurement and estimate straddle ±π.
   Seeds 0, 1, 3 and 4 have no such step; seed 2 has four (7507–7510) in the port and, with the option, at the
   same steps in ours, with the same yaw kick (1.1320 vs 1.1318 rad). What a 2π residual does to the other
   states, though, follows the filter's cross-covariances (K's ψ column), which the two parametrizations below
   build differently (P_{v_x ψ} 10x apart), so seed 2 still differs by 11.6 mm RMS (11.3 mm with the wrap-free
   residual): the option reproduces the events, not the code's response to them. The port's options
   (``PortSettings.update_at_start``, ``.yaw_innovation``) are no longer used here.

What remains different, and bounds the agreement: the filter's parametrization. Ours is a quaternion
error-state EKF (attitude error a body rotation vector δθ, sequential Joseph updates, reset Jacobian), the
code's a linear 12-state Euler-angle KF. With the continuous-Jacobian propagation P = F P Fᵀ + W of both, the
Jacobians (F vs the code's A; F maps to T F T⁻¹ in Euler coordinates, T = blockdiag(I, I, W_η(φ, θ), I),
W_η the body-rate-to-Euler-rate matrix, so A differs by the Ṫ-like terms) and the noise covariances (W, V
isotropic in δθ vs in Θ) differ, so the gains differ by ~0.6 %: the port's attitude estimate differs from
ours by ≈ 1e-6 rad RMS (the estimation error is 1.6e-4 rad); the attitude loop low-passes that to ≈ 5e-8 rad
of true attitude, and the open-loop lateral channel double-integrates it. Measured over seeds 0, 1, 3, 4
(T = 20 s, one cycle, both filters' first update at sample 1, where P = A P0 Aᵀ + W after one step already
differs between the parametrizations): 0.031–0.052 mm RMS, 0.066–0.097 mm max, the same in both modes (seed 0:
0.0313 / 0.0681 mm; when both fused from t = 0: 0.016–0.041 mm RMS). A diagnostic variant of the port (not kept)
that propagates with T F T⁻¹ and maps W, V into Euler coordinates agreed to 0.0003 mm (measured with both
fusing from t = 0; Jacobian alone 0.011 mm, covariances alone 0.037 mm): nothing else is left. Hence the
bounds asserted here, tighter than the issue's 1 mm: RMS ≤ 0.1 mm and max ≤ 0.25 mm (3.2× and 3.7× seed 0,
1.9× and 2.6× the worst of these seeds). Without noise there is no estimation error and the baseline
trajectories agree to rounding (2e-14 m RMS over 5 s): that test catches what the noisy one cannot resolve
(the exact lag factor 1 − e^−0.2 instead of 0.2: 5e-5 m; the table inertia 0.0159 … instead of 0.01587 …:
4e-9 m). The noise conversion matters: using the rotation-vector draws as Euler increments unconverted gives
29.8 mm RMS.

Not reproducible (documented in the port, ``paper_code_port.py``): MATLAB's randn stream and MKL
rounding; the missing KF_update.m and h_x.m (assumed the standard linear update with C = I).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import paper_code_port as pc  # the port beside this file (pytest puts the test directory on sys.path)
import pytest
from ea_bringup.closed_loop import run_closed_loop
from ea_controller.config import Mode
from ea_controller.virtual_input import lqr_gain
from ea_estimator.config import AttitudeResidual, CovariancePropagation
from ea_flight.flight_config import FlightConfig, flight_config
from ea_flight.record import FlightRecord
from ea_model.params import ActuatorLag, DampingLaw, Saturation
from ea_model.plant_config import InitialCommand
from ea_model.randomness import stream
from ea_model.reference_state import (
    SETPOINT_BODY_RATES,
    SETPOINT_ORIENTATION_XYZW,
    SETPOINT_POSITION,
    SETPOINT_VELOCITY,
)
from ea_model.state import ODOM_ORIENTATION_XYZW, ODOM_POSITION
from ea_reference.config import ReferenceConstruction, ReferenceKind, YawMode
from scipy.spatial.transform import Rotation

PRESET = "paper_code_literal"
PERIOD_S = 20.0
SEED = 0
MODES = (Mode.BASELINE, Mode.EA)
POSITION_RMS_BOUND_M = 1.0e-4  # issue: 1 mm; measured 0.031–0.052 mm over seeds 0, 1, 3, 4 (module docstring)
POSITION_MAX_BOUND_M = 2.5e-4  # measured 0.066–0.097 mm
ZERO_NOISE_DURATION_S = 5.0
ZERO_NOISE_BOUND_M = 1.0e-10  # measured 4.6e-14 m max; the smallest numerics change tried moves it 4e-9 m
PORT_OPTIONS: dict[str, Any] = {}  # the code's first update (sample 1) and yaw residual: the preset does both
SENSOR_STREAMS = ("gyro", "attitude", "position", "velocity")
ZERO_NOISE_OVERRIDES: dict[str, Any] = {  # schema: sensor stds must be > 0, so 1e-30 (our EKF floors R at 1e-24)
    "sim.process_noise_std": [0.0, 0.0, 0.0, 0.0], "sensors.position.noise_std": 1e-30,
    "sensors.velocity.noise_std": 1e-30, "sensors.attitude.noise_std": 1e-30, "sensors.imu.gyro_noise_density": 1e-30,
}


# ---------------------------------------------------------------------------------------------------------
# coordinates (scipy rotations, independent of ea_model.rotations)


def _rotations_wxyz(quaternions: np.ndarray) -> Rotation:
    """scipy rotations of (N, 4) quaternions (w, x, y, z), body to world."""
    q = np.asarray(quaternions, dtype=float)
    return Rotation.from_quat(np.concatenate([q[:, 1:4], q[:, 0:1]], axis=1))


def _euler_zyx(rotations: Rotation) -> np.ndarray:
    """(N, 3) (φ, θ, ψ) with R = Rz(ψ) Ry(θ) Rx(φ) (the code's convention)."""
    return rotations.as_euler("ZYX")[:, ::-1]


def _wrapped(angles: np.ndarray) -> np.ndarray:
    """Angles (differences) mapped to (-π, π]."""
    return np.arctan2(np.sin(angles), np.cos(angles))


def code_states(record: FlightRecord) -> np.ndarray:
    """(N, 12) true states of our flight in the code's coordinates (ξ, v^B, Θ, ω^B)."""
    x = record.x_true
    return np.concatenate([x[:, 0:6], _euler_zyx(_rotations_wxyz(x[:, 6:10])), x[:, 10:13]], axis=1)


def code_estimates(record: FlightRecord) -> np.ndarray:
    """(N, 6) position and Euler angles of our estimate (/odom) per row."""
    odometry = record.odometry
    return np.concatenate([odometry[:, ODOM_POSITION],
                           _euler_zyx(Rotation.from_quat(odometry[:, ODOM_ORIENTATION_XYZW]))], axis=1)


def code_reference(setpoints: np.ndarray) -> np.ndarray:
    """(N, 12) x_ref of our setpoint vectors in the code's coordinates: v^B = R_refᵀ ξ̇_ref, ZYX angles."""
    rotation = Rotation.from_quat(setpoints[:, SETPOINT_ORIENTATION_XYZW])
    return np.concatenate([setpoints[:, SETPOINT_POSITION], rotation.inv().apply(setpoints[:, SETPOINT_VELOCITY]),
                           _euler_zyx(rotation), setpoints[:, SETPOINT_BODY_RATES]], axis=1)


def port_noise(config: FlightConfig, record: FlightRecord) -> Any:
    """Our flight's draws as the port's PortNoise (row k: the step that produces sample k; see the docstring).

    Process: the draw of step j → j + 1 is row j + 1; its attitude part δθ becomes Θ(R) − Θ(R Exp(−δθ)), R our
    true attitude after it. Measurement: every sensor samples every step from step 0, so sample k uses draw k of
    each sensor stream; the attitude noise σ z becomes Θ(R_k Exp(σ z)) − Θ(R_k). Row 0 is the t = 0 sample.
    """
    rows = len(record)
    seed = config.settings.seed
    process_std = np.repeat(np.asarray(config.plant.process_noise_std, dtype=float), 3)
    disturbance = stream(seed, "plant.process").standard_normal((rows, 12)) * process_std
    attitude = _rotations_wxyz(record.x_true[:, 6:10])
    process = np.zeros((rows, 12))
    process[1:, 0:6] = disturbance[:-1, 0:6]
    process[1:, 9:12] = disturbance[:-1, 9:12]
    after = attitude[1:]
    before = after * Rotation.from_rotvec(-disturbance[:-1, 6:9])
    process[1:, 6:9] = _wrapped(_euler_zyx(after) - _euler_zyx(before))
    draws = {name: stream(seed, "sensor." + name).standard_normal((rows, 3)) for name in SENSOR_STREAMS}
    sensors = config.sensors
    measurement = np.zeros((rows, 12))
    measurement[:, 0:3] = sensors.position.noise_std * draws["position"]
    measurement[:, 3:6] = sensors.velocity.noise_std * draws["velocity"]
    sensed = attitude * Rotation.from_rotvec(sensors.attitude.noise_std * draws["attitude"])
    measurement[:, 6:9] = _wrapped(_euler_zyx(sensed) - _euler_zyx(attitude))
    measurement[:, 9:12] = sensors.imu.gyro_std * draws["gyro"]
    return pc.PortNoise(process, measurement, np.zeros(12))


# ---------------------------------------------------------------------------------------------------------
# flights


def literal_config(mode: Mode, overrides: dict[str, Any] | None = None) -> FlightConfig:
    """The preset at T = 20 s, seed 0, in ``mode``."""
    return flight_config(PRESET, {"seed": SEED, "controller.mode": str(mode), "reference.period_s": PERIOD_S,
                                  **(overrides or {})})


def fly_ours(config: FlightConfig, duration_s: float) -> FlightRecord:
    """Our flight with one row per port sample t_k = k dt, k = 0 … duration/dt (hence duration + dt)."""
    return run_closed_loop(config, duration_s + config.settings.dt)


@dataclass(frozen=True)
class Pair:
    """One mode flown by both: our record, its states in the code's coordinates, the port's result."""

    mode: Mode
    config: FlightConfig
    record: FlightRecord
    ours: np.ndarray  # (N, 12)
    port: Any  # paper_code_port.PortResult

    @property
    def position_difference(self) -> np.ndarray:
        """(N,) |ξ_port − ξ_ours| per sample [m]."""
        return np.linalg.norm(self.port.x_true[:, 0:3] - self.ours[:, 0:3], axis=1)


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


@pytest.fixture(scope="module")
def pairs() -> dict[Mode, Pair]:
    """Both modes, one T = 20 s cycle, seed 0, the same noise in ours and in the port (one port batch)."""
    flown: dict[Mode, tuple[FlightConfig, FlightRecord]] = {}
    for mode in MODES:
        config = literal_config(mode)
        flown[mode] = (config, fly_ours(config, PERIOD_S))
    reference = code_reference(flown[Mode.BASELINE][1].setpoint)
    np.testing.assert_array_equal(flown[Mode.EA][1].setpoint, flown[Mode.BASELINE][1].setpoint)
    settings = [pc.PortSettings(period_s=PERIOD_S, cycles=1.0, ea=mode == Mode.EA, **PORT_OPTIONS) for mode in MODES]
    results = pc.run_port_batch(settings, [port_noise(*flown[mode]) for mode in MODES], reference=reference)
    return {mode: Pair(mode, flown[mode][0], flown[mode][1], code_states(flown[mode][1]), result)
            for mode, result in zip(MODES, results, strict=True)}


# ---------------------------------------------------------------------------------------------------------
# tests


def test_preset_has_the_code_constants() -> None:
    """The preset's setting is the port's (= the public code's): every constant both sides read, named if not."""
    config = literal_config(Mode.BASELINE)
    code = pc.PortSettings(period_s=PERIOD_S)
    vehicle, plant, sensors, estimator = config.vehicle, config.plant, config.sensors, config.estimator
    assert config.settings.dt == code.dt
    assert vehicle.mass == code.mass and vehicle.gravity == code.gravity
    np.testing.assert_array_equal(vehicle.inertia, code.inertia)
    np.testing.assert_allclose(vehicle.translational_drag, code.translational_drag, rtol=1e-14)
    np.testing.assert_allclose(vehicle.rotational_damping, code.rotational_drag, rtol=1e-14)
    assert vehicle.rotational_damping_law == DampingLaw.SPEED_SCALED
    assert vehicle.saturation == Saturation.WRENCH_BOX
    lower, upper = pc.wrench_limits(code)
    np.testing.assert_allclose(vehicle.box_thrust_range, [lower[0], upper[0]], rtol=1e-12)
    np.testing.assert_allclose(vehicle.box_torque_limit, upper[1:], rtol=1e-12)
    assert vehicle.actuator_lag == ActuatorLag.EULER
    assert config.settings.dt / vehicle.actuator_time_constant == pytest.approx(code.lag_factor, rel=1e-14)
    assert vehicle.induced_drag_coefficient == 0.0
    w_var, v_var = pc.noise_variances(code)
    np.testing.assert_allclose(np.repeat(np.square(plant.process_noise_std), 3), w_var, rtol=1e-12)
    np.testing.assert_allclose(np.repeat(np.square(estimator.process_noise_std), 3), w_var, rtol=1e-12)
    measured = [sensors.position.noise_std, sensors.velocity.noise_std, sensors.attitude.noise_std,
                sensors.imu.gyro_std]
    np.testing.assert_allclose(np.repeat(np.square(measured), 3), v_var, rtol=1e-12)
    np.testing.assert_allclose(np.square(estimator.initial_std), code.initial_covariance_scale, rtol=1e-12)
    assert estimator.covariance_propagation == CovariancePropagation.CONTINUOUS_JACOBIAN
    assert not estimator.gating_enabled
    assert estimator.first_update_step == 1  # S_Solve.m: the first update is at sample 1
    assert estimator.attitude_residual == AttitudeResidual.PAPER_CODE_UNWRAPPED_YAW
    assert plant.initial_command == InitialCommand.ZERO and list(config.initial.command) == [0.0] * 4
    assert not any(plant.initial_error_std) and plant.faults == ""
    for rate in (sensors.imu.rate_hz, sensors.attitude.rate_hz, sensors.position.rate_hz, sensors.velocity.rate_hz):
        assert rate * config.settings.dt == 1.0  # the code measures the full state every step
    assert sensors.imu.gyro_enabled and not sensors.imu.accel_enabled
    assert sensors.imu.gyro_bias_walk == 0.0
    reference = config.reference
    assert reference.kind == ReferenceKind.LEMNISCATE and reference.yaw_mode == YawMode.TANGENT
    assert reference.construction == ReferenceConstruction.PAPER_CODE and reference.gradient_step_s == code.dt
    np.testing.assert_array_equal(reference.amplitude, code.amplitude)
    np.testing.assert_allclose(lqr_gain(config.controller.lqr), pc.lqr_gain(code)[0], rtol=1e-9, atol=1e-9)


def test_every_sample_is_fused(pairs: dict[Mode, Pair]) -> None:
    """Precondition of the shared noise: each of our sensors sampled every step from step 0, and the EKF fused
    every sample from step 1 on (the code's first update is at sample 1; step 0's samples are dropped)."""
    for pair in pairs.values():
        rows = len(pair.record)
        for sensor in SENSOR_STREAMS:
            counts = pair.record.counters[sensor]
            assert (counts["accepted"], counts["rejected"], counts["stale"]) == (rows - 1, 0, 0), (pair.mode, sensor)
        assert pair.record.stopped_reason == ""


@pytest.mark.parametrize("mode", MODES)
def test_true_positions_agree_over_one_cycle(pairs: dict[Mode, Pair], mode: Mode) -> None:
    """Same noise, one T = 20 s cycle: true positions of ours and the port within 0.1 mm RMS, 0.25 mm max."""
    pair = pairs[mode]
    distance = pair.position_difference
    rms, largest = _rms(distance), float(distance.max())
    tracking = _rms(np.linalg.norm(pair.ours[:, 0:3] - pair.port.x_ref[:, 0:3], axis=1))
    print(f"\n{mode}: true-position difference ours vs port over {len(distance)} samples: RMS {1e3 * rms:.4f} mm, "
          f"max {1e3 * largest:.4f} mm (at t = {pair.port.time[int(distance.argmax())]:.3f} s); "
          f"true tracking RMSE {tracking:.4f} m")
    assert tracking > 0.1  # the comparison is of a real (noise-driven, open-loop lateral) drift, not of a hover
    assert rms <= POSITION_RMS_BOUND_M
    assert largest <= POSITION_MAX_BOUND_M


def test_estimates_commands_and_saturation_agree(pairs: dict[Mode, Pair]) -> None:
    """The filters perform alike, the commands coincide (row k of ours is the port's step k + 1) and the
    wrench box clips the same steps at the code's limits."""
    for pair in pairs.values():
        port, record = pair.port, pair.record
        ours_error = np.linalg.norm(pair.ours[:, 0:3] - code_estimates(record)[:, 0:3], axis=1)
        port_error = np.linalg.norm(port.x_true[:, 0:3] - port.x_hat[:, 0:3], axis=1)
        assert _rms(port_error) == pytest.approx(_rms(ours_error), rel=0.01)
        ours_cmd, port_cmd = record.u_cmd[:-1], port.u_cmd[1:]
        for channel in range(4):
            scale = _rms(ours_cmd[:, channel])
            assert _rms(port_cmd[:, channel] - ours_cmd[:, channel]) <= 0.01 * scale, (pair.mode, channel)
        ours_saturated, port_saturated = record.saturated[:-1], port.saturated[1:]
        assert np.mean(ours_saturated) > 0.05  # the box is exercised (yaw torque, noise-driven)
        assert abs(np.mean(ours_saturated) - np.mean(port_saturated)) <= 1e-3
        _, upper = pc.wrench_limits(port.settings)
        assert float(np.abs(ours_cmd[:, 3]).max()) == pytest.approx(upper[3], rel=1e-12)
        assert np.all(np.abs(ours_cmd[:, 1:]) <= upper[1:] * (1.0 + 1e-12))


def test_without_noise_the_baseline_trajectories_agree_to_rounding() -> None:
    """No noise: no estimation error, so every remaining numerics difference (plant, lag, damping, NDI, LQR,
    RK4 in Euler angles vs quaternions) would show; the two agree to 1e-10 m over 5 s."""
    config = literal_config(Mode.BASELINE, ZERO_NOISE_OVERRIDES)
    record = fly_ours(config, ZERO_NOISE_DURATION_S)
    settings = pc.PortSettings(period_s=PERIOD_S, cycles=ZERO_NOISE_DURATION_S / PERIOD_S, **PORT_OPTIONS)
    result = pc.run_port(settings, pc.zero_noise(settings), reference=code_reference(record.setpoint))
    difference = np.linalg.norm(result.x_true[:, 0:3] - code_states(record)[:, 0:3], axis=1)
    travelled = float(np.linalg.norm(record.x_true[-1, 0:3] - record.x_true[0, 0:3]))
    print(f"\nzero noise, {ZERO_NOISE_DURATION_S} s: max true-position difference {difference.max():.3e} m "
          f"(travelled {travelled:.2f} m)")
    assert travelled > 1.0 and math.isfinite(float(difference.max()))
    assert float(difference.max()) <= ZERO_NOISE_BOUND_M


# ---------------------------------------------------------------------------------------------------------
# the port options this comparison uses (paper_code_port.py), against independent maths


def test_port_reference_given_as_arrays_round_trips() -> None:
    """run_port(reference=f_Trajectory.m's own arrays) is bit for bit the default run; bad shapes are named."""
    settings = pc.PortSettings(period_s=10.0, cycles=0.03, ea=True)
    noise = pc.draw_noise(settings, 4)
    default = pc.run_port(settings, noise)
    given = pc.run_port(settings, noise, reference=pc.reference_trajectory(settings))
    for name in ("x_true", "x_hat", "u_cmd", "covariance_diagonal"):
        assert np.array_equal(getattr(default, name), getattr(given, name)), name
    with pytest.raises(ValueError, match=r"reference has shape \(5, 12\)"):
        pc.run_port(settings, noise, reference=np.zeros((5, 12)))


def test_port_update_at_start_is_one_kalman_update_with_p0() -> None:
    """update_at_start: x̂(0) = x_ref(0) + P0 (P0 + V)⁻¹ m(0), P(0) = (I − K) P0 (diagonal here), element-wise."""
    settings = pc.PortSettings(period_s=10.0, cycles=0.002, update_at_start=True)
    noise = pc.draw_noise(settings, 8)
    measurement = noise.measurement.copy()
    measurement[0] = np.linspace(-1e-3, 1e-3, 12)
    result = pc.run_port(settings, pc.PortNoise(noise.process, measurement, np.zeros(12)))
    _, v_var = pc.noise_variances(settings)
    p0 = settings.initial_covariance_scale
    gain = p0 / (p0 + v_var)
    np.testing.assert_allclose(result.x_hat[0] - result.x_ref[0], gain * measurement[0], rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(result.covariance_diagonal[0], (1.0 - gain) * p0, rtol=1e-12)
    without = pc.run_port(pc.PortSettings(period_s=10.0, cycles=0.002), noise)
    assert np.array_equal(without.x_hat[0], without.x_ref[0])  # the code: no update at sample 0


def test_port_wrapped_yaw_innovation_only_differs_across_the_cut() -> None:
    """yaw_innovation='wrapped' equals the code's residual away from ±π and removes the ≈ 2π residual there."""
    settings = pc.PortSettings(period_s=10.0, cycles=0.02)
    noise = pc.draw_noise(settings, 2)
    code = pc.run_port(settings, noise)
    wrapped = pc.run_port(pc.PortSettings(period_s=10.0, cycles=0.02, yaw_innovation="wrapped"), noise)
    assert np.array_equal(code.x_hat, wrapped.x_hat)  # ψ ≈ 38.7° here: no residual near ±π
    hover = pc.PortSettings(period_s=10.0, cycles=0.02, initial_command="hover")
    reference = np.zeros((hover.sample_count, 12))
    reference[:, 8] = math.pi - 1e-5  # hover, heading just below +π; at step 30 (gains settled) a kick crosses it
    process = np.zeros_like(noise.process)
    process[30, 8] = 2e-5
    crossing = pc.PortNoise(process, np.zeros_like(noise.measurement), np.zeros(12))
    code_run = pc.run_port(hover, crossing, reference=reference)
    wrapped_run = pc.run_port(replace(hover, yaw_innovation="wrapped"), crossing, reference=reference)
    # truth and estimate are wrapped after the update, so the next step's residual is ≈ −2π in the code
    assert np.abs(code_run.yaw_innovation[1:]).max() > 6.0
    assert np.abs(_wrapped(code_run.x_hat[:, 8] - code_run.x_true[:, 8])).max() > 0.5  # the code's glitch
    assert np.abs(_wrapped(wrapped_run.x_hat[:, 8] - wrapped_run.x_true[:, 8])).max() < 1e-4
