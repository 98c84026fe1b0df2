"""ea_reference: publishes /reference(t_k) for every /clock(t_k) of the sim.

/clock is subscribed with a RELIABLE KEEP_ALL QoS of its own (rclpy's sim-time subscription is
best-effort, depth 1, and may drop ticks). The message carries position, attitude quaternion,
world velocity / acceleration and body rates / angular acceleration (ea_ros.ros_messages); the
controller rebuilds the ReferenceState with ea_model.reference_state.reference_from_setpoint.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import from_params
from ea_model.params import VehicleParams
from ea_model.reference_state import setpoint_quaternion
from ea_model.settings import RunSettings
from ea_ros.node_support import (
    PROTOCOL_QOS,
    LockstepNode,
    declare_config,
    declare_graph_parameters,
    finish,
    parameter_specs,
    spin_node,
)
from ea_ros.ros_messages import message_to_manifest, reference_to_message, step_of_stamp
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_reference.config import ReferenceConfig
from ea_reference.reference import make_reference


def reference_parameter_specs() -> dict:
    return parameter_specs((RunSettings, ""), (VehicleParams, "vehicle."), (ReferenceConfig, "reference."))


class ReferenceNode(LockstepNode):
    """One /reference(t_k) per /clock(t_k) tick of the sim."""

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
        self.serve(executor, lambda: self.done_steps is not None and self.published >= self.done_steps,
                   lambda: f"/clock (published {self.published} references)")
        finish(self, executor, self.pubs, f"done after {self.published} references")


def main(args: list[str] | None = None) -> int:
    return spin_node(ReferenceNode, "ea_reference", args)


if __name__ == "__main__":
    sys.exit(main())
