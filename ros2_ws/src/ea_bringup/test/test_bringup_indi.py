"""Physics of the controller's INDI options: the three ẋ̂ sources, model mismatch and disturbance rejection.

What each test checks against (never the code's own output):
  * the observer ẋ̂ is a backward difference: it differs from the exact ẋ at first order, by −(dt/2) ẍ;
  * the sensor ẋ̂ is the IMU through a 2nd-order Butterworth low-pass: at low frequency a pure delay;
  * the simulated IMU measures the wrench applied to the plant (mean and regression within 3 σ of the noise);
  * with a measured ẋ̂ a constant unmodelled force leaves no steady error (cascaded INDI); the model-based law
    leaves F / (m K_p);
  * without the actuator state through the same filter the sensor law has an unstable rate loop (a linear
    model of it written here predicts the frequency of the limit cycle flown);
  * the model-based law is NDI: its command does not depend on u_{k−1} (an NDI solved here by least squares);
  * with a 20 % mass error the model-based law's steady vertical offset is Δm g / (m̂ K_p), the measured laws
    keep their matched tracking error.
Flights are the ROS-free loop (ea_bringup.closed_loop), noise-free and on the ground truth unless stated.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.signal
from ea_bringup import closed_loop
from ea_bringup.closed_loop import FlightComponents, run_closed_loop
from ea_controller.config import XdotSource
from ea_controller.indi import Controller, butterworth_group_delay_s, indi_command
from ea_flight.flight_config import FlightConfig, flight_config
from ea_flight.record import FlightRecord
from ea_model.config import ConfigError
from ea_model.dynamics import acceleration_rows, specific_force
from ea_model.mixer import rotor_thrusts_to_wrench, saturate_wrench
from ea_model.params import VehicleParams
from ea_model.rotations import quat_exp, quat_to_rotmat
from ea_model.sensor_schedule import sensor_schedule
from ea_model.state import ODOM_SIZE, make_state, state_to_odometry_into
from ea_reference.reference import SetpointTable, make_reference
from ea_sim.sensors import SensorSuite
from ea_sim.simulator import Simulator

NOISE_FREE = {
    "sim.process_noise_std": [0.0, 0.0, 0.0, 0.0],
    "sim.initial_error_std": [0.0, 0.0, 0.0, 0.0],
    "sensors.imu.gyro_noise_density": 0.0,
    "sensors.imu.accel_noise_density": 0.0,
    "controller.state_source": "truth",
}
"""A deterministic flight flown on the ground truth: what is left is the controller's own physics."""


def _rms(values: np.ndarray, axis: int | None = 0) -> np.ndarray:
    return np.sqrt(np.mean(np.square(values), axis=axis))


def _position_error(record: FlightRecord) -> np.ndarray:
    """True position minus reference position per control instant (N, 3) [m]."""
    return record.x_true[:, 0:3] - record.setpoint[:, 0:3]


def _truth_odometry(x: np.ndarray, out: np.ndarray) -> np.ndarray:
    state_to_odometry_into(x, out)
    return out


def _with_source(config: FlightConfig, source: str) -> FlightConfig:
    """``config`` with another controller.xdot_source (the rest of the flight unchanged)."""
    return dataclasses.replace(config, controller=dataclasses.replace(config.controller,
                                                                      xdot_source=XdotSource(source)))


def _fly_with_controller(config: FlightConfig, duration_s: float, monkeypatch: pytest.MonkeyPatch, *,
                         filter_actuator: bool) -> FlightRecord:
    """run_closed_loop with the flight's Controller built with the test-only ``filter_actuator`` switch."""
    build = closed_loop.build_components

    def build_with_options(flight: FlightConfig, steps: int) -> FlightComponents:
        parts = build(flight, steps)
        parts.controller = Controller(flight.settings.dt, flight.vehicle, flight.controller, flight.initial,
                                      filter_actuator=filter_actuator)
        return parts

    with monkeypatch.context() as patch:
        patch.setattr(closed_loop, "build_components", build_with_options)
        return run_closed_loop(config, duration_s)


# ------------------------------------------------------------------------------------------------
# 1. observer ẋ̂ → model ẋ̂ at first order in dt


def _model_and_observer_xdot(record: FlightRecord, config: FlightConfig) -> tuple[np.ndarray, np.ndarray]:
    """Replay a flight's control steps through a model-based and an observer-based controller.

    Returns (model ẋ̂ = f(x_k, u_{k−1}) with u_{k−1} the model controller's actuator state, observer ẋ̂) per
    row; the observer's first row is NaN. The model controller is the one that flew: its commands must
    reproduce the record's (checked), so its u_{k−1} is the flight's.
    """
    dt = config.settings.dt
    model = Controller(dt, config.vehicle, config.controller, config.initial)
    observer = Controller(dt, config.vehicle, _with_source(config, "observer").controller, config.initial)
    rows = len(record.time)
    model_xdot, observer_xdot = np.zeros((rows, 6)), np.full((rows, 6), np.nan)
    truth = np.zeros(ODOM_SIZE)
    for k in range(rows):
        _truth_odometry(record.x_true[k], truth)
        model_xdot[k] = acceleration_rows(record.x_true[k], model.u_act, config.vehicle)
        np.testing.assert_array_equal(model.step(record.odometry[k], record.setpoint[k], truth), record.u_cmd[k])
        observer.step(record.odometry[k], record.setpoint[k], truth)
        if k:
            observer_xdot[k] = observer.xdot
    return model_xdot, observer_xdot


