"""ea_estimator: the EKF node (wraps ea_estimator.ekf.Estimator), sequenced by stamps, not arrival order.

Step k: once the filter has been predicted to t_k and every sample the shared sensor schedule says
is stamped t_k (ea_model.sensor_schedule: rates, outages, faults) has arrived, the samples are fused
and, every estimator.period_steps steps, odom(t_k) is published (pose covariance over position and
world-axes attitude, full 6x6 twist covariance). Prediction to t_{k+1} uses the command held over
step k: cmd(t_j) of the last control instant j <= k, which in lockstep it waits for at control
instants; in real time it never waits and uses the newest command it has. Real time also catches up
instead of queueing: every step whose samples are all in when the node wakes is fused in one batch (one
kernel call, ea_estimator.catch_up) and only the newest estimation step of the batch publishes its odom
(nobody needs an older estimate in real time; the recorder records what was published). A sample stamped before
the current step (a sensor_delay fault) is counted stale, not fused. The node ends after the done
manifest on sim/step.
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import field_specs, from_params
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.sensor_schedule import sensor_schedule
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import SECTIONS as MODEL_SECTIONS
from ea_model.settings import InitialConditions
from ea_model.timing import ControlLoop
from ea_ros.node_support import FlightNode, spin_node
from ea_ros.protocol import decode_manifest, restamp, stamp_of_step
from ea_ros.topics import CMD, IMU, ODOM, POSITION, SIM_STEP, VELOCITY
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu

from ea_estimator.catch_up import StepBatch
from ea_estimator.config import SECTIONS as ESTIMATOR_SECTIONS
from ea_estimator.config import EstimatorConfig
from ea_estimator.ekf import Estimator

SENSOR_TOPICS = {IMU.name: IMU, POSITION.name: POSITION, VELOCITY.name: VELOCITY}
VALIDATION_KIND = {IMU.name: "imu", POSITION.name: "position", VELOCITY.name: "velocity"}


class EstimatorNode(FlightNode):
    """EKF over imu, position, velocity and cmd; one odom per estimation period."""

    def __init__(self) -> None:
        extra = {**field_specs(PlantConfig, "sim."), **field_specs(SensorsConfig, "sensors."),
                 "controller.period_steps": field_specs(ControlLoop, "controller.")["controller.period_steps"]}
        super().__init__("ea_estimator", {**MODEL_SECTIONS, **ESTIMATOR_SECTIONS}, extra)
        flat, src = self.flat, self.source
        self.config = from_params(EstimatorConfig, flat, "estimator.", src)
        plant = from_params(PlantConfig, flat, "sim.", src)
        self.steps = round(plant.duration_s / self.dt)
        self.schedule = sensor_schedule(from_params(SensorsConfig, flat, "sensors.", src), plant.faults, self.dt,
                                        self.steps + 1)
        self.estimator = Estimator(self.dt, from_params(VehicleParams, flat, "vehicle.", src), self.config,
                                   from_params(InitialConditions, flat, "initial.", src))
        self.control_period = int(flat["controller.period_steps"])
        self.estimation_period = self.config.period_steps
        self.u_cmd = np.array(self.estimator.u_act, dtype=float)
        self.k = 0  # next step to fuse
        self.predicted = True  # the filter is at t_k
        self.samples: dict[tuple[int, str], np.ndarray] = {}
        self.cmds: dict[int, np.ndarray] = {}
        self.applied_cmd_step = -1
        self.done_steps: int | None = None
        self.advertise(ODOM, Odometry)
        for name, topic in SENSOR_TOPICS.items():
            message_type = {IMU.name: Imu, POSITION.name: PoseWithCovarianceStamped,
                            VELOCITY.name: TwistWithCovarianceStamped}[name]
            self.listen(topic, message_type, VALIDATION_KIND[name], functools.partial(self._on_sample, name))
        self.listen(CMD, WrenchStamped, "wrench", self._on_cmd)
        self.listen(SIM_STEP, DiagnosticArray, None, self._on_manifest)
        self._template: bytes | None = None
        self.batch = StepBatch(self.estimator)
        self.largest_batch = 0  # real time: most steps fused in one batch
        self.newest_sample: dict[str, int] = {}  # newest stamp step received per sensor topic
        self.lost_samples = 0  # real time: scheduled samples that never arrived (fused without them)
        self.skipped_odom = 0  # real time: estimation steps fused in a batch without their own odom

    def _on_manifest(self, _k: int, payload: Any) -> None:
        manifest = decode_manifest(payload)
        if manifest is not None:
            self.done_steps = manifest.steps
            self.poke()

    def _on_sample(self, topic: str, k: int, values: np.ndarray) -> None:
        # lockstep: the sim runs at most one control period ahead of the filter
        slack = self.steps if self.real_time else self.control_period
        if not self.guard.admit(topic, k, self.k, lambda j: (j, topic) in self.samples, slack, stale_ok=True):
            return
        if k < self.k:  # already fused: a late (delayed) sample is stale, counted, not fused
            self.estimator.count_stale(topic, values)
            return
        self.samples[(k, topic)] = values
        self.newest_sample[topic] = max(self.newest_sample.get(topic, -1), k)
        self.poke()

    def _on_cmd(self, k: int, values: np.ndarray) -> None:
        # lockstep: cmd(t_j) is needed once the filter fused step j; real time: any command newer than the held one
        current = (self.applied_cmd_step + 1 if self.real_time else self.k - 1 if not self.predicted else self.k)
        slack = self.steps if self.real_time else self.control_period
        if self.guard.admit(CMD.name, k, current, self.cmds.__contains__, slack):
            self.cmds[k] = np.array([values[2], values[3], values[4], values[5]])
            self.poke()

    def _command_for(self, k: int) -> bool:
        """Set u_cmd to the command held over step k; False (lockstep) while cmd(t_k) has not arrived."""
        if not self.real_time:
            if k % self.control_period == 0:
                if k not in self.cmds:
                    return False
                self.u_cmd[:] = self.cmds.pop(k)
                self.applied_cmd_step = k
            return True
        arrived = [j for j in self.cmds if j <= k]
        if arrived:
            newest = max(arrived)
            self.u_cmd[:] = self.cmds[newest]
            self.applied_cmd_step = newest
            for j in arrived:
                del self.cmds[j]
        return True

    def _complete_until(self) -> int:
        """The last step from self.k on whose scheduled samples have all arrived (self.k - 1: none)."""
        k = self.k
        while self.done_steps is None or k < self.done_steps:
            topics = self.schedule.topics_on_time(k) if k < self.schedule.steps else ()
            # a missing sample older than the newest of its topic never comes (each topic arrives in order; a
            # reader far behind loses the oldest of a KEEP_LAST queue): fuse the step without it, counted
            if any((k, t) not in self.samples and self.newest_sample.get(t, -1) <= k for t in topics):
                break
            self.lost_samples += sum(1 for t in topics if (k, t) not in self.samples)
            k += 1
        return k - 1

    def _advance_real_time(self) -> None:
        """Real time: every complete step in one batch; odom only for the newest estimation step of it."""
        last = self._complete_until()
        if last < self.k:
            return
        publish = last - last % self.estimation_period  # the newest step of the batch that publishes
        self.largest_batch = max(self.largest_batch, last + 1 - self.k)
        if publish >= self.k:  # estimation steps in [self.k, publish]; only the newest gets its odom
            self.skipped_odom += publish // self.estimation_period - (self.k - 1) // self.estimation_period - 1
        for k in range(self.k, last + 1):
            command = None
            if not self.predicted:
                self._command_for(k - 1)
                command = self.u_cmd
            imu = self.samples.pop((k, IMU.name), None)
            position = self.samples.pop((k, POSITION.name), None)
            velocity = self.samples.pop((k, VELOCITY.name), None)
            if not self.floor:
                self.batch.add(command, imu, position, velocity)
            self.k, self.predicted = k + 1, False
            if k == publish:
                self.batch.run()
                stamp = stamp_of_step(k, self.dt)
                if self.floor:
                    if self._template is None:
                        self._template = self.layouts[ODOM.name].encode(0, self.estimator.odometry())
                    self.send(ODOM, restamp(self._template, stamp))
                else:
                    self.send(ODOM, self.layouts[ODOM.name].encode(stamp, self.estimator.odometry()))
        self.batch.run()
        self.last_progress = time.monotonic()

    def _advance(self) -> None:
        if not self.ready:
            return
        if self.real_time:
            self._advance_real_time()
            return
        estimator = self.estimator
        while self.done_steps is None or self.k < self.done_steps:
            k = self.k
            if not self.predicted:
                if not self._command_for(k - 1):
                    return
                if not self.floor:
                    estimator.predict(self.u_cmd)
                self.predicted = True
            topics = self.schedule.topics_on_time(k) if k < self.schedule.steps else ()
            if any((k, t) not in self.samples for t in topics):
                return
            imu = self.samples.pop((k, IMU.name), None)
            position = self.samples.pop((k, POSITION.name), None)
            velocity = self.samples.pop((k, VELOCITY.name), None)
            if k % self.estimation_period == 0:
                stamp = stamp_of_step(k, self.dt)
                if self.floor:
                    if self._template is None:  # the initial estimate: a valid message
                        self._template = self.layouts[ODOM.name].encode(0, estimator.odometry())
                    self.send(ODOM, restamp(self._template, stamp))
                else:
                    estimator.fuse(imu, position, velocity)
                    self.send(ODOM, self.layouts[ODOM.name].encode(stamp, estimator.odometry()))
            elif not self.floor:
                estimator.fuse(imu, position, velocity)
            self.k = k + 1
            self.predicted = False
            self.last_progress = time.monotonic()

    def finished(self) -> bool:
        """Every step of the flight has been fused."""
        return self.done_steps is not None and self.k >= self.done_steps

    def missing(self) -> str:
        """What step self.k still waits for (for the timeout message)."""
        k = self.k
        if not self.predicted and (k - 1) % self.control_period == 0 and (k - 1) not in self.cmds:
            return f"cmd(step {k - 1})"
        topics = self.schedule.topics_on_time(k) if k < self.schedule.steps else ()
        waiting = [f"{t}(step {k})" for t in topics if (k, t) not in self.samples]
        return ", ".join(waiting) or "sim/step (the done manifest)"

    def run(self, executor: Any) -> None:
        self.serve(executor, self.finished, self.missing)
        counts = " ".join(f"{n}={c['accepted']}/{c['rejected']}/{c['stale']}"
                          for n, c in self.estimator.counters.items())
        catch_up = (f"; real time: {self.batches} batches in {self.batch.kernel_calls} kernel calls, largest "
                    f"{self.largest_batch} steps, {self.skipped_odom} estimation steps without their own odom, "
                    f"{self.lost_samples} samples lost"
                    if self.real_time else "")
        self.finish(executor, f"done after {self.k} steps; gate accepted/rejected/stale: {counts}; "
                    f"{self.guard.summary()}{catch_up}")


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_estimator estimator_node``)."""
    return spin_node(EstimatorNode, "ea_estimator", args)


if __name__ == "__main__":
    sys.exit(main())
