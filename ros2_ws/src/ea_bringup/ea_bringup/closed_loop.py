"""The ROS-free closed loop: the one step sequence of a flight, which the node graph distributes.

At physics step k, t_k = k dt (N = controller.period_steps, M = estimator.period_steps, M | N):
  1. the simulator's truth and the sensor samples stamped t_k (ea_sim.Simulator.sense);
  2. the estimator, already predicted to t_k, fuses every sample of t_k (Estimator.fuse; late
     samples are counted stale); at multiples of M it outputs /odom(t_k); a controller with a
     sensor-based ẋ̂ takes the step's IMU sample into its low-pass filter (Controller.observe);
  3. at multiples of N (control instants): the setpoint of t_k (SetpointTable), the controller's
     cmd_k from (/odom(t_k), /reference(t_k)) (Controller.step), the record row, and the stop test
     (Simulator.stop_reason, on the state the controller flies on: the estimate, or the truth with
     controller.state_source = truth); between control instants the last command is held;
  4. the plant integrates to t_{k+1} under the held command and the estimator predicts with it.
The nominal start x0, u0 is ``initial.*`` of the configuration (the reference at t = 0, derived by
flight_config); the true vehicle starts at x0 ⊕ N(0, diag(sim.initial_error_std²)).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
from ea_controller.config import Mode
from ea_controller.indi import Controller
from ea_controller.laws import make_controller
from ea_estimator.ekf import Estimator
from ea_estimator.kinds import make_estimator
from ea_flight.flight_config import FlightConfig, params_file_text
from ea_flight.record import FlightRecord
from ea_model.timing import StateSource
from ea_reference.reference import SetpointTable, make_reference
from ea_sim.simulator import Simulator

ProgressCallback = Callable[[int, int], None]


@dataclasses.dataclass
class FlightComponents:
    """The four components of a flight, built from one configuration (what the graph's nodes each wrap)."""

    simulator: Simulator
    estimator: Estimator
    setpoints: SetpointTable
    controller: Controller


def build_components(config: FlightConfig, steps: int) -> FlightComponents:
    """Simulator, estimator, setpoint table and controller of a flight of ``steps`` steps."""
    dt, seed = config.settings.dt, config.settings.seed
    return FlightComponents(
        simulator=Simulator(dt, steps, config.vehicle, config.plant, config.sensors, config.initial, seed),
        estimator=make_estimator(dt, config.vehicle, config.estimator, config.initial),
        setpoints=SetpointTable(make_reference(config.reference, config.vehicle), dt),
        controller=make_controller(dt, config.vehicle, config.controller, config.initial),
    )


def run_closed_loop(
    config: FlightConfig,
    duration_s: float | None = None,
    mode_schedule: Sequence[tuple[float, Mode | str]] = (),
    progress: ProgressCallback | None = None,
) -> FlightRecord:
    """Fly ``config`` for ``duration_s`` (default sim.duration_s); optional [(t, mode)] switches, each applied
    at the first control instant at or after t. ``progress(k, steps)`` is called every 1000 steps."""
    dt = config.settings.dt
    steps = config.steps(duration_s)
    period = config.controller.period_steps
    parts = build_components(config, steps)
    sim, estimator, setpoints, controller = parts.simulator, parts.estimator, parts.setpoints, parts.controller
    record = FlightRecord.allocate(-(-steps // period), dt)
    schedule = sorted((float(t), Mode(m)) for t, m in mode_schedule)
    u_cmd = np.array(config.initial.command, dtype=float)
    flies_on_truth = config.controller.state_source == StateSource.TRUTH
    rows = 0
    stopped = ""
    for k in range(steps):
        frame = sim.sense(k)
        for topic, _stamp, vector in frame.late:
            estimator.count_stale(topic, vector)
        estimator.fuse(frame.imu if frame.has_imu else None, frame.position if frame.has_position else None,
                       frame.velocity if frame.has_velocity else None)
        controller.observe(frame.imu if frame.has_imu else None)  # sensor-based ẋ̂ only
        if k % period == 0:
            while schedule and schedule[0][0] <= k * dt + 1e-12:
                controller.mode = schedule.pop(0)[1]
            odometry = estimator.odometry()
            setpoint = setpoints.at(k)
            u_cmd[:] = controller.step(odometry, setpoint, sim.truth)
            record.write_row(rows, k, sim.x, odometry, setpoint, u_cmd, sim.u_act, controller.diagnostics)
            rows += 1
            flown = sim.truth if flies_on_truth else odometry  # the perceived error is the controller's
            stopped = sim.stop_reason(k, flown[0:3], setpoint[0:3])
            if stopped:
                break
        if progress is not None and k % 1000 == 0:
            progress(k, steps)
        sim.advance(u_cmd)
        estimator.predict(u_cmd)
    record = record.truncate(rows)
    record.params_text = params_file_text(config)
    record.stopped_reason = stopped
    record.counters = estimator.counters
    return record