def test_observer_xdot_converges_to_model_xdot_at_first_order_in_dt() -> None:
    """With an exact model (no noise, no disturbance) f(x_k, u_{k−1}) is the exact ẋ(t_k), and the observer's
    backward difference (x_k − x_{k−1})/dt = ẋ(t_k) − (dt/2) ẍ(t_k) + O(dt²): their difference halves when dt
    halves, and what remains after the leading term −(dt/2) ẍ is second order (quarters).

    The same 2 s of the T = 20 s lemniscate is flown at dt = 2, 1, 0.5 ms (IMU and attitude at 1/dt,
    fixes at 10 Hz) and each flight replayed through a model- and an observer-based controller.
    """
    differences, residuals = {}, {}
    for dt in (0.002, 0.001, 0.0005):
        rate = 1.0 / dt
        config = flight_config("paper_text", {
            **NOISE_FREE, "dt": dt, "reference.period_s": 20.0, "sensors.imu.rate_hz": rate,
            "sensors.attitude.rate_hz": rate, "sensors.position.rate_hz": 10.0, "sensors.velocity.rate_hz": rate})
        record = run_closed_loop(config, 2.0)
        assert record.stopped_reason == "" and len(record.time) == round(2.0 / dt)
        model_xdot, observer_xdot = _model_and_observer_xdot(record, config)
        later = record.time >= 0.2
        difference = (observer_xdot - model_xdot)[later]
        leading = -0.5 * dt * np.gradient(model_xdot, dt, axis=0)[later]  # −(dt/2) ẍ
        differences[dt], residuals[dt] = _rms(difference), _rms(difference - leading)
        print(f"dt {dt * 1e3:.1f} ms: RMS(observer − model) {np.array2string(differences[dt], precision=3)}, "
              f"after −(dt/2)ẍ {np.array2string(residuals[dt], precision=3)}, "
              f"signal RMS {np.array2string(_rms(model_xdot[later]), precision=3)}")
    for coarse, fine in ((0.002, 0.001), (0.001, 0.0005)):
        ratio = differences[coarse] / differences[fine]
        print(f"difference ratio dt {coarse * 1e3:g} ms / {fine * 1e3:g} ms per channel "
              f"(v̇x v̇y v̇z ω̇x ω̇y ω̇z): {np.array2string(ratio, precision=3)}; "
              f"after the leading term: {np.array2string(residuals[coarse] / residuals[fine], precision=3)}")
        np.testing.assert_array_less(np.abs(ratio - 2.0), 0.15)  # first order
        np.testing.assert_array_less(residuals[coarse], 0.15 * differences[coarse])  # leading term dominates
        assert np.all(residuals[coarse] / residuals[fine] > 3.5)  # the rest is second order


# ------------------------------------------------------------------------------------------------
# 2. sensor ẋ̂ = model ẋ̂ delayed by the Butterworth's group delay


def _sensor_replay(record: FlightRecord, config: FlightConfig) -> dict[str, np.ndarray]:
    """Replay a sensor-based flight: regenerate each step's IMU sample from the recorded truth, run the
    controller that flew (its commands must reproduce the record's) and collect, per step, the measured
    ẋ̂, the model's specific force f^B/m and ẋ = f(x_k, u_k) at the controller's actuator state."""
    dt = config.settings.dt
    rows = len(record.time)
    assert np.array_equal(record.step, np.arange(rows))  # one control step per physics step
    schedule = sensor_schedule(config.sensors, config.plant.faults, dt, rows + 1)
    imu = SensorSuite(config.sensors, schedule, config.vehicle, config.settings.seed)
    controller = Controller(dt, config.vehicle, config.controller, config.initial)
    out = {name: np.zeros((rows, width)) for name, width in (("sensor", 6), ("model", 6), ("specific_force", 3))}
    truth = np.zeros(ODOM_SIZE)
    for k in range(rows):
        frame = imu.sample(k, record.x_true[k], record.u_act[k])
        controller.observe(frame.imu)
        out["model"][k] = acceleration_rows(record.x_true[k], controller.u_act, config.vehicle)
        out["specific_force"][k] = specific_force(record.x_true[k], controller.u_act, config.vehicle)
        u_cmd = controller.step(record.odometry[k], record.setpoint[k], _truth_odometry(record.x_true[k], truth))
        np.testing.assert_array_equal(u_cmd, record.u_cmd[k])
        out["sensor"][k] = controller.xdot
    return out


