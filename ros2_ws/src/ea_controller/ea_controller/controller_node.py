"""ea_controller: (EA-)INDI on /odom and /reference, matched by stamp; publishes /cmd(t_k).

cmd_k is computed when both /odom(t_k) and /reference(t_k) are present. The reference is rebuilt
with ea_model.reference_state.reference_from_setpoint (the ROS-free loop applies the same
projection). ``controller.mode`` may change in flight (parameter services, e.g. scripts/set_mode.py);
it applies at the next control step, i.e. the first step not yet published. Any other parameter
change and any mode outside MODES is refused with a reason. A switch is logged (→ /rosout) with
the sim time of the request and the first step it applies to; it also shows in /parameter_events
and in the per-step ``mode`` of the diagnostics.
Per-step diagnostics (det_corr, delta_norm, mode, saturated) go to /controller/diagnostics.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import from_params
from ea_model.params import VehicleParams
from ea_model.reference_state import reference_from_setpoint
from ea_model.settings import RunSettings
from ea_reference.config import ReferenceConfig
from ea_reference.reference import make_reference
from ea_ros.node_support import (
    PROTOCOL_QOS,
    LockstepNode,
    declare_config,
    declare_graph_parameters,
    finish,
    parameter_specs,
    spin_node,
)
from ea_ros.ros_messages import (
    controller_diagnostics_to_message,
    message_to_manifest,
    message_to_setpoint,
    odometry_to_state,
    odometry_twist_covariance,
    step_of_stamp,
    wrench_to_message,
)
from ea_ros.validation import MessageGuard
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_controller.config import MODES, controller_config_from_params, controller_field_specs
from ea_controller.indi import controller_init, controller_step
from ea_controller.virtual_input import lqr_gain

MODE_PARAMETER = "controller.mode"


def controller_parameter_specs() -> dict:
    return parameter_specs((RunSettings, ""), (VehicleParams, "vehicle."), controller_field_specs(),
                           (ReferenceConfig, "reference."))


class ControllerNode(LockstepNode):
    """INDI or EA-INDI (``controller.mode``, settable in flight): one /cmd per (/odom, /reference) step."""

    def __init__(self) -> None:
        super().__init__("ea_controller")
        flat = declare_config(self, controller_parameter_specs())
        self.graph = declare_graph_parameters(self)
        src = "ea_controller parameters"
        self.dt = from_params(RunSettings, flat, "", src).dt
        self.vehicle = from_params(VehicleParams, flat, "vehicle.", src)
        self.config = controller_config_from_params({k: v for k, v in flat.items() if k.startswith("controller.")},
                                                    src)
        self.gain = lqr_gain(self.config.lqr)
        ref0 = make_reference(from_params(ReferenceConfig, flat, "reference.", src)).at(0.0, self.vehicle)
        self.state = controller_init([ref0.thrust, 0.0, 0.0, 0.0], self.config.mode)
        self.switches: list[tuple[int, str]] = []  # (first step in the new mode, mode)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.odom: dict[int, Odometry] = {}
        self.refs: dict[int, MultiDOFJointTrajectory] = {}
        self.k = 0
        self.done_steps: int | None = None
        self.guard = MessageGuard(self.get_logger())
        self.guard.future_slack = self.graph["future_slack_steps"]
        self.pubs = {
            "/cmd": self.create_publisher(WrenchStamped, "/cmd", PROTOCOL_QOS),
            "/controller/diagnostics": self.create_publisher(DiagnosticArray, "/controller/diagnostics",
                                                             PROTOCOL_QOS),
        }
        self.create_subscription(Odometry, "/odom", self._on_odom, PROTOCOL_QOS)
        self.create_subscription(MultiDOFJointTrajectory, "/reference", self._on_reference, PROTOCOL_QOS)
        self.create_subscription(DiagnosticArray, "/sim/step", self._on_manifest, PROTOCOL_QOS)

    def _on_set_parameters(self, params) -> SetParametersResult:
        """Only ``controller.mode`` may change in flight, to one of MODES; it applies at the next step.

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
            mode = p.value
        if mode is not None and mode != self.config.mode:
            # Every step < self.k is already published; step self.k is the first one in the new mode.
            sim_now = self.get_clock().now().nanoseconds * 1e-9
            self.get_logger().info(
                f"mode switch {self.config.mode} -> {mode}: requested at sim time {sim_now:.3f} s, "
                f"effective from step {self.k} (t = {self.k * self.dt:.3f} s)")
            self.config = dataclasses.replace(self.config, mode=mode)
            self.switches.append((self.k, mode))
        return SetParametersResult(successful=True)

    def _k(self, msg) -> int:
        return step_of_stamp(msg.header.stamp, self.dt)

    def _on_odom(self, msg: Odometry) -> None:
        k = self.guard.admit("/odom", msg, self.dt, self.k, lambda j: j in self.odom)
        if k is not None:
            self.odom[k] = msg
            self._advance()

    def _on_reference(self, msg: MultiDOFJointTrajectory) -> None:
        k = self.guard.admit("/reference", msg, self.dt, self.k, lambda j: j in self.refs)
        if k is not None:
            self.refs[k] = msg
            self._advance()

    def _on_manifest(self, msg: DiagnosticArray) -> None:
        manifest = message_to_manifest(msg)
        if manifest.done:
            self.done_steps = manifest.steps

    def _advance(self) -> None:
        if not self.ready:
            return
        while self.k in self.odom and self.k in self.refs:
            k = self.k
            odom = self.odom.pop(k)
            sp = message_to_setpoint(self.refs.pop(k))
            ref = reference_from_setpoint(k * self.dt, sp.position, sp.quaternion, sp.velocity, sp.acceleration,
                                          sp.body_rates, sp.body_angular_acceleration, self.vehicle)
            u_cmd, self.state, diag = controller_step(
                self.state, odometry_to_state(odom), odometry_twist_covariance(odom), ref, self.config,
                self.vehicle, self.dt, self.gain)
            self.pubs["/cmd"].publish(wrench_to_message(u_cmd, k, self.dt))
            self.pubs["/controller/diagnostics"].publish(controller_diagnostics_to_message(
                diag.det_correlation, diag.awareness_norm, diag.mode, diag.saturated, k, self.dt))
            self.k = k + 1
            self.last_progress = time.monotonic()

    def missing(self) -> str:
        names = [t for t, buf in (("/odom", self.odom), ("/reference", self.refs)) if self.k not in buf]
        return ", ".join(f"{t}(step {self.k})" for t in names)

    def run(self, executor) -> None:
        self.serve(executor, lambda: self.done_steps is not None and self.k >= self.done_steps, self.missing)
        finish(self, executor, self.pubs, f"done after {self.k} steps; {self.guard.summary()}")


def main(args: list[str] | None = None) -> int:
    return spin_node(ControllerNode, "ea_controller", args)


if __name__ == "__main__":
    sys.exit(main())
