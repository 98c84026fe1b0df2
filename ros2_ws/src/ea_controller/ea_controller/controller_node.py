"""ea_controller: (EA-)INDI on odom and reference, matched by stamp (wraps ea_controller.indi.Controller).

cmd(t_k) is computed at each control instant k once odom(t_k) and reference(t_k) are both in (and
sim/ground_truth(t_k) with controller.state_source = truth), and published with controller/diagnostics
(det Σ̄, ‖Δ(η)‖, mode, saturation, Σ̄ block statistics, EA's command change per channel).
``controller.mode`` may change in flight (parameter services, e.g. scripts/set_mode.py); it applies at
the next control step, i.e. the first one not yet published. Any other parameter change and any mode
outside baseline | ea is refused with a reason. A switch is logged (→ /rosout) with the sim time of the
request and the first step it applies to; it also shows in /parameter_events and in the per-step ``mode``
of the diagnostics. With a sensor-based ẋ̂ (controller.xdot_source = sensor) the node also takes every
imu message and feeds the controller's low-pass filter step by step, in stamp order, before each control
step (which samples a step holds comes from the shared sensor schedule, as in the estimator). In real
time (ea_ros.lockstep, catch-up NEWEST) the node computes a command only for its newest complete (odom,
reference) pair; the control steps behind it are skipped and counted; an imu sample not in by then is not
waited for.
"""

from __future__ import annotations

import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import field_specs, from_params
from ea_model.mixer import WRENCH_SIZE, WRENCH_THRUST, WRENCH_TORQUE
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.sensor_schedule import sensor_schedule
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.settings import InitialConditions
from ea_model.timing import StateSource
from ea_ros.lockstep import CatchUp, Need, Policy
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import stamp_of_step
from ea_ros.topics import CMD, CONTROLLER_DIAGNOSTICS, GROUND_TRUTH, IMU, ODOM, REFERENCE
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import Executor
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_controller.config import MODE_PARAMETER, SECTIONS, ControllerConfig, Mode, XdotSource
from ea_controller.diagnostics import encode_controller_diagnostics
from ea_controller.laws import make_controller

MODES = tuple(mode.value for mode in Mode)