def _delayed(signal: np.ndarray, time: np.ndarray, delay: float) -> np.ndarray:
    """signal(t − delay) by linear interpolation (the signal is smooth on the scale of dt)."""
    return np.interp(time - delay, time, signal)


def test_sensor_xdot_is_model_xdot_delayed_by_the_filter_group_delay() -> None:
    """The sensor ẋ̂ is (L[f^B/m] + R̂ᵀg − ω̂ × v̂, L[Δω/dt]) with L the 2nd-order Butterworth low-pass: compared
    channel by channel with the model's, delayed by the filter's group delay, to 1 % of the signal's RMS.

    Channels: only the low-passed signals are delayed. Gravity and ω × v are restored with the current
    state, so the full v̇ is not a delayed copy of the model's; the comparison is on the specific force
    (x, y: drag, used by the incremental thrust vector; z: thrust, the thrust increment) and on ω̇. RMS is
    about the mean (f_z's 9.8 m/s² would make 1 % trivial).

    Delay: H(s) = ω_c² / (s² + √2 ω_c s + ω_c²) has phase −atan(√2 x / (1 − x²)), x = ω/ω_c, so its group
    delay τ_g(ω) = (√2/ω_c)(1 + x²)/(1 + x⁴) and its gain (1 + x⁴)^−½: a pure delay √2/ω_c only for x² ≪ 1
    (τ_g rises 10 % by x ≈ 0.33, 10 Hz at f_c = 30 Hz; here ≥ 98 % of the signals' energy is below 2 Hz). The
    discrete filter (bilinear, pre-warped) has its DC delay from scipy.signal.group_delay, within (π f_c dt)²/3
    ≈ 0.3 % of √2/(2π f_c). The differentiated gyro (ω_k − ω_{k−1})/dt is ω̇ at t_k − dt/2: half a step more.
    The delay is also fitted on the data and must match.
    """
    config = flight_config("paper_text", {**NOISE_FREE, "controller.xdot_source": "sensor",
                                          "reference.period_s": 12.0, "reference.yaw_mode": "tangent"})
    dt, cutoff = config.settings.dt, config.controller.sensor_filter_cutoff_hz
    record = run_closed_loop(config, 4.0)
    assert record.stopped_reason == "" and not record.saturated.any()
    replay = _sensor_replay(record, config)
    b, a = scipy.signal.butter(2, cutoff, fs=1.0 / dt)
    _, samples = scipy.signal.group_delay((b, a), w=[0.1], fs=1.0 / dt)
    filter_delay = float(samples[0]) * dt
    assert filter_delay == pytest.approx(butterworth_group_delay_s(cutoff), rel=5e-3)
    restored = replay["model"][:, 0:3] - replay["specific_force"]  # R̂ᵀg − ω̂ × v̂, not filtered
    channels = {
        "f_x/m": (replay["sensor"][:, 0] - restored[:, 0], replay["specific_force"][:, 0], filter_delay),
        "f_y/m": (replay["sensor"][:, 1] - restored[:, 1], replay["specific_force"][:, 1], filter_delay),
        "f_z/m": (replay["sensor"][:, 2] - restored[:, 2], replay["specific_force"][:, 2], filter_delay),
        "ω̇_x": (replay["sensor"][:, 3], replay["model"][:, 3], filter_delay + 0.5 * dt),
        "ω̇_y": (replay["sensor"][:, 4], replay["model"][:, 4], filter_delay + 0.5 * dt),
        "ω̇_z": (replay["sensor"][:, 5], replay["model"][:, 5], filter_delay + 0.5 * dt),
    }
    time = record.time
    later = time >= 0.5
    candidates = np.arange(0.0, 0.015, 0.05e-3)
    for name, (measured, model, delay) in channels.items():
        scale = float(np.std(model[later]))
        error = float(_rms((measured - _delayed(model, time, delay))[later], None)) / scale
        undelayed = float(_rms((measured - model)[later], None)) / scale
        fits = [float(_rms((measured - _delayed(model, time, c))[later], None)) for c in candidates]
        fitted = float(candidates[int(np.argmin(fits))])
        print(f"{name}: RMS(sensor − model(t − {delay * 1e3:.2f} ms)) = {error:.2e} of the signal's RMS "
              f"(undelayed {undelayed:.2e}); fitted delay {fitted * 1e3:.2f} ms")
        assert error < 0.01
        assert error < 0.1 * undelayed  # the delay is what separates them
        assert abs(fitted - delay) <= 0.1e-3


# ------------------------------------------------------------------------------------------------
# 3. the sensor path: a known wrench recovered from the simulated IMU


