"""ea_sim: the simulation node; it owns the clock and the true vehicle (wraps ea_sim.simulator.Simulator).

At step k (t_k = k dt) it publishes clock(t_k) (in real time every 10 ms of simulated time only),
sim/ground_truth, sim/applied_wrench (the wrench the rotors deliver at t_k) and the sensor samples of t_k
on imu, position, velocity; at control instants
(k a multiple of controller.period_steps) it needs cmd(t_k), and odom(t_k) and reference(t_k) for
the stop test, before it integrates to t_{k+1} (between control instants the command is held).
After the last step it publishes the done manifest on sim/step. It starts only once every expected
subscriber matched.

Lockstep (default): step k+1 waits for cmd(t_k), so the graph flies the ROS-free loop exactly.
Real time (``real_time:=true``): step 0 runs in lockstep (the wall clock starts once its command is
in: every node has loaded its kernels), then steps are paced by the wall clock; each physics step integrates
with the newest command received (zero-order hold; a command acts from the first step after it arrives:
the graph's latency enters the flight, as on a vehicle). A node that fell behind catches up rather than
working through a backlog (the estimator fuses every pending sample in one batch and publishes only the
newest odom, the controller commands only its newest estimate), so a control instant may get no command
of its own (*skipped*). Its latency is measured until the sim holds a command at least as new
(ea_sim.command_latency); it is *late* past one control period. The node logs once per wall second
whether the machine keeps up and puts ``late_steps``, ``skipped_control_steps``, ``max_lag_s`` and
``p99_lag_s`` into the done manifest.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import field_specs, from_params
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.settings import InitialConditions, RunSettings
from ea_model.timing import ControlLoop, StateSource
from ea_ros.node_support import FlightNode, spin, spin_node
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
)
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_sim.command_latency import CommandLatency, LatencySummary
from ea_sim.config import SECTIONS as SIM_SECTIONS
from ea_sim.simulator import Simulator

REAL_TIME_CLOCK_S = 0.01
"""Real time: the simulation clock is published every this many simulated seconds (rounded to whole steps)."""

FLUSH_STEPS = 100
"""Real time: the executor is spun every this many steps (its subscription events are taken by polling)."""

LATENCY_FILE_ENV = "EA_LATENCY_FILE"
"""If set (real time), the node writes the command latency of every control instant there at the end (CSV)."""

PROGRESS_FILE_ENV = "EA_PROGRESS_FILE"
"""If set, the node rewrites this file once per wall second with its progress (ea_ros.protocol.Progress)."""


class SimNode(FlightNode):
    """Plant + sensors, stepped in lockstep (or in real time) with the rest of the graph."""

    polls_inputs = True  # real time: it paces the flight, polling its inputs while it waits for the next step

    def __init__(self) -> None:
        controller_specs = field_specs(ControlLoop, "controller.")
        extra = {name: controller_specs[name] for name in ("controller.period_steps", "controller.state_source")}
        super().__init__("ea_sim", {**MODEL_SECTIONS, **SIM_SECTIONS}, extra)
        flat, src = self.flat, self.source
        self.plant_config = from_params(PlantConfig, flat, "sim.", src)
        self.period = int(flat["controller.period_steps"])
        # the stop test's perceived error is that of the state the controller flies on
        self.flies_on_truth = flat["controller.state_source"] == StateSource.TRUTH.value
        self.steps = round(self.plant_config.duration_s / self.dt)
        self.sim = Simulator(self.dt, self.steps, from_params(VehicleParams, flat, "vehicle.", src), self.plant_config,
                             from_params(SensorsConfig, flat, "sensors.", src),
                             from_params(InitialConditions, flat, "initial.", src),
                             from_params(RunSettings, flat, "", src).seed)
        self.u_cmd = np.array(self.sim.u_act, dtype=float)
        self.cmds: dict[int, np.ndarray] = {}
        self.newest_cmd = -1  # stamp step of the command held (real time)
        self.cmd_arrival: dict[int, float] = {}
        self.odom_position: dict[int, np.ndarray] = {}
        self.reference_position: dict[int, np.ndarray] = {}
        self.step_now = 0
        self.control_steps = 0
        # real time: /clock at most every REAL_TIME_CLOCK_S (6 subscribers: publishing it every 1 ms step was half
        # of this node's time, measured with py-spy); lockstep: every step
        self.clock_steps = max(1, round(REAL_TIME_CLOCK_S / self.dt)) if self.real_time else 1
        self._templates: dict[str, bytes] = {}
        for topic, kind in ((CLOCK, Clock), (GROUND_TRUTH, Odometry), (APPLIED_WRENCH, WrenchStamped), (IMU, Imu),
                            (POSITION, PoseWithCovarianceStamped), (VELOCITY, TwistWithCovarianceStamped),
                            (SIM_STEP, DiagnosticArray)):
            self.advertise(topic, kind)
        self.listen(CMD, WrenchStamped, "wrench", self._on_cmd)
        self.listen(ODOM, Odometry, "odometry", self._on_odom)
        self.listen(REFERENCE, MultiDOFJointTrajectory, "setpoint", self._on_reference)
        self._progress_file = os.environ.get(PROGRESS_FILE_ENV)

    # ------------------------------------------------------------------ inputs

    def _accept(self, topic: str, k: int, buffer: dict[int, Any], current: int | None = None) -> bool:
        """Admit a valid input of step k (buffered by stamp, any step of the flight ahead of ``current``)."""
        return self.guard.admit(topic, k, self.step_now if current is None else current, buffer.__contains__,
                                self.steps)

    def _on_cmd(self, k: int, values: np.ndarray) -> None:
        # real time: a command arrives after its step; any one newer than the command held is taken.
        # lockstep: it may come early (see _on_odom)
        if self._accept(CMD.name, k, self.cmds, self.newest_cmd + 1 if self.real_time else None):
            self.cmds[k] = np.array([values[2], values[3], values[4], values[5]])
            self.cmd_arrival[k] = time.monotonic()

    def _on_odom(self, k: int, values: np.ndarray) -> None:
        # lockstep: while no sample is on time (a delayed sensor) the estimator needs only the commands to
        # predict, so estimator and controller may run several steps ahead of this node: odom and cmd of
        # later steps are buffered by stamp, not dropped (a flaky timeout under load before)
        if self._accept(ODOM.name, k, self.odom_position, 0 if self.real_time else None):
            self.odom_position[k] = values[0:3].copy()

    def _on_reference(self, k: int, values: np.ndarray) -> None:
        if self._accept(REFERENCE.name, k, self.reference_position, 0 if self.real_time else None):
            self.reference_position[k] = values[0:3].copy()

    # ------------------------------------------------------------------ outputs

    def _publish_step(self, k: int) -> None:
        """Sense step k and publish its clock, truth, delivered wrench and sensor messages."""
        self.step_now = k
        stamp = stamp_of_step(k, self.dt)
        layouts, sim = self.layouts, self.sim
        if self.floor:
            self._publish_floor(k, stamp)
            return
        frame = sim.sense(k)
        if not self.real_time:
            self.send(CLOCK, layouts[CLOCK.name].encode(stamp, _EMPTY))
            self.send(GROUND_TRUTH, layouts[GROUND_TRUTH.name].encode(stamp, sim.truth))
            self.send(APPLIED_WRENCH, layouts[APPLIED_WRENCH.name].encode(stamp, sim.applied_wrench))
        if frame.has_imu:
            self.send(IMU, layouts[IMU.name].encode(stamp, frame.imu))
        if frame.has_position:
            self.send(POSITION, layouts[POSITION.name].encode(stamp, frame.position))
        if frame.has_velocity:
            self.send(VELOCITY, layouts[VELOCITY.name].encode(stamp, frame.velocity))
        if self.real_time:  # the samples first (the estimator waits for them), then what only the recorder needs
            if k % self.clock_steps == 0:
                self.send(CLOCK, layouts[CLOCK.name].encode(stamp, _EMPTY))
            self.send(GROUND_TRUTH, layouts[GROUND_TRUTH.name].encode(stamp, sim.truth))
            self.send(APPLIED_WRENCH, layouts[APPLIED_WRENCH.name].encode(stamp, sim.applied_wrench))
        for name, stamp_step, vector in frame.late:  # sensor_delay: true (older) stamps
            topic = {IMU.name: IMU, POSITION.name: POSITION, VELOCITY.name: VELOCITY}[name]
            self.send(topic, layouts[name].encode(stamp_of_step(stamp_step, self.dt), vector))

    def _publish_floor(self, k: int, stamp: int) -> None:
        """Floor mode: the same messages of step k from fixed payloads (stamp patched), no simulation."""
        schedule = self.sim.schedule
        for topic in (CLOCK, GROUND_TRUTH, APPLIED_WRENCH):
            self.send(topic, self._template(topic, stamp))
        for topic in (IMU, POSITION, VELOCITY):
            if topic.name in schedule.topics_on_time(k):
                self.send(topic, self._template(topic, stamp))

    def _template(self, topic: Any, stamp: int) -> bytes:
        if not self._templates:  # the payloads of a real step 0 (valid messages: receivers accept them)
            frame = self.sim.sense(0)
            vectors = {CLOCK.name: _EMPTY, GROUND_TRUTH.name: self.sim.truth.copy(),
                       APPLIED_WRENCH.name: self.sim.applied_wrench.copy(), IMU.name: frame.imu.copy(),
                       POSITION.name: frame.position.copy(), VELOCITY.name: frame.velocity.copy()}
            self._templates = {name: self.layouts[name].encode(0, values) for name, values in vectors.items()}
        return restamp(self._templates[topic.name], stamp)

    # ------------------------------------------------------------------ flight

    def _wait_control_inputs(self, executor: Any, k: int) -> None:
        timeout = self.graph["step_timeout_s"]
        if k == 0:  # the others may still be loading their compiled kernels
            timeout = max(timeout, self.graph["startup_timeout_s"])
        deadline = time.monotonic() + timeout
        while k not in self.cmds or k not in self.odom_position or k not in self.reference_position:
            if time.monotonic() > deadline:
                seen = {name: k in buffer for name, buffer in (("cmd", self.cmds), ("odom", self.odom_position),
                                                                ("reference", self.reference_position))}
                blame = ("ea_controller" if seen["odom"] and seen["reference"]
                         else "ea_estimator" if not seen["odom"] else "ea_reference")
                missing = ", ".join(f"{name}(step {k})" for name, ok in seen.items() if not ok)
                raise RuntimeError(f"ea_sim: timeout after {timeout:g} s at t = {k * self.dt:.3f} s waiting for "
                                   f"{missing}; suspect {blame}")
            if self.real_time:  # real time: the inputs are polled (ea_ros.node_support.FlightNode.poll)
                if not self.poll():
                    time.sleep(self.real_time_poll_s)
                spin(executor, 0.0)
            else:
                spin(executor, 0.05)

    def _fly_lockstep(self, executor: Any) -> tuple[int, str]:
        for k in range(self.steps):
            self._publish_step(k)
            if k % self.period == 0:
                self._wait_control_inputs(executor, k)
                self.u_cmd[:] = self.cmds.pop(k)
                self.cmd_arrival.pop(k, None)
                self.control_steps += 1
                estimate, reference = self.odom_position.pop(k), self.reference_position.pop(k)
                flown = self.sim.x[0:3] if self.flies_on_truth else estimate
                reason = "" if self.floor else self.sim.stop_reason(k, flown, reference)
                if reason:
                    return k + 1, reason
            if not self.floor:
                self.sim.advance(self.u_cmd)
            self._report_progress(k)
        return self.steps, ""

    def _fly_real_time(self, executor: Any) -> tuple[int, str]:
        dt, period = self.dt, self.period
        self.latency = CommandLatency(self.steps // period + 1, period * dt)
        # Step 0 in lockstep: the wall clock starts once its command is in, i.e. once every node of the
        # critical path has loaded its compiled kernels and answered once (from a cold start the first
        # second would otherwise be late: measured 75 of the first 100 control steps).
        self._publish_step(0)
        self._wait_control_inputs(executor, 0)
        self.control_steps += 1
        start = time.monotonic()
        self._start = start  # t_k is due at start + k dt
        self.latency.instant(0, start)
        newest = self._apply_newest_command(-1)
        reason = self._stop_reason_real_time(0)
        if reason:
            return 1, reason
        self._report_progress(0)
        for k in range(1, self.steps):
            due = start + k * dt
            # Wait for the step polling the inputs (commands, estimates, references) directly, every message of
            # a backlog at once; a command acts from the first step after it is taken. The executor (parameter
            # services) is served every FLUSH_STEPS steps.
            while (wait := due - time.monotonic()) > 0.0:
                self.poll()  # a command's arrival is timed within one poll period
                time.sleep(min(wait, self.real_time_poll_s))
            self.poll()
            if k % FLUSH_STEPS == 0:
                spin(executor, 0.0)  # its inputs are polled: the executor holds only services
            newest = self._apply_newest_command(newest)
            reason = self._stop_reason_real_time(k)
            if reason:
                return k, reason
            if not self.floor:
                self.sim.advance(self.u_cmd)  # t_{k-1} -> t_k under the newest command by now
            self._publish_step(k)
            if k % period == 0:
                self.latency.instant(k, due)
                self.control_steps += 1
            self._report_progress(k)
        deadline = time.monotonic() + period * dt
        while self.newest_cmd < (self.steps - 1) // period * period and time.monotonic() < deadline:
            spin(executor, 0.005)  # the last control instant may still answer
            newest = self._apply_newest_command(newest)
        return self.steps, ""

    def _apply_newest_command(self, newest: int) -> int:
        """Real time: hold the newest command received (zero-order hold); account every arrival's latency."""
        for j in sorted(self.cmds):
            self.latency.command(j, self.cmd_arrival.pop(j))
            if j > newest:
                newest = j
                self.newest_cmd = j
                self.u_cmd[:] = self.cmds[j]
            del self.cmds[j]
        return newest

    def _stop_reason_real_time(self, k: int) -> str:
        """The stop test on the newest estimate and reference received (never waits)."""
        if self.floor or not self.reference_position:
            return ""
        reference_step = max(j for j in self.reference_position if j <= k) if any(
            j <= k for j in self.reference_position) else None
        if reference_step is None:
            return ""
        odom_steps = [j for j in self.odom_position if j <= k]
        estimate = self.odom_position[max(odom_steps)] if odom_steps else self.sim.x[0:3]
        reason = self.sim.stop_reason(k, estimate, self.reference_position[reference_step])
        for buffer in (self.odom_position, self.reference_position):
            for j in [j for j in buffer if j < k - 2 * self.period]:
                del buffer[j]
        if reason:
            late = self.latency.summary(time.monotonic()).late_steps
            reason += f" (real time: {late} of {self.control_steps} control steps late)"
        return reason

    def _real_time_summary(self) -> LatencySummary:
        latency = getattr(self, "latency", None)
        if latency is None:  # lockstep (or before the flight): nothing is late
            return LatencySummary(self.control_steps, 0, 0, 0.0, 0.0)
        return latency.summary(time.monotonic())

    def _report_progress(self, k: int) -> None:
        now = time.monotonic()
        if now - getattr(self, "_last_report", 0.0) < 1.0:
            return
        self._last_report = now
        wall = now - getattr(self, "_flight_start", now)
        figures = self._real_time_summary()
        if self.real_time:
            self.get_logger().info(
                f"real time: t = {k * self.dt:.1f} s, {figures.late_steps} of {figures.control_steps} control steps "
                f"late, {figures.skipped_control_steps} skipped, command latency p99 {figures.p99_lag_s * 1e3:.1f} ms,"
                f" largest {figures.max_lag_s * 1e3:.1f} ms")
        if self._progress_file:
            tmp = self._progress_file + ".tmp"
            with open(tmp, "w") as handle:
                handle.write(format_progress(Progress(
                    k + 1, self.steps, wall, figures.late_steps, figures.max_lag_s, figures.skipped_control_steps,
                    figures.p99_lag_s, (k + 1) * self.dt)))
            os.replace(tmp, self._progress_file)

    def run(self, executor: Any) -> None:
        self.wait_for_subscribers(executor)
        mode = "real time" if self.real_time else "lockstep"
        self.get_logger().info(f"all subscribers matched; flying {self.steps} steps of {self.dt} s ({mode}"
                               f"{', floor mode' if self.floor else ''})")
        self._flight_start = time.monotonic()
        self._last_report = self._flight_start
        steps, reason = (self._fly_real_time if self.real_time else self._fly_lockstep)(executor)
        if reason:
            self.get_logger().warning(f"stopping: {reason}")
        stepping = time.monotonic() - self._flight_start
        if self.real_time:
            self.latency.finish(time.monotonic())
            if os.environ.get(LATENCY_FILE_ENV):
                self.latency.write_trace(os.environ[LATENCY_FILE_ENV])
        figures = self._real_time_summary()
        done = Manifest(steps=steps, counts=dict(self.published), reason=reason, late_steps=figures.late_steps,
                        control_steps=self.control_steps, max_lag_s=figures.max_lag_s, real_time=self.real_time,
                        skipped_control_steps=figures.skipped_control_steps, p99_lag_s=figures.p99_lag_s)
        self.send(SIM_STEP, encode_manifest(done, self.dt))
        self._report_progress(steps - 1)
        sim_s = steps * self.dt
        late = (f"; real time: {figures.late_steps} of {figures.control_steps} control steps late, "
                f"{figures.skipped_control_steps} skipped, command latency p99 {figures.p99_lag_s * 1e3:.1f} ms, "
                f"largest {figures.max_lag_s * 1e3:.1f} ms" if self.real_time else "")
        self.finish(executor, f"done: {steps} steps, {sim_s:g} s simulated in {stepping:.2f} s wall "
                    f"({stepping / sim_s if sim_s else 0.0:.2f} s wall per simulated s){late}; {self.guard.summary()}")


_EMPTY = np.zeros(0)


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_sim sim_node``)."""
    return spin_node(SimNode, "ea_sim", args)


if __name__ == "__main__":
    sys.exit(main())
