"""ea_sim: the simulation node; it owns the clock and the true vehicle (wraps ea_sim.simulator.Simulator).

It publishes the samples of t_0 once every expected subscriber matched; then step k (t_k = k dt) holds the
newest command, runs the stop test at control instants (k a multiple of controller.period_steps: on
odom(t_k) — or the ground truth with controller.state_source = truth — and reference(t_k)), integrates to
t_{k+1} and publishes that step's messages: the sensor samples on imu, position, velocity, then
clock(t_{k+1}) (in real time every 10 ms of simulated time only), sim/ground_truth and sim/applied_wrench
(the wrench the rotors deliver). After the last step it publishes the done manifest on sim/step.

Lockstep (default, ea_ros.lockstep): a control instant's step waits for its cmd(t_k), odom(t_k) and
reference(t_k), so the graph flies the ROS-free loop exactly (between control instants the command is held).
Real time (``real_time:=true``; the node is the protocol's *paced* node): step 0 waits for its inputs as in
lockstep (the wall clock starts once they are in: every node has loaded its kernels), then step k runs once
t_{k+1} is due on the wall clock, with the newest command received (zero-order hold; a command acts from the
first step after it arrives: the graph's latency enters the flight, as on a vehicle) and the newest estimate
and reference for the stop test. A node that fell behind catches up rather than working through a backlog
(the estimator fuses every pending sample in one batch and publishes only the newest odom, the controller
commands only its newest estimate), so a control instant may get no command of its own (*skipped*). Its
latency is measured until the sim holds a command at least as new (ea_sim.command_latency); it is *late* past
one control period. The node logs once per wall second whether the machine keeps up and puts ``late_steps``,
``skipped_control_steps``, ``max_lag_s`` and ``p99_lag_s`` into the done manifest.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import field_specs, from_params
from ea_model.mixer import WRENCH_THRUST, WRENCH_TORQUE
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.reference_state import SETPOINT_POSITION
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.settings import InitialConditions, RunSettings
from ea_model.state import ODOM_POSITION, POS
from ea_model.timing import ControlLoop, StateSource
from ea_ros.lockstep import Need
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import Manifest, Progress, encode_manifest, format_progress, restamp, stamp_of_step
from ea_ros.topics import (
    APPLIED_WRENCH,
    CLOCK,
    CMD,
    GROUND_TRUTH,
    IMU,
    ODOM,
    POSITION,
    REFERENCE,
    SIM_STEP,
    VELOCITY,
    Topic,
)
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import Executor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_sim.command_latency import CommandLatency, LatencySummary
from ea_sim.config import SECTIONS as SIM_SECTIONS
from ea_sim.simulator import Simulator

REAL_TIME_CLOCK_S = 0.01
"""Real time: the simulation clock is published every this many simulated seconds (rounded to whole steps)."""

LATENCY_FILE_ENV = "EA_LATENCY_FILE"
"""If set (real time), the node writes the command latency of every control instant there at the end (CSV)."""

PROGRESS_FILE_ENV = "EA_PROGRESS_FILE"
"""If set, the node rewrites this file once per wall second with its progress (ea_ros.protocol.Progress)."""

SENSOR_TOPICS: dict[str, Topic] = {topic.name: topic for topic in (IMU, POSITION, VELOCITY)}

_EMPTY = np.zeros(0)


class SimNode(FlightNode):
    """Plant + sensors, stepped in lockstep (or paced in real time) with the rest of the graph."""

    polls_inputs = True  # real time: it paces the flight, polling its inputs while it waits for the next step

    def __init__(self) -> None:
        controller_specs = field_specs(ControlLoop, "controller.")
        extra = {name: controller_specs[name] for name in ("controller.period_steps", "controller.state_source")}
        super().__init__("ea_sim", {**MODEL_SECTIONS, **SIM_SECTIONS}, extra)
        flat, src = self.flat, self.source
        self.plant_config = from_params(PlantConfig, flat, "sim.", src)
        loop = from_params(ControlLoop, flat, "controller.", src)
        self.period = loop.period_steps
        # the stop test's perceived error is that of the state the controller flies on
        self.flies_on_truth = loop.state_source == StateSource.TRUTH
        self.steps = round(self.plant_config.duration_s / self.dt)
        self.sim = Simulator(self.dt, self.steps, from_params(VehicleParams, flat, "vehicle.", src), self.plant_config,
                             from_params(SensorsConfig, flat, "sensors.", src),
                             from_params(InitialConditions, flat, "initial.", src),
                             from_params(RunSettings, flat, "", src).seed)
        self.u_cmd = np.array(self.sim.u_act, dtype=float)  # the command held
        self.control_steps = 0
        # real time: /clock at most every REAL_TIME_CLOCK_S (6 subscribers: publishing it every 1 ms step was half
        # of this node's time, measured with py-spy); lockstep: every step
        self.clock_steps = max(1, round(REAL_TIME_CLOCK_S / self.dt)) if self.real_time else 1
        self.latency = CommandLatency(self.steps // self.period + 1, self.period * self.dt) if self.real_time else None
        self._templates: dict[str, bytes] = {}
        self._progress_file = os.environ.get(PROGRESS_FILE_ENV)
        self._last_report = 0.0
        for topic, kind in ((CLOCK, Clock), (GROUND_TRUTH, Odometry), (APPLIED_WRENCH, WrenchStamped), (IMU, Imu),
                            (POSITION, PoseWithCovarianceStamped), (VELOCITY, TwistWithCovarianceStamped),
                            (SIM_STEP, DiagnosticArray)):
            self.advertise(topic, kind)
        # lockstep: while no sample is on time (a delayed sensor) the estimator needs only the commands to predict,
        # so estimator and controller may run several steps ahead of this node: their later messages are buffered
        self.odom = self.listen(ODOM, Odometry, "odometry", slack=self.steps)
        self.refs = self.listen(REFERENCE, MultiDOFJointTrajectory, "setpoint", slack=self.steps)
        self.cmd = self.listen(CMD, WrenchStamped, "wrench", slack=self.steps)
        self.follow(self._step, self._needs, end=self.steps, follows_manifest=False, on_start=self._start)

    # ------------------------------------------------------------------ the flight

    def _needs(self, k: int) -> list[Need]:
        """A control instant waits for odom, reference and cmd of t_k (upstream first: the first one missing names
        the node a timeout suspects); the steps between hold the command."""
        return [(self.odom, k), (self.refs, k), (self.cmd, k)] if k % self.period == 0 else []

    def _start(self) -> None:
        mode = "real time" if self.real_time else "lockstep"
        self.get_logger().info(f"all subscribers matched; flying {self.steps} steps of {self.dt} s ({mode}"
                               f"{', floor mode' if self.floor else ''})")
        self._flight_start = self._last_report = time.monotonic()
        self._publish_step(0)

    def _step(self, k: int, _last: int) -> str:
        """Step k (its samples are out): hold the newest command, the stop test at a control instant, then fly to
        t_{k+1} and publish its messages; the stop reason ('' = go on)."""
        control = k % self.period == 0
        if control:
            self.control_steps += 1
            if self.latency is not None:
                self.latency.instant(k, self.lockstep.due_s(k))
        self._hold_newest_command(k)
        reason = self._stop_reason(k) if control and not self.floor else ""
        if reason:
            return reason
        if not self.floor:
            self.sim.advance(self.u_cmd)
        if k + 1 < self.steps:
            self._publish_step(k + 1)
        self._report_progress(k)
        return ""

    def _hold_newest_command(self, k: int) -> None:
        """Hold the newest command in (lockstep: cmd(t_k) at a control instant); real time: time every arrival."""
        arrived = self.cmd.take_upto(k)
        if self.latency is not None:
            for command in arrived:
                self.latency.command(command.step, command.arrived_s)
        if arrived:
            newest = arrived[-1].values
            self.u_cmd[:] = np.r_[newest[WRENCH_THRUST], newest[WRENCH_TORQUE]]

    def _stop_reason(self, k: int) -> str:
        """The stop test after cmd(t_k): on odom(t_k) and reference(t_k) (real time: the newest in; none before
        the first reference)."""
        estimate, reference = self.odom.at(k), self.refs.at(k)
        if reference is None:
            return ""
        flown = self.sim.x[POS] if self.flies_on_truth or estimate is None else estimate[ODOM_POSITION]
        reason = self.sim.stop_reason(k, flown, reference[SETPOINT_POSITION])
        if reason and self.latency is not None:
            late = self.latency.summary(time.monotonic()).late_steps
            reason += f" (real time: {late} of {self.control_steps} control steps late)"
        return reason

    # ------------------------------------------------------------------ outputs

    def _publish_step(self, k: int) -> None:
        """Sense step k and publish its sensor samples first (the estimator waits for them), then its clock, truth
        and delivered wrench (the recorder's), then samples of earlier steps due now (sensor_delay: true stamps)."""
        stamp = stamp_of_step(k, self.dt)
        if self.floor:
            self._publish_floor(k, stamp)
            return
        layouts, sim = self.layouts, self.sim
        frame = sim.sense(k)
        for topic, present, vector in ((IMU, frame.has_imu, frame.imu), (POSITION, frame.has_position, frame.position),
                                       (VELOCITY, frame.has_velocity, frame.velocity)):
            if present:
                self.send(topic, layouts[topic.name].encode(stamp, vector))
        if k % self.clock_steps == 0:
            self.send(CLOCK, layouts[CLOCK.name].encode(stamp, _EMPTY))
        self.send(GROUND_TRUTH, layouts[GROUND_TRUTH.name].encode(stamp, sim.truth))
        self.send(APPLIED_WRENCH, layouts[APPLIED_WRENCH.name].encode(stamp, sim.applied_wrench))
        for name, stamp_step, vector in frame.late:
            self.send(SENSOR_TOPICS[name], layouts[name].encode(stamp_of_step(stamp_step, self.dt), vector))

    def _publish_floor(self, k: int, stamp: int) -> None:
        """Floor mode: the same messages of step k from fixed payloads (stamp patched), no simulation."""
        on_time = self.sim.schedule.topics_on_time(k)
        for topic in (IMU, POSITION, VELOCITY):
            if topic.name in on_time:
                self.send(topic, self._template(topic, stamp))
        for topic in (CLOCK, GROUND_TRUTH, APPLIED_WRENCH):
            self.send(topic, self._template(topic, stamp))

    def _template(self, topic: Topic, stamp: int) -> bytes:
        if not self._templates:  # the payloads of a real step 0 (valid messages: receivers accept them)
            frame = self.sim.sense(0)
            vectors = {CLOCK.name: _EMPTY, GROUND_TRUTH.name: self.sim.truth.copy(),
                       APPLIED_WRENCH.name: self.sim.applied_wrench.copy(), IMU.name: frame.imu.copy(),
                       POSITION.name: frame.position.copy(), VELOCITY.name: frame.velocity.copy()}
            self._templates = {name: self.layouts[name].encode(0, values) for name, values in vectors.items()}
        return restamp(self._templates[topic.name], stamp)

    # ------------------------------------------------------------------ reporting

    def _figures(self) -> LatencySummary:
        """The real-time figures so far (lockstep: nothing is late)."""
        if self.latency is None:
            return LatencySummary(self.control_steps, 0, 0, 0.0, 0.0)
        return self.latency.summary(time.monotonic())

    def _report_progress(self, k: int) -> None:
        now = time.monotonic()
        if now - self._last_report < 1.0:
            return
        self._last_report = now
        figures = self._figures()
        if self.latency is not None:
            self.get_logger().info(f"real time: t = {k * self.dt:.1f} s, {self._lateness(figures)}")
        if self._progress_file:
            tmp = self._progress_file + ".tmp"
            with open(tmp, "w") as handle:
                handle.write(format_progress(Progress(
                    k + 1, self.steps, now - self._flight_start, figures.late_steps, figures.max_lag_s,
                    figures.skipped_control_steps, figures.p99_lag_s, (k + 1) * self.dt)))
            os.replace(tmp, self._progress_file)

    @staticmethod
    def _lateness(figures: LatencySummary) -> str:
        """The real-time figures as the log lines say them."""
        return (f"{figures.late_steps} of {figures.control_steps} control steps late, "
                f"{figures.skipped_control_steps} skipped, command latency p99 {figures.p99_lag_s * 1e3:.1f} ms, "
                f"largest {figures.max_lag_s * 1e3:.1f} ms")

    def run(self, executor: Executor) -> None:
        """Fly, then publish the done manifest and the final log line."""
        self.serve(executor)
        lockstep = self.lockstep
        steps, reason = lockstep.k, lockstep.stop_reason
        if reason:
            self.get_logger().warning(f"stopping: {reason}")
        stepping = time.monotonic() - self._flight_start
        if self.latency is not None:
            if not reason:  # the last control instant may still answer (within a control period)
                last_instant = (steps - 1) // self.period * self.period
                lockstep.linger(self, lambda: self.cmd.newest >= last_instant, self.period * self.dt)
                self._hold_newest_command(steps)
            self.latency.finish(time.monotonic())
            if os.environ.get(LATENCY_FILE_ENV):
                self.latency.write_trace(os.environ[LATENCY_FILE_ENV])
        figures = self._figures()
        done = Manifest(steps=steps, counts=dict(self.published), reason=reason, late_steps=figures.late_steps,
                        control_steps=self.control_steps, max_lag_s=figures.max_lag_s, real_time=self.real_time,
                        skipped_control_steps=figures.skipped_control_steps, p99_lag_s=figures.p99_lag_s)
        self.send(SIM_STEP, encode_manifest(done, self.dt))
        self._report_progress(steps - 1)
        sim_s = steps * self.dt
        late = f"; real time: {self._lateness(figures)}" if self.latency is not None else ""
        self.finish(executor, f"done: {steps} steps, {sim_s:g} s simulated in {stepping:.2f} s wall "
                    f"({stepping / sim_s if sim_s else 0.0:.2f} s wall per simulated s){late}; {self.guard.summary()}")


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_sim sim_node``)."""
    return spin_node(SimNode, "ea_sim", args)


if __name__ == "__main__":
    sys.exit(main())
