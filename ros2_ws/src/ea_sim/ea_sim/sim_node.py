"""ea_sim: the lockstep simulation node; it owns /clock and the true vehicle.

At step k (t_k = k dt) it publishes /clock(t_k), /sim/ground_truth, /sim/applied_wrench (the wrench
the rotors deliver at t_k, the plant's u_act, in base_link), the sensor samples of t_k on /imu,
/position, /velocity and the manifest /sim/step(t_k) listing them, then waits for /cmd
stamped t_k and integrates to t_{k+1}. After the last step it publishes a final manifest with the
done flag. Steps only start once every expected subscriber matched (``expected_subscribers``).
/odom and /reference are subscribed only to say which node went silent on a timeout.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.params import VehicleParams
from ea_model.randomness import stream
from ea_model.settings import RunSettings
from ea_model.state import POS
from ea_reference.config import ReferenceConfig
from ea_reference.reference import make_reference
from ea_ros.node_support import (
    PROTOCOL_QOS,
    declare_config,
    declare_graph_parameters,
    finish,
    parameter_specs,
    spin_node,
    wait_for_subscribers,
)
from ea_ros.ros_messages import (
    Manifest,
    manifest_to_message,
    message_to_setpoint,
    message_to_wrench,
    odometry_to_state,
    samples_to_messages,
    stamp_of_step,
    state_to_odometry,
    step_of_stamp,
    wrench_to_message,
)
from ea_ros.validation import MessageGuard
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ea_sim.config import (
    AttitudeSensorConfig,
    ImuConfig,
    PlantConfig,
    PositionSensorConfig,
    VelocitySensorConfig,
    sensors_config_from_params,
)
from ea_sim.plant import plant_init, plant_step
from ea_sim.sensors import make_sensor_suite, sample_sensors


def sim_parameter_specs() -> dict:
    return parameter_specs(
        (RunSettings, ""), (VehicleParams, "vehicle."), (PlantConfig, "sim."), (ImuConfig, "sensors.imu."),
        (AttitudeSensorConfig, "sensors.attitude."), (PositionSensorConfig, "sensors.position."),
        (VelocitySensorConfig, "sensors.velocity."), (ReferenceConfig, "reference."),
    )


class SimNode(Node):
    """Plant + sensors, stepped in lockstep with the rest of the graph."""

    def __init__(self) -> None:
        super().__init__("ea_sim", start_parameter_services=False)
        from ea_model.config import from_params

        flat = declare_config(self, sim_parameter_specs())
        self.graph = declare_graph_parameters(self)
        self.real_time = self.declare_parameter("real_time", False, ParameterDescriptor(
            description="pace the steps to the wall clock (otherwise as fast as the graph allows)",
            read_only=True)).value
        src = "ea_sim parameters"
        self.settings = from_params(RunSettings, flat, "", src)
        self.vehicle = from_params(VehicleParams, flat, "vehicle.", src)
        self.plant_config = from_params(PlantConfig, flat, "sim.", src)
        sensors = sensors_config_from_params(flat, src)
        reference = make_reference(from_params(ReferenceConfig, flat, "reference.", src))
        self.dt = self.settings.dt
        self.steps = round(self.plant_config.duration_s / self.dt)
        seed = self.settings.seed
        ref0 = reference.at(0.0, self.vehicle)
        u0 = [ref0.thrust, 0.0, 0.0, 0.0]
        self.plant_rng = stream(seed, "plant.process")
        self.plant = plant_init(ref0.state13(), u0, self.plant_config, stream(seed, "plant.initial"))
        self.suite = make_sensor_suite(sensors, self.dt, seed, self.plant_config.fault_schedule())

        self.pubs = {
            "/clock": self.create_publisher(Clock, "/clock", PROTOCOL_QOS),
            "/sim/ground_truth": self.create_publisher(Odometry, "/sim/ground_truth", PROTOCOL_QOS),
            "/sim/applied_wrench": self.create_publisher(WrenchStamped, "/sim/applied_wrench", PROTOCOL_QOS),
            "/imu": self.create_publisher(Imu, "/imu", PROTOCOL_QOS),
            "/position": self.create_publisher(PoseWithCovarianceStamped, "/position", PROTOCOL_QOS),
            "/velocity": self.create_publisher(TwistWithCovarianceStamped, "/velocity", PROTOCOL_QOS),
            "/sim/step": self.create_publisher(DiagnosticArray, "/sim/step", PROTOCOL_QOS),
        }
        self.counts = dict.fromkeys(self.pubs, 0)
        self.cmds: dict[int, object] = {}
        self.held_cmd = np.array(u0, dtype=float)  # real time: the command held when /cmd(t_k) is late
        self.late_steps = 0
        self.step_now = 0  # the step being flown (stamps of /cmd beyond it are from the future)
        self.guard = MessageGuard(self.get_logger())
        # step -> estimated / reference position (timeout diagnosis and the divergence check)
        self.seen_odom: dict[int, np.ndarray] = {}
        self.seen_reference: dict[int, np.ndarray] = {}
        self.create_subscription(WrenchStamped, "/cmd", self._on_cmd, PROTOCOL_QOS)
        self.create_subscription(Odometry, "/odom", self._on_odom, PROTOCOL_QOS)
        self.create_subscription(MultiDOFJointTrajectory, "/reference", self._on_reference, PROTOCOL_QOS)

    def _k(self, msg) -> int:
        return step_of_stamp(msg.header.stamp, self.dt)

    def _on_odom(self, msg: Odometry) -> None:
        k = self.guard.admit("/odom", msg, self.dt, self.step_now, lambda j: j in self.seen_odom)
        if k is not None:
            self.seen_odom[k] = odometry_to_state(msg)[POS]

    def _on_reference(self, msg: MultiDOFJointTrajectory) -> None:
        k = self.guard.admit("/reference", msg, self.dt, self.step_now, lambda j: j in self.seen_reference)
        if k is not None:
            self.seen_reference[k] = message_to_setpoint(msg).position

    def _stop_reason(self, executor, k: int) -> str:
        """The ROS-free loop's stop test at step k (after cmd_k): non-finite or diverged state."""
        deadline = time.monotonic() + self.graph["step_timeout_s"]
        while k not in self.seen_odom or k not in self.seen_reference:  # both precede cmd_k: in flight
            if time.monotonic() > deadline:
                raise RuntimeError(f"ea_sim: /cmd(step {k}) arrived but /odom or /reference of that step did not")
            executor.spin_once(timeout_sec=0.05)
        x_hat_pos, ref_pos = self.seen_odom.pop(k), self.seen_reference.pop(k)
        x = self.plant.x
        t = k * self.dt
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(x_hat_pos))):
            return f"non-finite state at t = {t:.3f} s"
        true_error = np.linalg.norm(x[POS] - ref_pos)
        perceived_error = np.linalg.norm(x_hat_pos - ref_pos)
        bound = self.plant_config.divergence_bound_m
        if max(true_error, perceived_error) > bound:
            return (f"diverged at t = {t:.3f} s: true position error {true_error:.2f} m, perceived "
                    f"{perceived_error:.2f} m (bound sim.divergence_bound_m = {bound} m)")
        return ""

    def _on_cmd(self, msg: WrenchStamped) -> None:
        k = self.guard.admit("/cmd", msg, self.dt, self.step_now, lambda j: j in self.cmds, future_slack=0)
        if k is not None:
            self.cmds[k] = message_to_wrench(msg)

    def _publish(self, topic: str, msg) -> None:
        self.pubs[topic].publish(msg)
        self.counts[topic] += 1

    def _publish_step(self, k: int) -> None:
        self.step_now = k
        clock = Clock()
        clock.clock = stamp_of_step(k, self.dt)
        self._publish("/clock", clock)
        self._publish("/sim/ground_truth", state_to_odometry(self.plant.x, k, self.dt))
        self._publish("/sim/applied_wrench", wrench_to_message(self.plant.u_act, k, self.dt))
        samples = sample_sensors(self.suite, k, self.plant.x, self.plant.u_act, self.vehicle)
        messages = samples_to_messages(samples, k, self.dt)
        for topic, msg in (("/imu", messages.imu), ("/position", messages.position),
                           ("/velocity", messages.velocity)):
            if msg is not None:
                self._publish(topic, msg)
        for topic, msg in messages.late:  # sensor_delay: true (older) stamps, not in the manifest
            self._publish(topic, msg)
        self._publish("/sim/step", manifest_to_message(Manifest(step=k, topics=messages.topics()), self.dt))

    def _wait_cmd(self, executor, k: int) -> object:
        timeout = self.graph["step_timeout_s"]
        deadline = time.monotonic() + timeout
        while k not in self.cmds:
            if time.monotonic() > deadline:
                t = k * self.dt
                odom = "seen" if k in self.seen_odom else "NOT seen (ea_estimator silent?)"
                ref = "seen" if k in self.seen_reference else "NOT seen (ea_reference silent?)"
                blame = "ea_controller" if k in self.seen_odom and k in self.seen_reference else "upstream"
                raise RuntimeError(f"ea_sim: timeout after {timeout:g} s waiting for /cmd(t={t:.3f} s, step {k}): "
                                   f"/odom(t_k) {odom}, /reference(t_k) {ref}; suspect {blame}")
            executor.spin_once(timeout_sec=0.05)
        return self.cmds.pop(k)

    def _command_real_time(self, executor, k: int, start: float) -> tuple[object, bool]:
        """Real time: wait for /cmd(t_k) until step k+1 is due on the wall clock; when it is late, hold
        the newest command received so far (zero-order hold). Returns (command, late)."""
        deadline = start + (k + 1) * self.dt
        while k not in self.cmds and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=max(0.0, deadline - time.monotonic()))
        received = [j for j in self.cmds if j <= k]
        if received:
            newest = max(received)
            self.held_cmd = self.cmds[newest]
            for j in received:
                del self.cmds[j]
        return self.held_cmd, k not in received

    def _stop_reason_real_time(self, k: int) -> str:
        """The divergence test on the newest estimate and reference received (never waits)."""
        latest = {}
        for name, seen in (("odom", self.seen_odom), ("reference", self.seen_reference)):
            stamps = [j for j in seen if j <= k]
            if stamps:
                latest[name] = seen[max(stamps)]
                for j in stamps[:-1] if len(stamps) > 1 else ():
                    seen.pop(j, None)
        x = self.plant.x
        t = k * self.dt
        if not np.all(np.isfinite(x)):
            return f"non-finite state at t = {t:.3f} s"
        if "reference" not in latest:
            return ""
        true_error = np.linalg.norm(x[POS] - latest["reference"])
        perceived_error = np.linalg.norm(latest["odom"] - latest["reference"]) if "odom" in latest else 0.0
        bound = self.plant_config.divergence_bound_m
        if max(true_error, perceived_error) > bound:
            return (f"diverged at t = {t:.3f} s: true position error {true_error:.2f} m, perceived "
                    f"{perceived_error:.2f} m against the newest reference (bound sim.divergence_bound_m = "
                    f"{bound} m; real time: commands late on {self.late_steps} of {k + 1} steps)")
        return ""

    def run(self, executor) -> None:
        wait_for_subscribers(self, executor, self.pubs, self.graph["expected_subscribers"],
                             self.graph["startup_timeout_s"])
        self.get_logger().info(f"all subscribers matched; flying {self.steps} steps of {self.dt} s")
        start = time.monotonic()
        waited = 0.0
        steps, reason = self.steps, ""
        for k in range(self.steps):
            if self.real_time:
                lag = start + k * self.dt - time.monotonic()
                if lag > 0.0:
                    time.sleep(lag)
            self._publish_step(k)
            t0 = time.monotonic()
            if self.real_time:
                u_cmd, late = self._command_real_time(executor, k, start)
                self.late_steps += late
            else:
                u_cmd = self._wait_cmd(executor, k)
            waited += time.monotonic() - t0
            reason = self._stop_reason_real_time(k) if self.real_time else self._stop_reason(executor, k)
            if reason:
                steps = k + 1
                self.get_logger().warning(f"stopping: {reason}")
                break
            self.plant = plant_step(self.plant, u_cmd, self.dt, self.vehicle, self.plant_config, self.plant_rng)
        loop = time.monotonic() - start
        done = Manifest(step=steps, done=True, steps=steps, counts=dict(self.counts), reason=reason)
        self.pubs["/sim/step"].publish(manifest_to_message(done, self.dt))
        wall = time.monotonic() - start
        sim_s = steps * self.dt
        per_s = wall / sim_s if sim_s else 0.0
        finish(self, executor, self.pubs, f"done: {steps} steps, {sim_s:g} s simulated in {wall:.2f} s wall "
               f"({per_s:.2f} s wall per simulated s; stepping {loop:.2f} s, of it {waited:.2f} s waiting for /cmd); "
               + (f"real time: late steps {self.late_steps} of {steps} (command held); " if self.real_time else "")
               + f"{self.guard.summary()}")


def main(args: list[str] | None = None) -> int:
    return spin_node(SimNode, "ea_sim", args)


if __name__ == "__main__":
    sys.exit(main())