class ControllerNode(FlightNode):
    """INDI or EA-INDI (``controller.mode``, settable in flight): one cmd per (odom, reference) control step."""

    def __init__(self) -> None:
        extra = {**field_specs(PlantConfig, "sim."), **field_specs(SensorsConfig, "sensors.")}
        super().__init__("ea_controller", {**MODEL_SECTIONS, **SECTIONS}, extra)
        flat, src = self.flat, self.source
        self.config = from_params(ControllerConfig, flat, "controller.", src)
        plant = from_params(PlantConfig, flat, "sim.", src)
        steps = round(plant.duration_s / self.dt)
        self.period = self.config.period_steps
        self.schedule = (sensor_schedule(from_params(SensorsConfig, flat, "sensors.", src), plant.faults, self.dt,
                                         steps + 1) if self.config.xdot_source == XdotSource.SENSOR else None)
        self.controller = make_controller(self.dt, from_params(VehicleParams, flat, "vehicle.", src), self.config,
                                          from_params(InitialConditions, flat, "initial.", src))
        self.observed = 0  # next physics step whose imu sample the filter takes (sensor-based ẋ̂)
        self.switches: list[tuple[int, Mode]] = []  # (first step in the new mode, mode)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._wrench = np.zeros(WRENCH_SIZE)
        self.advertise(CMD, WrenchStamped)
        self.advertise(CONTROLLER_DIAGNOSTICS, DiagnosticArray)
        # lockstep: nothing arrives more than a control period ahead of the step it belongs to
        self.odom = self.listen(ODOM, Odometry, "odometry", slack=self.period, every=self.period)
        self.refs = self.listen(REFERENCE, MultiDOFJointTrajectory, "setpoint")
        self.imu = (self.listen(IMU, Imu, "imu", slack=self.period, policy=Policy.HELD)
                    if self.schedule is not None else None)
        self.truth = (self.listen(GROUND_TRUTH, Odometry, "truth", slack=self.period, every=self.period)
                      if self.config.state_source == StateSource.TRUTH else None)
        self.follow(self._step, self._needs, end=steps, stride=self.period, catch_up=CatchUp.NEWEST)

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Only ``controller.mode`` may change in flight, to one of baseline | ea; it applies at the next step.

        rclpy refuses read-only parameters before this callback runs; this also refuses the writable
        ones rclpy declares itself (use_sim_time). The whole request is atomic: one refusal, no change.
        """
        mode = None
        for p in params:
            if p.name != MODE_PARAMETER:
                return SetParametersResult(successful=False, reason=(
                    f"ea_controller: only {MODE_PARAMETER} may change in flight; '{p.name}' is fixed for the run"))
            if not isinstance(p.value, str) or p.value not in MODES:
                return SetParametersResult(successful=False, reason=(
                    f"ea_controller: invalid {MODE_PARAMETER} {p.value!r}; allowed values: {', '.join(MODES)}"))
            mode = Mode(p.value)
        if mode is not None and mode != self.controller.mode:
            # Every control step before the protocol's next one is already published: that one is the first
            # in the new mode.
            k = self.lockstep.k
            sim_now = self.get_clock().now().nanoseconds * 1e-9
            self.get_logger().info(
                f"mode switch {self.controller.mode} -> {mode}: requested at sim time {sim_now:.3f} s, "
                f"effective from step {k} (t = {k * self.dt:.3f} s)")
            self.controller.mode = mode
            self.switches.append((k, mode))
        return SetParametersResult(successful=True)

    def _needs(self, k: int) -> list[Need]:
        """Control step k: odom(t_k), reference(t_k), the ground truth of t_k when flying on it, and every imu
        sample the sensor schedule stamps up to t_k not yet fed to the filter (sensor-based ẋ̂)."""
        needs: list[Need] = [(self.odom, k), (self.refs, k)]
        if self.truth is not None:
            needs.append((self.truth, k))
        if self.imu is not None and self.schedule is not None:
            schedule = self.schedule
            needs += [(self.imu, j) for j in range(self.observed, min(k + 1, schedule.steps))
                      if IMU.name in schedule.topics_on_time(j)]
        return needs

    def _step(self, k: int, _last: int) -> str:
        """Control step k: feed the ẋ̂ filter every physics step up to t_k, then command and publish cmd(t_k)."""
        if self.imu is not None:
            for j in range(self.observed, k + 1):
                self.controller.observe(self.imu.take_optional(j))  # real time: a sample not in is held
            self.observed = k + 1
        odometry, setpoint = self.odom.take(k), self.refs.take(k)
        truth = self.truth.take(k) if self.truth is not None else None
        stamp = stamp_of_step(k, self.dt)
        if not self.floor:  # floor mode: the same messages (the initial command, its diagnostics), no computation
            u_cmd = self.controller.step(odometry, setpoint, truth)
            self._wrench[WRENCH_THRUST] = u_cmd[0]
            self._wrench[WRENCH_TORQUE] = u_cmd[1:]
        self.send(CMD, self.layouts[CMD.name].encode(stamp, self._wrench))
        self.send(CONTROLLER_DIAGNOSTICS, encode_controller_diagnostics(stamp, self.controller.diagnostics))
        return ""

    def run(self, executor: Executor) -> None:
        """Fly (every control step until the done manifest), then the final log line."""
        self.serve(executor)
        skipped = f"; real time: {self.lockstep.skipped} control steps skipped" if self.real_time else ""
        self.finish(executor, f"done after {self.lockstep.k // self.period} control steps{skipped}; "
                    f"{self.guard.summary()}")


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_controller controller_node``)."""
    return spin_node(ControllerNode, "ea_controller", args)


if __name__ == "__main__":
    sys.exit(main())
