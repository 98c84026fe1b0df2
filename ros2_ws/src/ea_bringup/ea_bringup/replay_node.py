"""ea_replay: stands in for the sim in a replay graph: republishes a recording's samples (scripts/replay.py).

Step by step it sends ``clock`` and the recorded messages of ``topics`` as planned by
:func:`ea_bringup.replay.plan_replay`. Pacing (lockstep): step k is sent once ``odom`` of step
k - ``lookahead`` arrived (of the newest estimation instant at or before it when
``estimator.period_steps`` > 1). After the last estimate, a done manifest (``ea_ros.protocol``: the
recorded step count and stop reason, the counts of what the replay published); the node exits 0
once every subscriber acknowledged. It reads the graph's params and refuses a bag that lacks a
sample the sensor schedule expects.
"""

from __future__ import annotations

import dataclasses
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from ea_controller.config import ControllerConfig
from ea_estimator.config import EstimatorConfig
from ea_model.config import FieldSpecs, field_specs, from_params
from ea_model.plant_config import PlantConfig
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import RunSettings
from ea_ros.lockstep import Need
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import encode_manifest
from ea_ros.topics import CLOCK, CMD, IMU, ODOM, POSITION, SIM_STEP, VELOCITY, Topic
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import Executor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

from ea_bringup.replay import MAX_LOOKAHEAD, REPLAYABLE, flight_schedule, plan_replay, replay_topics

TOPIC_OF: dict[str, Topic] = {t.name: t for t in (CLOCK, IMU, POSITION, VELOCITY, CMD, SIM_STEP)}
MESSAGE_TYPES: dict[str, type] = {CLOCK.name: Clock, IMU.name: Imu, POSITION.name: PoseWithCovarianceStamped,
                                  VELOCITY.name: TwistWithCovarianceStamped, CMD.name: WrenchStamped,
                                  SIM_STEP.name: DiagnosticArray}


REPLAY_PARAMETERS: FieldSpecs = {
    "source_bag": ("", {"description": "the recorded bag directory to replay", "read_only": True}),
    "topics": (list(REPLAYABLE), {"description": "recorded topics to republish, of " + ", ".join(REPLAYABLE)
                                  + " (clock always; cmd required)", "read_only": True}),
    "lookahead": (1, {"description": "steps sent ahead of the newest odom (1: strict lockstep)", "minimum": 1,
                      "maximum": MAX_LOOKAHEAD, "read_only": True}),
}


class ReplayNode(FlightNode):
    """Stands in for the sim: republishes a recording's samples and commands in lockstep with odom."""

    def __init__(self) -> None:
        periods = {**{k: v for k, v in field_specs(ControllerConfig, "controller.").items()
                      if k == "controller.period_steps"},
                   **{k: v for k, v in field_specs(EstimatorConfig, "estimator.").items()
                      if k == "estimator.period_steps"}}
        super().__init__("ea_replay", {"": RunSettings, "sim.": PlantConfig, "sensors.": SensorsConfig},
                         {**periods, **REPLAY_PARAMETERS})
        flat, src = self.flat, self.source
        source_bag = self.parameter("source_bag", str)
        if not source_bag:
            raise RuntimeError("ea_replay: parameter source_bag is required")
        self.lookahead = self.parameter("lookahead", int)
        if not 1 <= self.lookahead <= MAX_LOOKAHEAD:
            raise RuntimeError(f"ea_replay: parameter lookahead = {self.lookahead}: allowed 1..{MAX_LOOKAHEAD}")
        self.estimation_period = self.parameter("estimator.period_steps", int)
        schedule = flight_schedule(from_params(SensorsConfig, flat, "sensors.", src),
                                   from_params(PlantConfig, flat, "sim.", src), self.dt)
        topics = replay_topics([str(topic) for topic in self.parameter("topics", list)])
        self.plan = plan_replay(source_bag, topics, dt=self.dt, schedule=schedule,
                                control_period=self.parameter("controller.period_steps", int))
        n = self.plan.step_count
        self.last_estimate = (n - 1) - (n - 1) % self.estimation_period if n else None
        self.advertise(CLOCK, Clock)
        for topic in topics:
            self.advertise(TOPIC_OF[topic], MESSAGE_TYPES[topic])
        self.advertise(SIM_STEP, DiagnosticArray)
        self.odom = self.listen(ODOM, Odometry, None, watermark=True)  # paced on arrival, whatever it holds
        done = dataclasses.replace(self.plan.manifest, counts=dict(self.plan.counts), late_steps=0, max_lag_s=0.0,
                                   real_time=False)
        self.done_payload = encode_manifest(done, self.dt)
        self.topics = topics
        # steps 0 .. len - 1 send the recorded steps, the last one the done manifest
        self.follow(self._step, self._needs, end=len(self.plan.steps) + 1, follows_manifest=False)

    def _gate(self, k: int) -> int | None:
        """The odom step that must have arrived before step k is sent (None: none); after the last step, before the
        done manifest: the last estimate."""
        if k >= len(self.plan.steps):
            return self.last_estimate
        j = k - self.lookahead
        if j < 0:
            return None
        return j - j % self.estimation_period

    def _needs(self, k: int) -> list[Need]:
        gate = self._gate(k)
        return [] if gate is None else [(self.odom, gate)]

    def _step(self, k: int, _last: int) -> str:
        """Send the recorded messages of step k (after the last step: the done manifest)."""
        if k < len(self.plan.steps):
            for topic, payload in self.plan.steps[k]:
                self.send(TOPIC_OF[topic], payload)
        else:
            self.send(SIM_STEP, self.done_payload)
        return ""

    def run(self, executor: Executor) -> None:
        """Replay every step and the done manifest, then the final log line."""
        if self.real_time:
            raise RuntimeError("ea_replay: a replay runs in lockstep only (real_time:=false)")
        start = time.monotonic()
        self.get_logger().info(f"replaying {self.plan.step_count} steps of clock, {', '.join(self.topics)}")
        self.serve(executor)
        self.finish(executor, f"done: {self.plan.step_count} steps replayed in {time.monotonic() - start:.2f} s "
                    f"({', '.join(f'{t}={n}' for t, n in self.plan.counts.items())}); odom received "
                    f"{self.guard.accepted[ODOM.name]}")


def main(args: list[str] | None = None) -> int:
    """Entry point (``python -m ea_bringup.replay_node``, started by scripts/replay.py through run_graph)."""
    return spin_node(ReplayNode, "ea_replay", args)


if __name__ == "__main__":
    sys.exit(main())
