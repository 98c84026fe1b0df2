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
time the node catches up instead of queueing: it takes every pending message, then computes a command
only for the newest (odom, reference) pair; the control steps behind it are skipped and counted.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import field_specs, from_params
from ea_model.mixer import WRENCH_SIZE
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.sensor_schedule import sensor_schedule
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.settings import InitialConditions
from ea_model.timing import StateSource
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import decode_manifest, stamp_of_step
from ea_ros.topics import CMD, CONTROLLER_DIAGNOSTICS, GROUND_TRUTH, IMU, ODOM, REFERENCE, SIM_STEP
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_controller.config import MODE_PARAMETER, SECTIONS, ControllerConfig, Mode, XdotSource
from ea_controller.diagnostics import encode_controller_diagnostics
from ea_controller.indi import Controller

MODES = tuple(mode.value for mode in Mode)


class ControllerNode(FlightNode):
    """INDI or EA-INDI (``controller.mode``, settable in flight): one cmd per (odom, reference) control step."""

    def __init__(self) -> None:
        extra = {**field_specs(PlantConfig, "sim."), **field_specs(SensorsConfig, "sensors.")}
        super().__init__("ea_controller", {**MODEL_SECTIONS, **SECTIONS}, extra)
        flat, src = self.flat, self.source
        self.config = from_params(ControllerConfig, flat, "controller.", src)
        plant = from_params(PlantConfig, flat, "sim.", src)
        self.steps = round(plant.duration_s / self.dt)
        self.sensor_based = self.config.xdot_source == XdotSource.SENSOR
        self.flies_on_truth = self.config.state_source == StateSource.TRUTH
        self.schedule = (sensor_schedule(from_params(SensorsConfig, flat, "sensors.", src), plant.faults, self.dt,
                                         self.steps + 1) if self.sensor_based else None)
        self.controller = Controller(self.dt, from_params(VehicleParams, flat, "vehicle.", src), self.config,
                                     from_params(InitialConditions, flat, "initial.", src))
        self.period = self.config.period_steps
        self.odom: dict[int, np.ndarray] = {}
        self.refs: dict[int, np.ndarray] = {}
        self.truth: dict[int, np.ndarray] = {}
        self.imu: dict[int, np.ndarray] = {}
        self.k = 0  # next control instant
        self.observed = 0  # next physics step whose imu sample the filter takes (sensor-based ẋ̂)
        self.done_steps: int | None = None
        self.switches: list[tuple[int, Mode]] = []  # (first step in the new mode, mode)
        self.skipped = 0  # real time: control steps not computed (a newer estimate had arrived)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.advertise(CMD, WrenchStamped)
        self.advertise(CONTROLLER_DIAGNOSTICS, DiagnosticArray)
        self.listen(ODOM, Odometry, "odometry", self._on_odom)
        self.listen(REFERENCE, MultiDOFJointTrajectory, "setpoint", self._on_reference)
        self.listen(SIM_STEP, DiagnosticArray, None, self._on_manifest)
        if self.sensor_based:
            self.listen(IMU, Imu, "imu", self._on_imu)
        if self.flies_on_truth:
            self.listen(GROUND_TRUTH, Odometry, "truth", self._on_truth)
        self._wrench = np.zeros(WRENCH_SIZE)
        self._templates: dict[str, bytes] = {}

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
            # Every control step < self.k is already published; step self.k is the first one in the new mode.
            sim_now = self.get_clock().now().nanoseconds * 1e-9
            self.get_logger().info(
                f"mode switch {self.controller.mode} -> {mode}: requested at sim time {sim_now:.3f} s, "
                f"effective from step {self.k} (t = {self.k * self.dt:.3f} s)")
            self.controller.mode = mode
            self.switches.append((self.k, mode))
        return SetParametersResult(successful=True)

    def _on_odom(self, k: int, values: np.ndarray) -> None:
        if k % self.period == 0 and self.guard.admit(ODOM.name, k, self.k, self.odom.__contains__,
                                                     self.period if not self.real_time else 10**9):
            self.odom[k] = values
            self.poke()

    def _on_reference(self, k: int, values: np.ndarray) -> None:
        if self.guard.admit(REFERENCE.name, k, self.k, self.refs.__contains__, 10**9):
            self.refs[k] = values
            self.poke()

    def _on_imu(self, k: int, values: np.ndarray) -> None:
        if self.guard.admit(IMU.name, k, self.observed, self.imu.__contains__, self.period if not self.real_time
                            else 10**9):
            self.imu[k] = values
            self.poke()

    def _on_truth(self, k: int, values: np.ndarray) -> None:
        if k % self.period == 0 and self.guard.admit(GROUND_TRUTH.name, k, self.k, self.truth.__contains__,
                                                     self.period if not self.real_time else 10**9):
            self.truth[k] = values
            self.poke()

    def _observe_until(self, k: int) -> bool:
        """Feed the filter every physics step up to and including k (False while a scheduled imu sample is missing)."""
        assert self.schedule is not None
        while self.observed <= k:
            j = self.observed
            expected = j < self.schedule.steps and "imu" in self.schedule.topics_on_time(j)
            if expected and j not in self.imu and not self.real_time:  # real time: a missing sample is held
                return False
            self.controller.observe(self.imu.pop(j, None))
            self.observed = j + 1
        return True

    def _on_manifest(self, _k: int, payload: Any) -> None:
        manifest = decode_manifest(payload)
        if manifest is not None:
            self.done_steps = manifest.steps

    def _advance(self) -> None:
        if not self.ready:
            return
        if self.real_time and self.odom:  # only the newest estimate counts: skip the control steps behind it
            newest = max(self.odom)
            for j in [j for j in self.odom if j < newest]:
                del self.odom[j]
            if newest > self.k:
                self.skipped += (newest - self.k) // self.period
                self.k = newest
            for j in [j for j in self.refs if j < self.k]:
                del self.refs[j]
        while self.k in self.odom and self.k in self.refs and (not self.flies_on_truth or self.k in self.truth):
            k = self.k
            if self.sensor_based and not self._observe_until(k):
                return
            odometry, setpoint = self.odom.pop(k), self.refs.pop(k)
            truth = self.truth.pop(k, None)
            stamp = stamp_of_step(k, self.dt)
            if self.floor:
                self.send(CMD, self._template(CMD.name, stamp))
                self.send(CONTROLLER_DIAGNOSTICS, self._template(CONTROLLER_DIAGNOSTICS.name, stamp))
            else:
                u_cmd = self.controller.step(odometry, setpoint, truth)
                self._wrench[2] = u_cmd[0]
                self._wrench[3:6] = u_cmd[1:4]
                self.send(CMD, self.layouts[CMD.name].encode(stamp, self._wrench))
                self.send(CONTROLLER_DIAGNOSTICS, encode_controller_diagnostics(stamp, self.controller.diagnostics))
            self.k = k + self.period
            self.last_progress = time.monotonic()

    def _template(self, name: str, stamp: int) -> bytes:
        if name == CMD.name:
            return self.layouts[CMD.name].encode(stamp, self._wrench)
        return encode_controller_diagnostics(stamp, self.controller.diagnostics)

    def finished(self) -> bool:
        """Every control step of the flight is published."""
        return self.done_steps is not None and self.k >= self.done_steps

    def missing(self) -> str:
        """What control step self.k still waits for."""
        inputs = [(ODOM.name, self.odom), (REFERENCE.name, self.refs)]
        if self.flies_on_truth:
            inputs.append((GROUND_TRUTH.name, self.truth))
        waiting = [f"{t}(step {self.k})" for t, buf in inputs if self.k not in buf]
        if self.sensor_based and self.observed <= self.k and self.observed not in self.imu:
            waiting.append(f"{IMU.name}(step {self.observed})")
        return ", ".join(waiting) or "sim/step (the done manifest)"

    def run(self, executor: Any) -> None:
        self.serve(executor, self.finished, self.missing)
        skipped = f"; real time: {self.skipped} control steps skipped" if self.real_time else ""
        self.finish(executor, f"done after {self.k // self.period} control steps{skipped}; {self.guard.summary()}")


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_controller controller_node``)."""
    return spin_node(ControllerNode, "ea_controller", args)


if __name__ == "__main__":
    sys.exit(main())
