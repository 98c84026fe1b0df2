"""ea_replay: republishes a recorded run into a graph without the plant (scripts/replay.py).

Reads ``source_bag`` and republishes, step by step in stamp order, /clock, the manifest /sim/step,
the recorded samples of ``topics`` among /imu, /position, /velocity (in that order) and /cmd, as
the recorded CDR payloads (bit for bit). When a sample topic is left out, the manifests no longer
list it (and the done manifest no longer counts it), so the estimator runs without that sensor.
Pacing: step k is sent once /odom of step k - ``lookahead`` arrived (lookahead 1: strict
lockstep). After the last step's /odom, the recorded done manifest; then it waits for every
subscriber's acknowledgement and exits 0.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from ea_ros.node_support import (
    PROTOCOL_QOS,
    declare_graph_parameters,
    spin_node,
    wait_all_acked,
    wait_for_subscribers,
)
from ea_ros.ros_messages import message_to_manifest, stamp_to_ns
from geometry_msgs.msg import PoseWithCovarianceStamped, TwistWithCovarianceStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu

SAMPLE_TOPICS = ("/imu", "/position", "/velocity")
REPLAYABLE = (*SAMPLE_TOPICS, "/cmd")
DEFAULT_TOPICS = ("/imu", "/position", "/velocity", "/cmd")
ORDER = ("/clock", "/sim/step", *SAMPLE_TOPICS, "/cmd")  # within one step
TYPES = {"/clock": Clock, "/sim/step": DiagnosticArray, "/imu": Imu, "/position": PoseWithCovarianceStamped,
         "/velocity": TwistWithCovarianceStamped, "/cmd": WrenchStamped}


def _stamp(topic: str, msg) -> int:
    return stamp_to_ns(msg.clock if topic == "/clock" else msg.header.stamp)


def _without(manifest: DiagnosticArray, dropped: set[str]) -> bytes:
    """The manifest no longer listing / counting the ``dropped`` sample topics."""
    values = []
    for kv in manifest.status[0].values:
        if kv.key == "topics":
            kv.value = ",".join(t for t in kv.value.split(",") if t and t not in dropped)
        elif kv.key.startswith("count:") and kv.key[len("count:"):] in dropped:
            continue
        values.append(kv)
    manifest.status[0].values = values
    return serialize_message(manifest)


def load_steps(bag_dir: Path | str, topics: Iterable[str]) -> tuple[list[tuple[int, list[tuple[str, bytes]]]], bytes]:
    """``([(stamp_ns, [(topic, payload), ...]), ...] in stamp order, done manifest payload)``."""
    from ea_bringup.graph_record import raw_messages

    topics = set(topics)
    dropped = set(SAMPLE_TOPICS) - topics
    steps: dict[int, dict[str, bytes]] = {}
    done = None
    for topic, data in raw_messages(bag_dir, ("/clock", "/sim/step", *topics)):
        msg = deserialize_message(data, TYPES[topic])
        if topic == "/sim/step":
            if message_to_manifest(msg).done:
                done = _without(msg, dropped) if dropped else data
                continue
            data = _without(msg, dropped) if dropped else data
        per_step = steps.setdefault(_stamp(topic, msg), {})
        if topic in per_step:
            raise RuntimeError(f"{bag_dir}: two {topic} messages stamped {_stamp(topic, msg)} ns")
        per_step[topic] = data
    if done is None:
        raise RuntimeError(f"{bag_dir}: no done manifest on /sim/step (incomplete run?)")
    ordered = [(s, [(t, steps[s][t]) for t in ORDER if t in steps[s]]) for s in sorted(steps)]
    for stamp, items in ordered:
        if [t for t, _ in items][:2] != ["/clock", "/sim/step"]:
            raise RuntimeError(f"{bag_dir}: step stamped {stamp} ns lacks /clock or its manifest")
    return ordered, done


class ReplayNode(Node):
    def __init__(self) -> None:
        super().__init__("ea_replay", start_parameter_services=False)
        self.graph = declare_graph_parameters(self)
        ro = ParameterDescriptor(read_only=True)
        source = self.declare_parameter("source_bag", "", ParameterDescriptor(
            description="the recorded bag to replay", read_only=True)).value
        topics = list(self.declare_parameter("topics", list(DEFAULT_TOPICS), ParameterDescriptor(
            description=f"recorded topics to republish, of {', '.join(REPLAYABLE)} (/clock and /sim/step always)",
            read_only=True)).value)
        self.lookahead = max(1, int(self.declare_parameter("lookahead", 1, ro).value))
        if not source:
            raise RuntimeError("ea_replay: parameter source_bag is required")
        unknown = [t for t in topics if t not in REPLAYABLE]
        if unknown:
            raise RuntimeError(f"ea_replay: cannot replay {unknown}; replayable: {', '.join(REPLAYABLE)}")
        if "/cmd" not in topics:
            raise RuntimeError("ea_replay: /cmd is required (the estimator predicts with it)")
        self.steps, self.done = load_steps(source, topics)
        self.pubs = {t: self.create_publisher(TYPES[t], t, PROTOCOL_QOS) for t in ORDER if t in (
            "/clock", "/sim/step", *topics)}
        self.odom_seen: set[int] = set()
        self.odom_sub = self.create_subscription(Odometry, "/odom", self._on_odom, PROTOCOL_QOS)

    def _on_odom(self, msg: Odometry) -> None:
        self.odom_seen.add(stamp_to_ns(msg.header.stamp))

    def _wait_odom(self, executor, stamp: int) -> None:
        timeout = self.graph["step_timeout_s"]
        deadline = time.monotonic() + timeout
        while stamp not in self.odom_seen:
            if time.monotonic() > deadline:
                raise RuntimeError(f"ea_replay: timeout after {timeout:g} s waiting for /odom stamped {stamp} ns "
                                   "(ea_estimator silent?)")
            executor.spin_once(timeout_sec=0.05)

    def run(self, executor) -> None:
        wait_for_subscribers(self, executor, self.pubs, self.graph["expected_subscribers"],
                             self.graph["startup_timeout_s"])
        deadline = time.monotonic() + self.graph["startup_timeout_s"]
        while self.odom_sub.get_publisher_count() < 1:  # the estimator's /odom must reach us
            if time.monotonic() > deadline:
                raise RuntimeError("ea_replay: no /odom publisher (ea_estimator) matched")
            executor.spin_once(timeout_sec=0.01)
        self.get_logger().info(f"replaying {len(self.steps)} steps of {', '.join(self.pubs)}")
        start = time.monotonic()
        stamps = [stamp for stamp, _ in self.steps]
        for i, (_stamp_ns, items) in enumerate(self.steps):
            if i >= self.lookahead:
                self._wait_odom(executor, stamps[i - self.lookahead])
            for topic, data in items:
                self.pubs[topic].publish(data)
        for stamp in stamps[-self.lookahead:]:
            self._wait_odom(executor, stamp)
        self.pubs["/sim/step"].publish(self.done)
        wait_all_acked(self, self.pubs)
        self.get_logger().info(f"done: {len(self.steps)} steps replayed in {time.monotonic() - start:.2f} s")


def main(args: list[str] | None = None) -> int:
    return spin_node(ReplayNode, "ea_replay", args)


if __name__ == "__main__":
    sys.exit(main())
