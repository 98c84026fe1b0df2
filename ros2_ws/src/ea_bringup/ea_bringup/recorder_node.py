"""ea_recorder: records every topic of the graph into a rosbag2 MCAP bag (ea_bringup.bag.BagWriter).

Subscribes (serialized, RELIABLE KEEP_ALL) to the protocol topics, /parameter_events and /rosout,
stores the run configuration as MCAP metadata (the resolved params file), and after the done
manifest of the sim drains until every protocol topic reached its expected count, then closes the
bag and exits 0 (1 if the drain timed out).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import load_params_file
from ea_model.node_support import PROTOCOL_QOS, declare_graph_parameters
from ea_model.ros_messages import message_to_manifest
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from ea_bringup.bag import BagWriter

TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/sim/ground_truth": "nav_msgs/msg/Odometry",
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
PER_STEP = ("/clock", "/sim/ground_truth", "/odom", "/reference", "/cmd", "/controller/diagnostics")
QOS_RECORD = {"history": "keep_all", "reliability": "reliable", "durability": "volatile"}


def _msg_class(type_name: str):
    pkg, _, name = type_name.split("/")
    module = __import__(f"{pkg}.msg", fromlist=[name])
    return getattr(module, name)


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("ea_recorder", start_parameter_services=False)
        self.graph = declare_graph_parameters(self)
        ro = ParameterDescriptor(read_only=True)
        bag_dir = self.declare_parameter("bag_dir", "", ParameterDescriptor(
            description="output bag directory (must not exist or be empty)", read_only=True)).value
        params_file = self.declare_parameter("run_params_file", "", ro).value
        wait_topics = self.declare_parameter("wait_topics", list(PER_STEP), ro).value
        self.drain_timeout = self.declare_parameter("drain_timeout_s", 10.0, ro).value
        if not bag_dir:
            raise RuntimeError("ea_recorder: parameter bag_dir is required")
        metadata = {"node": "ea_recorder"}
        if params_file:
            metadata.update({k: repr(v) for k, v in sorted(load_params_file(params_file).items())})
            metadata["params_file_text"] = Path(params_file).read_text()
        self.writer = BagWriter(bag_dir, metadata=metadata)
        self.wait_topics = [t for t in wait_topics if t]
        self.counts = dict.fromkeys(TOPICS, 0)
        self.done = None
        for topic, type_name in TOPICS.items():
            self.writer.add_topic(topic, type_name, QOS_RECORD)
            self.create_subscription(_msg_class(type_name), topic,
                                     lambda data, topic=topic: self._on_message(topic, data), PROTOCOL_QOS, raw=True)

    def _on_message(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, data, time.time_ns())
        self.counts[topic] += 1
        if topic == "/sim/step":
            manifest = message_to_manifest(deserialize_message(data, DiagnosticArray))
            if manifest.done:
                self.done = manifest

    def expected(self) -> dict[str, int]:
        assert self.done is not None
        out = {t: self.done.steps for t in PER_STEP if t in self.wait_topics}
        for topic, n in self.done.counts.items():
            if topic in self.wait_topics or topic in ("/imu", "/position", "/velocity", "/sim/ground_truth"):
                out[topic] = n
        out["/sim/step"] = self.done.steps + 1
        return out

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
        end = time.monotonic() + 0.2  # late /rosout and /parameter_events
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        self.writer.close()
        return code


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    code = 0
    node = None
    try:
        node = RecorderNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        code = node.run(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except Exception as err:
        print(f"ea_recorder: error: {err}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            if hasattr(node, "writer"):
                node.writer.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