def _wrench_test_config(noisy: bool, imu_rate_hz: float = 1000.0) -> FlightConfig:
    """Hover thrust held, no drag or damping, a constant disturbance: a body force and a torque about x."""
    overrides = {"sensors.imu.rate_hz": imu_rate_hz,
                 "reference.kind": "hover", "sim.initial_command": "hover", "vehicle.drag_area_xy": 0.0,
                 "vehicle.drag_area_z": 0.0, "sim.process_noise_std": [0.0] * 4, "sim.initial_error_std": [0.0] * 4,
                 "sim.disturbance.force_n": [0.3, -0.2, 0.4], "sim.disturbance.torque_nm": [0.01, 0.0, 0.0],
                 "controller.xdot_source": "sensor", "controller.state_source": "truth"}
    if not noisy:
        overrides.update({"sensors.imu.gyro_noise_density": 0.0, "sensors.imu.accel_noise_density": 0.0})
    return flight_config("paper_text", overrides)


def test_imu_recovers_a_known_body_acceleration_and_angular_acceleration() -> None:
    """Hover thrust T held, no drag or damping, disturbance force F and torque τ = (τ_x, 0, 0) on the plant:
    the accelerometer reads the constant specific force (F + T e_z)/m (gravity is not felt), the gyro the
    ramp ω = (τ_x/J_x) t (about a principal axis ω × Jω = 0). Over 1 s at 1 kHz the mean specific force and
    the regression slope of the gyro must be within 3 σ of their standard errors σ/√N and
    σ_g/√Σ(t − t̄)², and the residual scatter must be the configured sample σ (10 %)."""
    config = _wrench_test_config(noisy=True)
    dt, steps = config.settings.dt, 1000
    sim = Simulator(dt, steps, config.vehicle, config.plant, config.sensors, config.initial, config.settings.seed)
    thrust = np.array(config.initial.command, dtype=float)
    accel, gyro = np.zeros((steps, 3)), np.zeros((steps, 3))
    for k in range(steps):
        frame = sim.sense(k)
        assert frame.has_imu
        gyro[k], accel[k] = frame.imu[13:16], frame.imu[25:28]
        sim.advance(thrust)
    m, inertia = config.vehicle.mass, np.array(config.vehicle.inertia)
    force = np.array(config.plant.disturbance.force_n)
    torque = np.array(config.plant.disturbance.torque_nm)
    expected_specific_force = (force + np.array([0.0, 0.0, thrust[0]])) / m
    expected_angular_acceleration = torque / inertia
    accel_std, gyro_std = config.sensors.imu.accel_std, config.sensors.imu.gyro_std
    t = np.arange(steps) * dt
    design = np.column_stack([np.ones(steps), t])
    coefficients, *_ = np.linalg.lstsq(design, gyro, rcond=None)
    slope_error = gyro_std / math.sqrt(float(np.sum((t - t.mean()) ** 2)))
    z_accel = (accel.mean(axis=0) - expected_specific_force) / (accel_std / math.sqrt(steps))
    z_gyro = (coefficients[1] - expected_angular_acceleration) / slope_error
    print(f"specific force {np.array2string(accel.mean(axis=0), precision=4)} m/s² vs "
          f"{np.array2string(expected_specific_force, precision=4)} (z {np.array2string(z_accel, precision=2)}); "
          f"angular acceleration {np.array2string(coefficients[1], precision=4)} rad/s² vs "
          f"{np.array2string(expected_angular_acceleration, precision=4)} (z {np.array2string(z_gyro, precision=2)})")
    np.testing.assert_array_less(np.abs(z_accel), 3.0)
    np.testing.assert_array_less(np.abs(z_gyro), 3.0)
    np.testing.assert_allclose((accel - expected_specific_force).std(axis=0), accel_std, rtol=0.1)
    np.testing.assert_allclose((gyro - design @ coefficients).std(axis=0), gyro_std, rtol=0.1)


@pytest.mark.parametrize("imu_rate_hz", [1000.0, 500.0])
def test_sensor_xdot_restores_gravity_and_transport_exactly_without_noise(imu_rate_hz: float) -> None:
    """Same wrench, noise-free, the vehicle tumbling about x (0.3 rad in 1 s) and drifting: the controller's
    sensor ẋ̂ must equal the true (v̇^B, ω̇^B) = ((F + T e_z)/m + Rᵀ g^I − ω × v, τ/J) written here by hand. The
    filtered signals are a constant and a ramp's constant difference, which a unit-DC-gain filter passes
    exactly once the start transient of the differentiated gyro (from 0) has decayed (0.25 s). At an IMU rate
    below the step rate (a divisor of it, which the schema allows) the samples are held between IMU steps
    and the gyro difference spans the IMU period: the same exact result is expected."""
    config = _wrench_test_config(noisy=False, imu_rate_hz=imu_rate_hz)
    dt, steps = config.settings.dt, 1000
    sim = Simulator(dt, steps, config.vehicle, config.plant, config.sensors, config.initial, config.settings.seed)
    controller = Controller(dt, config.vehicle, config.controller, config.initial)
    setpoints = SetpointTable(make_reference(config.reference, config.vehicle), dt)
    thrust = np.array(config.initial.command, dtype=float)
    m, inertia, g = config.vehicle.mass, np.array(config.vehicle.inertia), config.vehicle.gravity
    force = np.array(config.plant.disturbance.force_n)
    torque = np.array(config.plant.disturbance.torque_nm)
    errors = []
    for k in range(steps):
        frame = sim.sense(k)
        controller.observe(frame.imu if frame.has_imu else None)
        controller.step(sim.truth, setpoints.at(k), sim.truth)
        x = sim.x
        rotation, v, w = quat_to_rotmat(x[6:10]), x[3:6], x[10:13]
        true_linear = ((force + np.array([0.0, 0.0, thrust[0]])) / m + rotation.T @ np.array([0.0, 0.0, -g])
                       - np.cross(w, v))
        true_angular = (torque - np.cross(w, inertia * w)) / inertia
        if k * dt >= 0.25:
            errors.append(np.abs(controller.xdot - np.concatenate([true_linear, true_angular])))
        sim.advance(thrust)
    worst = np.max(errors, axis=0)
    print(f"IMU at {imu_rate_hz:g} Hz: |sensor ẋ̂ − true ẋ| max after 0.25 s: {np.array2string(worst, precision=2)}"
          f" (true ω̇_x {torque[0] / inertia[0]:.4f} rad/s²); final roll "
          f"{2.0 * math.atan2(sim.x[7], sim.x[6]):.3f} rad, |v| {np.linalg.norm(sim.x[3:6]):.2f} m/s")
    assert np.all(worst < 1e-9)


