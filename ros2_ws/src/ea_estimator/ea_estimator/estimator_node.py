"""ea_estimator: the EKF node, sequenced by stamps (not arrival order).

Step k: once the EKF has been predicted to t_k (with /cmd(t_{k-1}) for k > 0), the manifest
/sim/step(t_k) and every sample it lists have arrived, the samples are fused and /odom(t_k) is
published (pose covariance = pose_covariance, twist covariance = the full 6x6 twist_covariance).
Then /cmd(t_k) predicts to t_{k+1}. The node ends after the done manifest.
"""

from __future__ import annotations

import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import from_params
from ea_model.params import VehicleParams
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
    imu_to_samples,
    message_to_manifest,
    message_to_wrench,
    position_to_sample,
    state_to_odometry,
    step_of_stamp,
    velocity_to_sample,
)
from ea_ros.validation import MessageGuard
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu

from ea_estimator.config import EstimatorConfig
from ea_estimator.ekf import (
    ekf_count_stale,
    ekf_fuse,
    ekf_init,
    ekf_predict,
    pose_covariance,
    twist_covariance,
)


def estimator_parameter_specs() -> dict:
    return parameter_specs((RunSettings, ""), (VehicleParams, "vehicle."), (EstimatorConfig, "estimator."),
                           (ReferenceConfig, "reference."))


class EstimatorNode(LockstepNode):
    """EKF over /imu, /position, /velocity and /cmd; one /odom per /sim/step manifest."""

    def __init__(self) -> None:
        super().__init__("ea_estimator", start_parameter_services=False)
        flat = declare_config(self, estimator_parameter_specs())
        self.graph = declare_graph_parameters(self)
        src = "ea_estimator parameters"
        self.dt = from_params(RunSettings, flat, "", src).dt
        self.vehicle = from_params(VehicleParams, flat, "vehicle.", src)
        self.config = from_params(EstimatorConfig, flat, "estimator.", src)
        ref0 = make_reference(from_params(ReferenceConfig, flat, "reference.", src)).at(0.0, self.vehicle)
        self.ekf = ekf_init(ref0.state13(), [ref0.thrust, 0.0, 0.0, 0.0], self.config, 0.0)
        self.k = 0  # next step to fuse
        self.predicted = True  # the EKF is at t_k
        self.manifests: dict[int, object] = {}
        self.samples: dict[tuple[int, str], list] = {}
        self.cmds: dict[int, object] = {}
        self.done_steps: int | None = None
        self.guard = MessageGuard(self.get_logger())
        self.guard.future_slack = self.graph["future_slack_steps"]
        self.pubs = {"/odom": self.create_publisher(Odometry, "/odom", PROTOCOL_QOS)}
        self.create_subscription(DiagnosticArray, "/sim/step", self._on_manifest, PROTOCOL_QOS)
        self.create_subscription(Imu, "/imu", lambda m: self._on_sample("/imu", m), PROTOCOL_QOS)
        self.create_subscription(PoseWithCovarianceStamped, "/position",
                                 lambda m: self._on_sample("/position", m), PROTOCOL_QOS)
        self.create_subscription(TwistWithCovarianceStamped, "/velocity",
                                 lambda m: self._on_sample("/velocity", m), PROTOCOL_QOS)
        self.create_subscription(WrenchStamped, "/cmd", self._on_cmd, PROTOCOL_QOS)

    def _k(self, msg) -> int:
        return step_of_stamp(msg.header.stamp, self.dt)

    def _on_manifest(self, msg: DiagnosticArray) -> None:
        manifest = message_to_manifest(msg)
        if manifest.done:
            self.done_steps = manifest.steps
        else:
            self.manifests[manifest.step] = manifest
        self._advance()

    def _on_sample(self, topic: str, msg) -> None:
        k = self.guard.admit(topic, msg, self.dt, self.k, lambda j: (j, topic) in self.samples, stale_ok=True)
        if k is None:
            return
        t = k * self.dt
        if topic == "/imu":
            samples = imu_to_samples(msg, t)
        elif topic == "/position":
            samples = [position_to_sample(msg, t)]
        else:
            samples = [velocity_to_sample(msg, t)]
        if k < self.k:  # already fused: a late (delayed) sample is stale, counted, not fused
            ekf_count_stale(self.ekf, samples)
            return
        self.samples[(k, topic)] = samples
        self._advance()

    def _on_cmd(self, msg: WrenchStamped) -> None:
        # /cmd(t_{k-1}) predicts to t_k: at most the current step - 1 is due; older ones are duplicates
        k = self.guard.admit("/cmd", msg, self.dt, self.k - 1 if not self.predicted else self.k,
                             lambda j: j in self.cmds)
        if k is None:
            return
        self.cmds[k] = message_to_wrench(msg)
        self._advance()

    def _advance(self) -> None:
        if not self.ready:
            return
        while True:
            k = self.k
            if not self.predicted:
                if k - 1 not in self.cmds:
                    return
                ekf_predict(self.ekf, self.cmds.pop(k - 1), self.dt, self.vehicle, self.config)
                self.predicted = True
            manifest = self.manifests.get(k)
            if manifest is None or any((k, topic) not in self.samples for topic in manifest.topics):
                return
            del self.manifests[k]
            samples = [s for topic in manifest.topics for s in self.samples.pop((k, topic))]
            ekf_fuse(self.ekf, samples, self.vehicle, self.config)
            self.pubs["/odom"].publish(state_to_odometry(
                self.ekf.x, k, self.dt, pose_covariance(self.ekf), twist_covariance(self.ekf)))
            self.k = k + 1
            self.predicted = False
            self.last_progress = time.monotonic()

    def finished(self) -> bool:
        return self.done_steps is not None and self.k >= self.done_steps

    def missing(self) -> str:
        k = self.k
        if not self.predicted:
            return f"/cmd(step {k - 1})"
        manifest = self.manifests.get(k)
        if manifest is None:
            return f"/sim/step(step {k})"
        return ", ".join(f"{t}(step {k})" for t in manifest.topics if (k, t) not in self.samples)

    def run(self, executor) -> None:
        self.serve(executor, self.finished, self.missing)
        counts = " ".join(f"{n}={c['accepted']}/{c['rejected']}/{c['stale']}" for n, c in self.ekf.counters.items())
        finish(self, executor, self.pubs, f"done after {self.k} steps; gate accepted/rejected/stale: {counts}; "
               f"{self.guard.summary()}")


def main(args: list[str] | None = None) -> int:
    return spin_node(EstimatorNode, "ea_estimator", args)


if __name__ == "__main__":
    sys.exit(main())
