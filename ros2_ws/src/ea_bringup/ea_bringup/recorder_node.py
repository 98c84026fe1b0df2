"""ea_recorder: records every topic of the graph into a rosbag2 MCAP bag (ea_bringup.bag.BagWriter).

Subscribes (serialized, RELIABLE KEEP_ALL) to the protocol topics, /parameter_events and /rosout,
stores the run configuration as MCAP metadata (the resolved params file), and after the done
manifest drains until every topic of ``wait_topics`` reached its expected count (the done
manifest's count for the sim's topics, the number of steps for the other per-step topics, steps + 1
for /sim/step), then closes the bag and exits 0 (1 if the drain timed out).

/rosout is read TRANSIENT_LOCAL (rcl's rosout publishers offer TRANSIENT_LOCAL, depth 1000, 10 s
lifespan), so log lines published before the recorder matched are delivered too. /parameter_events
publishers are VOLATILE (a TRANSIENT_LOCAL reader would not match them): instead the nodes wait for
the recorder's subscription before declaring parameters (ea_ros.node_support), and the recorder
subscribes before declaring its own, buffering until its bag is open.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import load_params_file
from ea_ros.node_support import PROTOCOL_QOS, declare_graph_parameters, spin_node
from ea_ros.ros_messages import message_to_manifest
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from ea_bringup.bag import BagWriter
from ea_bringup.provenance import git_revision

TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/sim/ground_truth": "nav_msgs/msg/Odometry",
    "/sim/applied_wrench": "geometry_msgs/msg/WrenchStamped",
    "/imu": "sensor_msgs/msg/Imu",
    "/position": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/velocity": "geometry_msgs/msg/TwistWithCovarianceStamped",
    "/sim/step": "diagnostic_msgs/msg/DiagnosticArray",
    "/odom": "nav_msgs/msg/Odometry",
    "/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/cmd": "geometry_msgs/msg/WrenchStamped",
    "/controller/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
    "/rosout": "rcl_interfaces/msg/Log",
}
PER_STEP = ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/odom", "/reference", "/cmd",
            "/controller/diagnostics")
#: Default wait_topics: everything the full flight graph publishes (graph.py passes the sub-graph's).
FLIGHT_TOPICS = (*PER_STEP, "/imu", "/position", "/velocity", "/sim/step")
QOS_RECORD = {"history": "keep_all", "reliability": "reliable", "durability": "volatile"}
ROSOUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _msg_class(type_name: str):
    pkg, _, name = type_name.split("/")
    module = __import__(f"{pkg}.msg", fromlist=[name])
    return getattr(module, name)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("ea_recorder", start_parameter_services=False)
        self.writer = None
        self.pending: list[tuple[str, bytes, int]] = []  # received before the bag is open
        self.counts = dict.fromkeys(TOPICS, 0)
        self.done = None
        for topic, type_name in TOPICS.items():
            self.create_subscription(_msg_class(type_name), topic,
                                     lambda data, topic=topic: self._on_message(topic, data),
                                     ROSOUT_QOS if topic == "/rosout" else PROTOCOL_QOS, raw=True)
        self.graph = declare_graph_parameters(self)
        ro = ParameterDescriptor(read_only=True)
        bag_dir = self.declare_parameter("bag_dir", "", ParameterDescriptor(
            description="output bag directory (must not exist or be empty)", read_only=True)).value
        params_file = self.declare_parameter("run_params_file", "", ro).value
        wait_topics = self.declare_parameter("wait_topics", list(FLIGHT_TOPICS), ro).value
        self.drain_timeout = self.declare_parameter("drain_timeout_s", 10.0, ro).value
        if not bag_dir:
            raise RuntimeError("ea_recorder: parameter bag_dir is required")
        # The code that flew the run travels with its bag (same revision + config + seed = same payloads).
        metadata = {"node": "ea_recorder", "git_revision": git_revision()}
        if params_file:
            metadata.update({k: repr(v) for k, v in sorted(load_params_file(params_file).items())})
            metadata["params_file_text"] = Path(params_file).read_text()
        unknown = [t for t in wait_topics if t and t not in TOPICS]
        if unknown:
            raise RuntimeError(f"ea_recorder: wait_topics {unknown} are not recorded topics")
        writer = BagWriter(bag_dir, metadata=metadata)
        for topic, type_name in TOPICS.items():
            qos = dict(QOS_RECORD, durability="transient_local") if topic == "/rosout" else QOS_RECORD
            writer.add_topic(topic, type_name, qos)
        self.writer = writer
        self.wait_topics = [t for t in wait_topics if t]
        for item in self.pending:
            self.writer.write(*item)
        self.pending.clear()

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.writer is None:
            self.pending.append((topic, data, time.time_ns()))
        else:
            self.writer.write(topic, data, time.time_ns())
        self.counts[topic] += 1
        if topic == "/sim/step":
            manifest = message_to_manifest(deserialize_message(data, DiagnosticArray))
            if manifest.done:
                self.done = manifest

    def expected(self) -> dict[str, int]:
        assert self.done is not None
        out = {}
        for topic in self.wait_topics:
            if topic == "/sim/step":
                out[topic] = self.done.steps + 1
            else:
                out[topic] = self.done.counts.get(topic, self.done.steps)
        return out

    def close(self) -> None:
        """Close the bag (idempotent): also on errors and Ctrl-C, so what was recorded stays readable."""
        writer = getattr(self, "writer", None)
        if writer is not None and not writer.closed:
            writer.close()
            # stopped before the drain finished (SIGINT/SIGTERM from the supervisor, or an error)
            print(f"ea_recorder: stopped early; bag closed with {writer.message_count} messages",
                  file=sys.stderr, flush=True)

    def run(self, executor) -> int:
        while self.done is None:
            executor.spin_once(timeout_sec=0.05)
        deadline = time.monotonic() + self.drain_timeout
        code = 0
        while True:
            missing = {t: (self.counts[t], n) for t, n in self.expected().items() if self.counts[t] < n}
            if not missing:
                break
            if time.monotonic() > deadline:
                text = ", ".join(f"{t} {have}/{n}" for t, (have, n) in sorted(missing.items()))
                print(f"ea_recorder: drain timeout after {self.drain_timeout:g} s; missing messages: {text}",
                      file=sys.stderr, flush=True)
                code = 1
                break
            executor.spin_once(timeout_sec=0.05)
        # The other nodes log their last lines and exit after the final step: keep draining /rosout and
        # /parameter_events until every other node's publisher is gone (bounded), then once more.
        end = time.monotonic() + self.drain_timeout
        while time.monotonic() < end and self.count_publishers("/rosout") > 1:
            executor.spin_once(timeout_sec=0.02)
        settle = time.monotonic() + 0.2
        while time.monotonic() < settle:
            executor.spin_once(timeout_sec=0.02)
        self.writer.close()
        return code


def main(args: list[str] | None = None) -> int:
    return spin_node(RecorderNode, "ea_recorder", args)


if __name__ == "__main__":
    sys.exit(main())
