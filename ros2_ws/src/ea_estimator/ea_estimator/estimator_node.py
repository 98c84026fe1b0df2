"""ea_estimator: the estimator node (the filter estimator.kind asks for, ea_estimator.kinds), sequenced by stamps.

Step k: once every sample the shared sensor schedule says is stamped t_k (ea_model.sensor_schedule: rates,
outages, faults) has arrived — and, after a control instant j = k - 1, cmd(t_j) — the filter is predicted
to t_k with the command held over step k - 1 (cmd(t_j) of the last control instant j < k) and the samples
are fused; every estimator.period_steps steps odom(t_k) is published (pose covariance over position and
world-axes attitude, full 6x6 twist covariance). Real time (ea_ros.lockstep, catch-up BATCH) never waits
for a command (the newest one in is held) and catches up instead of queueing: every step whose samples are
all in when the node wakes is fused in one batch (one kernel call, ea_estimator.catch_up) and only the
newest estimation step of the batch publishes its odom (nobody needs an older estimate in real time; the
recorder records what was published); a sample the KEEP_LAST queue lost is counted, not waited for.
Lockstep runs the same batch, one step at a time. A sample stamped before the current step (a
sensor_delay fault) is counted stale, not fused. The node ends after the done manifest on sim/step.
"""

from __future__ import annotations

import sys

import numpy as np
from ea_model.config import field_specs, from_params
from ea_model.mixer import WRENCH_THRUST, WRENCH_TORQUE
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.sensor_schedule import sensor_schedule
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.settings import InitialConditions
from ea_model.timing import ControlLoop
from ea_ros.lockstep import CatchUp, Need, Policy, StaleHandler, StampedInput
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import restamp, stamp_of_step
from ea_ros.topics import CMD, IMU, ODOM, POSITION, VELOCITY, Topic
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import Executor
from sensor_msgs.msg import Imu

from ea_estimator.catch_up import StepBatch
from ea_estimator.config import SECTIONS as ESTIMATOR_SECTIONS
from ea_estimator.config import EstimatorConfig
from ea_estimator.kinds import make_estimator

#: The sensor inputs: topic, message type, validation kind.
SENSORS: tuple[tuple[Topic, type, str], ...] = ((IMU, Imu, "imu"), (POSITION, PoseWithCovarianceStamped, "position"),
                                                (VELOCITY, TwistWithCovarianceStamped, "velocity"))


class EstimatorNode(FlightNode):
    """EKF over imu, position, velocity and cmd; one odom per estimation period."""

    def __init__(self) -> None:
        extra = {**field_specs(PlantConfig, "sim."), **field_specs(SensorsConfig, "sensors."),
                 "controller.period_steps": field_specs(ControlLoop, "controller.")["controller.period_steps"]}
        super().__init__("ea_estimator", {**MODEL_SECTIONS, **ESTIMATOR_SECTIONS}, extra)
        flat, src = self.flat, self.source
        self.config = from_params(EstimatorConfig, flat, "estimator.", src)
        plant = from_params(PlantConfig, flat, "sim.", src)
        steps = round(plant.duration_s / self.dt)
        self.schedule = sensor_schedule(from_params(SensorsConfig, flat, "sensors.", src), plant.faults, self.dt,
                                        steps + 1)
        self.estimator = make_estimator(self.dt, from_params(VehicleParams, flat, "vehicle.", src), self.config,
                                        from_params(InitialConditions, flat, "initial.", src))
        self.control_period = from_params(ControlLoop, flat, "controller.", src).period_steps
        self.estimation_period = self.config.period_steps
        self.u_cmd = np.array(self.estimator.u_act, dtype=float)  # the command held over the step being fused
        self.batch = StepBatch(self.estimator)
        self.skipped_odom = 0  # real time: estimation steps fused in a batch without their own odom
        self._template: bytes | None = None
        self.advertise(ODOM, Odometry)
        # lockstep: the sim runs at most one control period ahead of the filter
        self.sensors: dict[str, StampedInput] = {
            topic.name: self.listen(topic, message_type, kind, slack=self.control_period, policy=Policy.LOSSY,
                                    stale=self._stale_sample(topic.name))
            for topic, message_type, kind in SENSORS}
        self.cmd = self.listen(CMD, WrenchStamped, "wrench", slack=self.control_period, policy=Policy.HELD)
        self.follow(self._step, self._needs, end=steps, catch_up=CatchUp.BATCH)

    def _stale_sample(self, topic: str) -> StaleHandler:
        """A sample stamped before the step being fused (a delayed sensor): counted stale, not fused."""
        def count(_k: int, values: np.ndarray) -> None:
            self.estimator.count_stale(topic, values)
        return count

    def _needs(self, k: int) -> list[Need]:
        """Step k: cmd(t_{k-1}) after a control instant k - 1, then every sample the schedule stamps t_k."""
        needs: list[Need] = [(self.cmd, k - 1)] if k >= 1 and (k - 1) % self.control_period == 0 else []
        if k < self.schedule.steps:
            needs += [(self.sensors[topic], k) for topic in self.schedule.topics_on_time(k)]
        return needs

    def _step(self, k: int, last: int) -> str:
        """Fuse step k into the batch (predicted from t_{k-1} first); at the newest estimation step of the batch
        (in lockstep: every estimation step) run the batch and publish odom(t_k)."""
        command = None
        if k >= 1:  # the filter is at t_{k-1}: predict with the command held over step k - 1
            arrived = self.cmd.take_upto(k - 1)  # lockstep: cmd(t_{k-1}) at a control instant; real time: any
            if arrived:
                newest = arrived[-1].values
                self.u_cmd[:] = np.r_[newest[WRENCH_THRUST], newest[WRENCH_TORQUE]]
            command = self.u_cmd
        imu, position, velocity = (self.sensors[topic.name].take_optional(k) for topic, _, _ in SENSORS)
        if not self.floor:  # floor mode: the same messages (the initial estimate), no filtering
            self.batch.add(command, imu, position, velocity)
        publish = last - last % self.estimation_period  # the newest estimation step of the batch
        if k == publish:
            self.batch.run()
            self._publish_odom(k)
        elif k % self.estimation_period == 0:
            self.skipped_odom += 1
        if k == last:
            self.batch.run()
        return ""

    def _publish_odom(self, k: int) -> None:
        stamp = stamp_of_step(k, self.dt)
        if self.floor:
            if self._template is None:  # the initial estimate: a valid message
                self._template = self.layouts[ODOM.name].encode(0, self.estimator.odometry())
            self.send(ODOM, restamp(self._template, stamp))
        else:
            self.send(ODOM, self.layouts[ODOM.name].encode(stamp, self.estimator.odometry()))

    def run(self, executor: Executor) -> None:
        """Fly (every step until the done manifest), then the final log line."""
        self.serve(executor)
        lockstep = self.lockstep
        counts = " ".join(f"{n}={c['accepted']}/{c['rejected']}/{c['stale']}"
                          for n, c in self.estimator.counters.items())
        catch_up = (f"; real time: {lockstep.batches} batches in {self.batch.kernel_calls} kernel calls, largest "
                    f"{lockstep.largest_batch} steps, {self.skipped_odom} estimation steps without their own odom, "
                    f"{lockstep.lost} samples lost"
                    if self.real_time else "")
        self.finish(executor, f"done after {lockstep.k} steps; gate accepted/rejected/stale: {counts}; "
                    f"{self.guard.summary()}{catch_up}")


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_estimator estimator_node``)."""
    return spin_node(EstimatorNode, "ea_estimator", args)


if __name__ == "__main__":
    sys.exit(main())