# ------------------------------------------------------------------------------------------------
# 4. rejection of an unmodelled constant force


def test_measured_xdot_rejects_a_constant_unmodelled_force() -> None:
    """0.5 N along body x at hover (ground truth, no noise, 10 s): the model-based law f_des = m(a_des − g^I)
    does not know the force, so its proportional feedback carries it, e = F/(m K_p) = 0.172 m; with a measured
    ẋ̂ the thrust vector is incremental on the one flown, the force appears in a_meas and is cancelled."""
    errors = {}
    for source in ("model", "observer", "sensor"):
        config = flight_config("paper_text", {**NOISE_FREE, "reference.kind": "hover", "controller.xdot_source": source,
                                              "sim.disturbance.force_n": [0.5, 0.0, 0.0]})
        record = run_closed_loop(config, 10.0)
        assert record.stopped_reason == ""
        errors[source] = float(np.linalg.norm(_position_error(record)[-1]))
    expected = 0.5 / (config.vehicle.mass * config.controller.flatness.position_gain[0])
    print(f"steady position error after 10 s: model {errors['model']:.4f} m (F/(m K_p) = {expected:.4f} m), "
          f"observer {errors['observer']:.2e} m, sensor {errors['sensor']:.2e} m; "
          f"sensor/model = {errors['sensor'] / errors['model']:.2e}, observer/model = "
          f"{errors['observer'] / errors['model']:.2e}")
    assert errors["model"] == pytest.approx(expected, rel=0.03)
    assert errors["sensor"] < 0.25 * errors["model"]
    assert errors["observer"] < 0.25 * errors["model"]


# ------------------------------------------------------------------------------------------------
# 5. filter synchronisation


def _axis_loop_eigenvalues(cutoff_hz: float, dt: float, lag_s: float, rate_gain: float, position_gain: float,
                           synchronised: bool, gyro: bool) -> np.ndarray:
    """Eigenvalues of the one-step map of one axis of the sensor-based loop at hover, exact model (linear).

    In force units (the roll axis: J ω̇ = delivered torque a; the vertical axis: m v̇_z = thrust − m g), per
    physics step k:
      d_k  = what the IMU measures of a: the accelerometer the delivered thrust now, d_k = a_k; the differentiated
             gyro (J ω_k − J ω_{k−1})/dt the exact mean of the lagged torque over the last step,
             d_k = (1 − w) a_{k−1} + w a_k, w = (1 − τα/dt)/α, α = 1 − e^{−dt/τ}
      c_k  = base_k − L[d]_k − K_rate p_k − K_pos q_k, base = L[a] (synchronised) or a (not);
             p = J ω (m v_z), q = J θ (m z)
      a_{k+1} = a_k + α (c_k − a_k);  p_{k+1} = p_k + dt ((1 − w) a_k + w a_{k+1});  q by the trapezoidal rule.
    L is scipy's 2nd-order Butterworth in direct form II transposed. Unsynchronised, c = a − L[d] + ...: the
    actuator is closed on itself through the filter, an integrator in a loop with the filter's phase lag.
    """
    b, a = scipy.signal.butter(2, cutoff_hz, fs=1.0 / dt)
    alpha = 1.0 - math.exp(-dt / lag_s)
    w = (1.0 - lag_s * alpha / dt) / alpha  # weight of a_{k+1} in the mean of the lagged input over a step
    w_measured = w if gyro else 1.0

    def step(s: np.ndarray) -> np.ndarray:
        force, previous, momentum, position, ma0, ma1, md0, md1 = s
        d = (1.0 - w_measured) * previous + w_measured * force
        filtered_a = b[0] * force + ma0
        filtered_d = b[0] * d + md0
        base = filtered_a if synchronised else force
        command = base - filtered_d - rate_gain * momentum - position_gain * position
        new_force = force + alpha * (command - force)
        new_momentum = momentum + dt * ((1.0 - w) * force + w * new_force)
        return np.array([new_force, force, new_momentum, position + 0.5 * dt * (momentum + new_momentum),
                         b[1] * force - a[1] * filtered_a + ma1, b[2] * force - a[2] * filtered_a,
                         b[1] * d - a[1] * filtered_d + md1, b[2] * d - a[2] * filtered_d])

    return np.linalg.eigvals(np.column_stack([step(column) for column in np.eye(8)]))


