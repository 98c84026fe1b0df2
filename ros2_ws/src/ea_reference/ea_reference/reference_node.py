"""ea_reference: publishes reference(t_k) for every control instant k (wraps ea_reference.reference.SetpointTable).

A reference is a plan, so the node publishes it ahead of the simulation clock: on every clock(t_k)
it makes sure the setpoints up to LOOKAHEAD control periods ahead are out (and the first window
before the flight starts), which keeps it off the graph's critical path. The message carries
position, attitude, world velocity and acceleration, body rates and angular acceleration
(SETPOINT_* layout of ea_model.reference_state); the controller derives everything else from it.
"""

from __future__ import annotations

import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import field_specs, from_params
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.timing import ControlLoop
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import decode_manifest, restamp, stamp_of_step
from ea_ros.topics import CLOCK, REFERENCE, SIM_STEP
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
        self.period = int(flat["controller.period_steps"])
        self.steps = round(float(flat["sim.duration_s"]) / self.dt)
        self.next_step = 0  # next control instant to publish
        self.clock_step = 0
        self.done_steps: int | None = None
        self.advertise(REFERENCE, MultiDOFJointTrajectory)
        self.listen(CLOCK, Clock, None, self._on_clock)
        self.listen(SIM_STEP, DiagnosticArray, None, self._on_manifest)
        self._template: bytes | None = None

    def _on_clock(self, k: int, _values: Any) -> None:
        self.clock_step = max(self.clock_step, k)
        self.poke()

    def _on_manifest(self, _k: int, payload: Any) -> None:
        manifest = decode_manifest(payload)
        if manifest is not None:
            self.done_steps = manifest.steps

    def _advance(self) -> None:
        if not self.ready:
            return
        horizon = min(self.clock_step + LOOKAHEAD * self.period, self.steps - 1)
        layout = self.layouts[REFERENCE.name]
        while self.next_step <= horizon:
            k = self.next_step
            stamp = stamp_of_step(k, self.dt)
            if self.floor:
                if self._template is None:  # the first setpoint: a valid message
                    self._template = layout.encode(0, self.setpoints.at(0))
                self.send(REFERENCE, restamp(self._template, stamp))
            else:
                self.send(REFERENCE, layout.encode(stamp, self.setpoints.at(k)))
            self.next_step = k + self.period
        self.last_progress = time.monotonic()

    def finished(self) -> bool:
        """The flight is over (done manifest) and every reference up to its end is out."""
        return self.done_steps is not None and (self.next_step >= self.done_steps or self.next_step >= self.steps)

    def run(self, executor: Any) -> None:
        self.serve(executor, self.finished, lambda: f"clock (published {self.published[REFERENCE.name]} references)")
        self.finish(executor, f"done after {self.published[REFERENCE.name]} references")


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_reference reference_node``)."""
    return spin_node(ReferenceNode, "ea_reference", args)


if __name__ == "__main__":
    sys.exit(main())
