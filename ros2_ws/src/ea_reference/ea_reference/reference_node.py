"""ea_reference: publishes reference(t_k) for every control instant k (wraps ea_reference.reference.SetpointTable).

A reference is a plan, so the node publishes it ahead of the simulation clock: reference(t_k) goes out once
clock(t_{k - LOOKAHEAD control periods}) did (the first window before the flight starts), which keeps it off
the graph's critical path. The message carries position, attitude, world velocity and acceleration, body
rates and angular acceleration (SETPOINT_* layout of ea_model.reference_state); the controller derives
everything else from it. The node ends at the sim's done manifest (ea_ros.lockstep).
"""

from __future__ import annotations

import sys

from ea_model.config import field_specs, from_params
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.timing import ControlLoop
from ea_ros.lockstep import Need
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import restamp, stamp_of_step
from ea_ros.topics import CLOCK, REFERENCE
from rclpy.executors import Executor
from rosgraph_msgs.msg import Clock
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_reference.config import SECTIONS as REFERENCE_SECTIONS
from ea_reference.config import ReferenceConfig
from ea_reference.reference import SetpointTable, make_reference

LOOKAHEAD = 64
"""Control periods of reference published ahead of the simulation clock."""


class ReferenceNode(FlightNode):
    """reference(t_k) for every control instant, published LOOKAHEAD control periods ahead of the clock."""

    def __init__(self) -> None:
        extra = {"controller.period_steps": field_specs(ControlLoop, "controller.")["controller.period_steps"],
                 "sim.duration_s": field_specs(PlantConfig, "sim.")["sim.duration_s"]}
        super().__init__("ea_reference", {**MODEL_SECTIONS, **REFERENCE_SECTIONS}, extra)
        flat, src = self.flat, self.source
        vehicle = from_params(VehicleParams, flat, "vehicle.", src)
        self.setpoints = SetpointTable(make_reference(from_params(ReferenceConfig, flat, "reference.", src), vehicle),
                                       self.dt)
        self.period = from_params(ControlLoop, flat, "controller.", src).period_steps
        self.setpoints.at(0)  # load its kernels now, before the start-up gate, not between steps 0 and 1
        steps = round(from_params(PlantConfig, flat, "sim.", src).duration_s / self.dt)
        self.lead = LOOKAHEAD * self.period  # steps a reference goes out ahead of the clock
        self._template: bytes | None = None
        self.advertise(REFERENCE, MultiDOFJointTrajectory)
        self.clock = self.listen(CLOCK, Clock, None, watermark=True)
        self.follow(self._step, self._needs, end=steps, stride=self.period)

    def _needs(self, k: int) -> list[Need]:
        """reference(t_k) waits for clock(t_k - lead) (the first window needs no clock)."""
        return [(self.clock, k - self.lead)] if k > self.lead else []

    def _step(self, k: int, _last: int) -> str:
        """Publish reference(t_k)."""
        layout = self.layouts[REFERENCE.name]
        stamp = stamp_of_step(k, self.dt)
        if self.floor:
            if self._template is None:  # the first setpoint: a valid message
                self._template = layout.encode(0, self.setpoints.at(0))
            self.send(REFERENCE, restamp(self._template, stamp))
        else:
            self.send(REFERENCE, layout.encode(stamp, self.setpoints.at(k)))
        return ""

    def run(self, executor: Executor) -> None:
        """Fly (publish every reference until the done manifest), then the final log line."""
        self.serve(executor)
        self.finish(executor, f"done after {self.published[REFERENCE.name]} references")


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_reference reference_node``)."""
    return spin_node(ReferenceNode, "ea_reference", args)


if __name__ == "__main__":
    sys.exit(main())