def _dominant(eigenvalues: np.ndarray, dt: float, above_hz: float = 0.0) -> tuple[float, float, complex]:
    """(|z|, frequency [Hz], s = ln z / dt) of the eigenvalue of largest modulus among those above ``above_hz``."""
    frequencies = np.abs(np.angle(eigenvalues)) / (2.0 * math.pi * dt)
    candidates = eigenvalues[frequencies > above_hz]
    z = complex(candidates[np.argmax(np.abs(candidates))])
    s = complex(np.log(z) / dt)
    return abs(z), abs(s.imag) / (2.0 * math.pi), complex(s.real, abs(s.imag))


def _oscillation(signal: np.ndarray, dt: float) -> tuple[float, float]:
    """(RMS, peak frequency [Hz]) of the part of ``signal`` above ~5 Hz (a 0.1 s moving mean removed)."""
    smooth = np.convolve(signal, np.ones(101) / 101, mode="valid")
    fast = signal[50:-50] - smooth
    spectrum = np.abs(np.fft.rfft(fast * np.hanning(len(fast))))
    return float(_rms(fast, None)), float(np.fft.rfftfreq(len(fast), dt)[int(np.argmax(spectrum))])


def test_unfiltered_actuator_state_loses_the_margin_of_the_sensor_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the actuator state through the same filter as the IMU, the sensor law's increment cancels the
    filtered delivered wrench: each axis is its designed loop (with the 5 ms lag), poles of
    (τ s + 1) s² + K_rate s + K_pos. Without it, u = a − L[a] + ...: the rotors' loop closes on itself through the
    filter's lag. The linear axis model (:func:`_axis_loop_eigenvalues`) predicts, unsynchronised: the roll
    loop unstable at the default 30 Hz cut-off (the gyro difference adds half a step), the thrust loop stable
    there with a thin margin and unstable below 1/(2√2 π τ) = 22.5 Hz (τ s + L(s) = 0, Routh), e.g. at 20 Hz.

    In flight (T = 8 s lemniscate, zero yaw so nothing saturates when synchronised) the unsynchronised loop
    flies limit cycles, bounded by the rotor limits, at the predicted frequencies: the roll torque at 30 Hz,
    the thrust at 20 Hz, where the tracking error also grows severalfold.
    """
    base = flight_config("paper_text", {**NOISE_FREE, "controller.xdot_source": "sensor",
                                        "reference.period_s": 8.0, "reference.yaw_mode": "zero"})
    dt, lag = base.settings.dt, base.vehicle.actuator_time_constant
    gains = base.controller.flatness
    axes = {"roll": (gains.rate_gain[0], gains.attitude_gain[0], True),
            "thrust": (gains.velocity_gain[2], gains.position_gain[2], False)}
    predicted = {}
    for axis, (rate_gain, position_gain, gyro) in axes.items():
        designed = np.roots([lag, 1.0, rate_gain, position_gain])
        slowest = complex(designed[np.argmax(designed.real)])
        slowest = complex(slowest.real, abs(slowest.imag))
        for cutoff in (20.0, 30.0):
            synced = _dominant(_axis_loop_eigenvalues(cutoff, dt, lag, rate_gain, position_gain, True, gyro), dt)
            unsynced = _dominant(_axis_loop_eigenvalues(cutoff, dt, lag, rate_gain, position_gain, False, gyro),
                                 dt, above_hz=5.0)  # the rotor-filter mode
            predicted[axis, cutoff] = unsynced
            print(f"linear {axis} loop, cut-off {cutoff:g} Hz: synchronised slowest pole s = {synced[2]:.3f} /s "
                  f"(designed with lag {slowest:.3f}); unsynchronised |z| {unsynced[0]:.5f} at {unsynced[1]:.2f} Hz")
            assert synced[0] < 1.0 and abs(synced[2] - slowest) < 0.05 * abs(slowest)
    assert predicted["roll", 30.0][0] > 1.0 and predicted["roll", 20.0][0] > 1.0
    assert 0.98 < predicted["thrust", 30.0][0] < 1.0 < predicted["thrust", 20.0][0]
    flights = {}
    for cutoff in (30.0, 20.0):
        config = dataclasses.replace(base, controller=dataclasses.replace(base.controller,
                                                                          sensor_filter_cutoff_hz=cutoff))
        for synchronised in (True, False):
            record = _fly_with_controller(config, 4.0, monkeypatch, filter_actuator=synchronised)
            assert record.stopped_reason == ""
            last = record.time >= 2.0
            tracking = float(_rms(np.linalg.norm(_position_error(record), axis=1), None))
            thrust = _oscillation(record.u_cmd[last, 0], dt)
            roll = _oscillation(record.u_cmd[last, 1], dt)
            saturated = float(record.saturated.mean())
            flights[cutoff, synchronised] = tracking, thrust, roll, saturated
            print(f"flight, cut-off {cutoff:g} Hz, {'synchronised  ' if synchronised else 'unsynchronised'}: "
                  f"RMS tracking error {tracking:.4f} m; thrust oscillation {thrust[0]:.2e} N at {thrust[1]:.1f} Hz, "
                  f"roll torque {roll[0]:.2e} N m at {roll[1]:.1f} Hz; saturated {saturated:.0%}")
    for cutoff in (30.0, 20.0):
        assert flights[cutoff, True][3] == 0.0
        assert flights[cutoff, False][2][0] > 100.0 * flights[cutoff, True][2][0]  # roll: a limit cycle
    assert flights[30.0, False][2][1] == pytest.approx(predicted["roll", 30.0][1], abs=1.0)
    assert flights[20.0, False][1][0] > 100.0 * flights[20.0, True][1][0]  # thrust: a limit cycle below 22.5 Hz
    assert flights[20.0, False][1][1] == pytest.approx(predicted["thrust", 20.0][1], abs=1.0)
    ratios = {cutoff: flights[cutoff, False][0] / flights[cutoff, True][0] for cutoff in (30.0, 20.0)}
    print(f"tracking error unsynchronised / synchronised: 30 Hz {ratios[30.0]:.2f}, 20 Hz {ratios[20.0]:.2f}")
    assert ratios[20.0] > 3.0


# ------------------------------------------------------------------------------------------------
# 6. model-based INDI is NDI


def _random_state(rng: np.random.Generator) -> np.ndarray:
    attitude = quat_exp(rng.normal(0.0, 0.4, 3))
    return make_state(rng.normal(0.0, 2.0, 3), rng.normal(0.0, 2.0, 3), attitude, rng.normal(0.0, 1.0, 3))


def _least_squares_ndi(x: np.ndarray, nu: np.ndarray, params: VehicleParams) -> np.ndarray:
    """ĝ^†(ν − f_drift(x)) with f_drift = f(x, 0) and ĝ's columns f(x, e_j) − f(x, 0) (the model is affine in u
    for k_V = 0), solved by least squares (the v̇_x, v̇_y rows of ĝ are zero)."""
    drift = acceleration_rows(x, np.zeros(4), params)
    effectiveness = np.column_stack([acceleration_rows(x, unit, params) - drift for unit in np.eye(4)])
    return np.linalg.lstsq(effectiveness, nu - drift, rcond=None)[0]


def _previous_inputs(rng: np.random.Generator, params: VehicleParams) -> list[np.ndarray]:
    """u_{k−1} inside the rotor limits (rotor thrusts in [0, T_max]) and far outside them."""
    limit = params.max_rotor_thrust
    inside = [rotor_thrusts_to_wrench(rng.uniform(0.0, limit, 4), params) for _ in range(6)]
    outside = [rotor_thrusts_to_wrench(rng.uniform(-2.0 * limit, 3.0 * limit, 4), params) for _ in range(6)]
    return [np.zeros(4), np.array([params.hover_thrust, 0.0, 0.0, 0.0]), *inside, *outside]


def test_model_based_command_is_saturated_ndi_for_every_previous_input() -> None:
    """With ẋ̂ = f(x̂, u_{k−1}) and k_V = 0, f is affine in u with constant ĝ (full column rank), so
    u_k = u_{k−1} + ĝ^†(ν − f_drift − ĝ u_{k−1}) = ĝ^†(ν − f_drift): the unsaturated command equals a least
    squares NDI for any u_{k−1}, inside saturation or not, and the controller's command is sat(NDI). With
    k_V > 0 and an axial inflow the thrust is not affine in u and u_{k−1} does change the command."""
    params = flight_config("paper_text").vehicle
    assert params.induced_drag_coefficient == 0.0
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(10):
        x, nu = _random_state(rng), rng.normal(0.0, 3.0, 6)
        ndi = _least_squares_ndi(x, nu, params)
        for u_previous in _previous_inputs(rng, params):
            command, _ = indi_command(x, u_previous, nu, None, params)
            worst = max(worst, float(np.max(np.abs(command - ndi))))
    print(f"max |INDI − least-squares NDI| over 10 states × 14 previous inputs: {worst:.1e}")
    assert worst < 1e-9

    config = flight_config("paper_text", {"reference.period_s": 8.0})
    reference = make_reference(config.reference, config.vehicle)
    controller = Controller(config.settings.dt, config.vehicle, config.controller, config.initial)
    for t in (0.0, 1.3, 2.9):
        x = reference.at(t).state13() + np.concatenate([rng.normal(0.0, 0.5, 6), np.zeros(7)])
        commands = []
        for u_previous in _previous_inputs(rng, config.vehicle):
            controller.u_act[:] = u_previous
            commands.append(controller.step_from_state(x, None, reference.at(t)).copy())
            expected = saturate_wrench(_least_squares_ndi(x, controller.nu, config.vehicle), config.vehicle)
            np.testing.assert_allclose(commands[-1], expected, rtol=0.0, atol=1e-9)
        assert np.ptp(commands, axis=0).max() < 1e-9

    induced = dataclasses.replace(params, induced_drag_coefficient=1.0e-3)
    x = make_state(np.zeros(3), np.array([0.5, -0.3, 2.0]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    nu = np.array([0.0, 0.0, 0.5, 1.0, -1.0, 0.2])
    spread = np.ptp([indi_command(x, np.array([t, 0.0, 0.0, 0.0]), nu, None, induced)[0][0]
                     for t in (6.0, 9.5, 13.0)])
    print(f"k_V = 1e-3, v_z = 2 m/s: spread of the thrust command over u_(k-1) thrust 6 .. 13 N: {spread:.2e} N")
    assert spread > 1e-3


# ------------------------------------------------------------------------------------------------
# 7. model mismatch


def test_mass_mismatch_offsets_the_model_based_law_and_not_the_measured_ones() -> None:
    """controller.model.mass_scale s = 1.2 on the T = 20 s lemniscate (paper_text: estimate, noise; seed 0).

    Model-based: T = m̂(ν_z − f_drift,z), so in steady flight the thrust exceeds the need by Δm (g + a_z) and
    the vertical proportional feedback m̂ K_p e must cancel it: the vehicle flies e_z = Δm g/(m̂ K_p)
    = (s − 1) g/(s K_p) = 0.545 m above the reference on average (a_z averages out). Measured ẋ̂ (observer,
    sensor): m̂ only scales the increment gain (by s < 2, still convergent) and the incremental thrust
    vector; ẋ is driven to ν whatever m̂, so the tracking error stays that of the matched model (3 %).
    """
    results = {}
    for source in ("model", "observer", "sensor"):
        for scale in (1.0, 1.2):
            config = flight_config("paper_text", {"controller.xdot_source": source, "reference.period_s": 20.0,
                                                  "controller.model.mass_scale": scale})
            record = run_closed_loop(config, 20.0)
            assert record.stopped_reason == ""
            error = _position_error(record)
            settled = record.time >= 5.0
            results[source, scale] = (float(_rms(np.linalg.norm(error, axis=1), None)),
                                      float(error[settled, 2].mean()))
    kp = config.controller.flatness.position_gain[2]
    offset = (1.2 - 1.0) * config.vehicle.gravity / (1.2 * kp)
    for source in ("model", "observer", "sensor"):
        (rms_1, z_1), (rms_12, z_12) = results[source, 1.0], results[source, 1.2]
        print(f"{source:8s}: RMS position error {rms_1:.4f} m (matched) → {rms_12:.4f} m (mass × 1.2), ratio "
              f"{rms_12 / rms_1:.3f}; mean z error after 5 s {z_1:+.4f} → {z_12:+.4f} m (Δ {z_12 - z_1:+.4f}, "
              f"Δm g/(m̂ K_p) = {offset:.4f})")
    (rms_1, z_1), (rms_12, z_12) = results["model", 1.0], results["model", 1.2]
    assert z_12 - z_1 == pytest.approx(offset, rel=0.05)
    assert rms_12 > rms_1 + 0.8 * offset
    for source in ("observer", "sensor"):
        (rms_1, z_1), (rms_12, z_12) = results[source, 1.0], results[source, 1.2]
        assert rms_12 == pytest.approx(rms_1, rel=0.03)
        assert abs(z_12 - z_1) < 0.05 * offset


@pytest.mark.parametrize("field", ["mass_scale", "inertia_scale", "drag_scale", "thrust_constant_scale"])
@pytest.mark.parametrize("value", [0.0, -0.5])
def test_non_positive_model_scales_are_refused_naming_the_field(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=rf"controller\.model\.{field}' = {value!r}.*allowed \(0\.0, inf\]"):
        flight_config("paper_text", {f"controller.model.{field}": value})


# ------------------------------------------------------------------------------------------------
# 8. sensor ẋ̂ needs an accelerometer


def test_sensor_xdot_on_a_preset_without_accelerometer_is_refused() -> None:
    """paper_code measures no specific force (sensors.imu.accel_enabled = false): xdot_source = sensor is
    refused naming the parameter, the missing sensor and why; observer (no accelerometer needed) is accepted."""
    with pytest.raises(ConfigError, match=r"controller\.xdot_source' = 'sensor' needs the accelerometer.*"
                                          r"sensors\.imu\.accel_enabled = false.*no specific force"):
        flight_config("paper_code", {"controller.xdot_source": "sensor"})
    assert flight_config("paper_code", {"controller.xdot_source": "observer"}).controller.xdot_source == "observer"
