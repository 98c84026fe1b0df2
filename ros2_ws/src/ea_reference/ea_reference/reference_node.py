"""ea_reference: publishes /reference(t_k) for every /clock(t_k) of the sim.

/clock is subscribed with a RELIABLE KEEP_ALL QoS of its own (rclpy's sim-time subscription is
best-effort, depth 1, and may drop ticks). The message carries position, attitude quaternion,
world velocity / acceleration and body rates / angular acceleration (ea_model.ros_messages); the
controller rebuilds the ReferenceState with ea_model.reference_state.reference_from_setpoint.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import field_specs, from_params
from ea_model.node_support import (
    PROTOCOL_QOS,
    declare_config,
    declare_graph_parameters,
    finish,
    spin_node,
    wait_for_subscribers,
)
from ea_model.params import VehicleParams
from ea_model.reference_state import setpoint_quaternion
from ea_model.ros_messages import message_to_manifest, reference_to_message, step_of_stamp
from ea_model.settings import RunSettings
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_reference.config import ReferenceConfig
from ea_reference.reference import make_reference


def reference_parameter_specs() -> dict:
    specs = {}
    specs.update(field_specs(RunSettings, ""))
    specs.update(field_specs(VehicleParams, "vehicle."))
    specs.update(field_specs(ReferenceConfig, "reference."))
    return specs


class ReferenceNode(Node):
    def __init__(self) -> None:
        super().__init__("ea_reference", start_parameter_services=False)
        flat = declare_config(self, reference_parameter_specs())
        self.graph = declare_graph_parameters(self)
        src = "ea_reference parameters"
        self.dt = from_params(RunSettings, flat, "", src).dt
        self.vehicle = from_params(VehicleParams, flat, "vehicle.", src)
        self.reference = make_reference(from_params(ReferenceConfig, flat, "reference.", src), self.vehicle)
        self.pending: list[int] = []
        self.published = 0
        self.done_steps: int | None = None
        self.ready = False
        self.last_progress = time.monotonic()
        self.pubs = {"/reference": self.create_publisher(MultiDOFJointTrajectory, "/reference", PROTOCOL_QOS)}
        self.create_subscription(Clock, "/clock", self._on_clock, PROTOCOL_QOS)
        self.create_subscription(DiagnosticArray, "/sim/step", self._on_manifest, PROTOCOL_QOS)

    def _on_clock(self, msg: Clock) -> None:
        self.pending.append(step_of_stamp(msg.clock, self.dt))
        self._advance()

    def _on_manifest(self, msg: DiagnosticArray) -> None:
        manifest = message_to_manifest(msg)
        if manifest.done:
            self.done_steps = manifest.steps

    def _advance(self) -> None:
        if not self.ready:
            return
        for k in sorted(self.pending):
            ref = self.reference.at(k * self.dt, self.vehicle)
            self.pubs["/reference"].publish(reference_to_message(ref, setpoint_quaternion(ref), k, self.dt))
            self.published += 1
            self.last_progress = time.monotonic()
        self.pending.clear()

    def run(self, executor) -> None:
        wait_for_subscribers(self, executor, self.pubs, self.graph["expected_subscribers"],
                             self.graph["startup_timeout_s"])
        self.ready = True
        self._advance()
        self.last_progress = time.monotonic()
        timeout = self.graph["step_timeout_s"]
        while self.done_steps is None or self.published < self.done_steps:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - self.last_progress > timeout:
                raise RuntimeError(f"ea_reference: timeout after {timeout:g} s waiting for /clock "
                                   f"(published {self.published} references)")
        finish(self, executor, self.pubs, f"done after {self.published} references")


def main(args: list[str] | None = None) -> int:
    return spin_node(ReferenceNode, "ea_reference", args)


if __name__ == "__main__":
    sys.exit(main())
