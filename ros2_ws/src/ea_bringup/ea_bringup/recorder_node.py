"""ea_recorder: records every topic of the flight graph into a rosbag2 MCAP bag (ea_bag.BagWriter).

Subscribes raw (no deserialization, off the critical path) to every topic of ``ea_ros.topics``,
stores the run configuration as MCAP metadata (the resolved params file, the git revision, the bag
schema version), and, after the sim's done manifest, drains until every other node's publishers are
gone (each node waits for every acknowledgement before it exits, so nothing is in flight then) and
checks that it holds every message the sim published (its manifest counts); then it closes the bag
and exits 0 (1 if messages are missing).

Times: an MCAP message's ``log_time`` is on the simulation clock. In real time it is the /clock time
at reception, as ``ros2 bag record --use-sim-time`` records; in lockstep, where every message belongs
to one step, it is the message's own stamp (what the clock reads when the graph is at that step),
so lockstep log times are deterministic. /rosout and /parameter_events get the latest /clock. The
MCAP ``publish_time`` is the wall-clock receive time (what bench.py's latency figures read). So a
bag's duration is the simulated duration. Topic names in the bag are the resolved (namespaced) names.
The bag also holds the derived topics of ea_bringup.derived_topics (tf, tf_static, controller/ea_diagnostics,
flight/errors), computed from the recorded payloads when the flight is over (the recorder only keeps the source
messages meanwhile), each at its source message's log time.

/rosout is read TRANSIENT_LOCAL (rcl's rosout publishers offer it, depth 1000), so log lines published
before the recorder matched are delivered too. /parameter_events publishers are VOLATILE: the nodes wait
for the recorder's subscription before declaring parameters (ea_ros.node_support), and the recorder
subscribes before it declares its own, buffering until its bag is open.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import cast

from ea_bag import BagWriter
from ea_bag.provenance import git_revision
from ea_model.config import load_params_file
from ea_ros.node_support import (
    GRAPH_NODE_NAMES,
    GRAPH_PARAMETERS,
    RawInputs,
    inputs_node,
    qos_for,
    spin,
    spin_node,
    take_pending,
)
from ea_ros.protocol import Manifest, decode_manifest, layouts
from ea_ros.topics import CLOCK, SIM_STEP, TOPICS, Qos, Role, Topic, published_by
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import Executor
from rclpy.node import Node

from ea_bringup.derived_topics import BagDerivation

BAG_SCHEMA_VERSION = 2
"""Version of what a bag holds and how (2: relative topics, log_time on the sim clock, no per-step manifest)."""


RECORDER_POLL_S = 0.01
"""Real time: the recorder's wake-up period (a backlog of at most ~10 ms of messages, far under the queue depth)."""


def _message_class(type_name: str) -> type:
    package, _, name = type_name.split("/")
    module = __import__(f"{package}.msg", fromlist=[name])
    return cast(type, getattr(module, name))


def _stamp_ns(payload: bytes) -> int:
    return int.from_bytes(payload[4:8], "little", signed=True) * 1_000_000_000 + int.from_bytes(payload[8:12],
                                                                                                "little")


class RecorderNode(Node):
    """Raw subscriber to every topic of the graph; writes the bag."""

    def __init__(self) -> None:
        super().__init__("ea_recorder")
        self.writer: BagWriter | None = None
        self.pending: list[tuple[str, bytes, int, int]] = []  # received before the bag is open
        self.counts = dict.fromkeys((t.name for t in TOPICS), 0)
        self.done: Manifest | None = None
        self.clock_ns = 0
        real_time = bool(self.declare_parameter("real_time", False, ParameterDescriptor(
            description=GRAPH_PARAMETERS["real_time"][1], read_only=True)).value)
        self.real_time = real_time
        self.resolved = {t.name: self.resolve_topic_name(t.name) for t in TOPICS}
        self.stamped = {t.name for t in TOPICS if t.name in layouts() or t is SIM_STEP
                        or t.name == "controller/diagnostics"}
        self.inputs: RawInputs = []
        # real time: the subscriptions live on a companion node no executor serves, and are polled (see run)
        self.inputs_node = inputs_node(self) if real_time else None
        owner = self if self.inputs_node is None else self.inputs_node
        for topic in TOPICS:
            receiver = self._receiver(topic)
            self.inputs.append((owner.create_subscription(_message_class(topic.type_name), topic.name, receiver,
                                                          qos_for(topic, real_time), raw=True), receiver))
        bag_dir = self.declare_parameter("bag_dir", "", ParameterDescriptor(
            description="output bag directory (must not exist or be empty)", read_only=True)).value
        # one descriptor per parameter: declare_parameter names the descriptor it is given
        params_file = self.declare_parameter("run_params_file", "", ParameterDescriptor(
            description="the run's params file, stored in the bag's metadata ('' = none)", read_only=True)).value
        self.drain_timeout = float(self.declare_parameter("drain_timeout_s", 10.0, ParameterDescriptor(
            description="after the done manifest, wait at most this long for the other nodes' last messages [s]",
            read_only=True)).value)
        if not bag_dir:
            raise RuntimeError("ea_recorder: parameter bag_dir is required")
        # The code that flew the run travels with its bag (same revision + config + seed = same payloads).
        metadata = {"node": "ea_recorder", "git_revision": git_revision(), "schema_version": str(BAG_SCHEMA_VERSION),
                    "namespace": self.get_namespace()}
        if params_file:
            metadata.update({k: repr(v) for k, v in sorted(load_params_file(params_file).items())})
            metadata["params_file_text"] = Path(params_file).read_text()
        writer = BagWriter(bag_dir, metadata=metadata, custom_data={"schema_version": str(BAG_SCHEMA_VERSION)})
        fixed = set(layouts())
        for topic in TOPICS:
            qos = {"history": "keep_all", "reliability": "reliable",
                   "durability": "transient_local" if topic.qos == Qos.ROSOUT else "volatile"}
            writer.add_topic(self.resolved[topic.name], topic.type_name, qos, canonical=topic.name in fixed)
        self.derivation = BagDerivation(self.get_namespace())  # /tf, /tf_static, numeric EA diagnostics, errors
        self.derivation.declare(writer)
        self.writer = writer
        for item in self.pending:
            self.writer.write(*item)
            self.derivation.collect(item[0], item[2], item[3], item[1])
        self.pending.clear()

    def _receiver(self, topic: Topic) -> Callable[[bytes], None]:
        """The raw subscription callback of ``topic``."""
        return lambda data: self._on_message(topic, data)

    def _on_message(self, topic: Topic, data: bytes) -> None:
        wall = time.time_ns()
        if topic is CLOCK:
            self.clock_ns = max(self.clock_ns, _stamp_ns(data))
        log_time = self.clock_ns
        if not self.real_time and topic.name in self.stamped and len(data) >= 12:
            log_time = _stamp_ns(data)
        item = (self.resolved[topic.name], data, log_time, wall)
        if self.writer is None:
            self.pending.append(item)
        else:
            self.writer.write(*item)
            self.derivation.collect(item[0], log_time, wall, data)
        self.counts[topic.name] += 1
        if topic is SIM_STEP:
            manifest = decode_manifest(data)
            if manifest is not None:
                self.done = manifest

    def close(self) -> None:
        """Close the bag (idempotent): also on errors and Ctrl-C, so what was recorded stays readable."""
        writer = getattr(self, "writer", None)
        if writer is not None and not writer.closed:
            writer.close()
            print(f"ea_recorder: stopped early; bag closed with {writer.message_count} messages",
                  file=sys.stderr, flush=True)

    def _others_publishing(self) -> list[str]:
        """Graph topics that still have a publisher (every node but the recorder publishes some)."""
        names = [t.name for role in Role if role != Role.RECORDER for t in published_by(role)]
        return [n for n in dict.fromkeys(names) if self.count_publishers(self.resolved[n]) > 0]

    def _graph_loggers(self) -> int:
        """The other nodes of this graph (same namespace) whose /rosout publisher is still there.

        /rosout is global: observers and the nodes of another graph in the domain also publish on it and
        must not hold this recorder until its drain timeout."""
        namespace, name = self.get_namespace(), self.get_name()
        return sum(1 for info in self.get_publishers_info_by_topic("/rosout") if info.node_namespace == namespace
                   and info.node_name in GRAPH_NODE_NAMES and info.node_name != name)

    def _take(self, executor: Executor, timeout_s: float) -> None:
        """Take what is pending: lockstep by spinning (callbacks); real time by polling the inputs node, then
        serving the executor (parameter services)."""
        if self.real_time:
            time.sleep(timeout_s)
            take_pending(self.inputs)
            spin(executor, 0.0)
        else:
            spin(executor, timeout_s)

    def destroy_node(self) -> None:
        """Destroy the real-time inputs node with this one."""
        if self.inputs_node is not None:
            self.inputs_node.destroy_node()
            self.inputs_node = None
        super().destroy_node()

    def run(self, executor: Executor) -> int:
        """Record until the done manifest, drain the others' last messages, close the bag; 1 if any is missing."""
        # real time: off the critical path, the recorder wakes 100 times a second and takes everything pending at
        # once, instead of once per message (thousands of wake-ups a second)
        while self.done is None:
            self._take(executor, RECORDER_POLL_S if self.real_time else 0.05)
        deadline = time.monotonic() + self.drain_timeout
        while self._others_publishing() and time.monotonic() < deadline:
            self._take(executor, 0.02)
        end = time.monotonic() + self.drain_timeout  # the last /rosout lines of the other nodes
        while time.monotonic() < end and self._graph_loggers():
            self._take(executor, 0.02)
        settle = time.monotonic() + 0.2
        while time.monotonic() < settle:
            self._take(executor, 0.02)
        missing = {topic: (self.counts.get(topic, 0), n) for topic, n in self.done.counts.items()
                   if topic in self.counts and self.counts[topic] < n}
        assert self.writer is not None
        self.derivation.write(self.writer)  # derived at the end: the flight's messages are never delayed by it
        self.writer.close()
        if missing:
            text = ", ".join(f"{t} {have}/{n}" for t, (have, n) in sorted(missing.items()))
            print(f"ea_recorder: messages the sim published are missing from the bag: {text}", file=sys.stderr,
                  flush=True)
            return 1
        return 0


def main(args: list[str] | None = None) -> int:
    """Entry point (``ros2 run ea_bringup recorder_node``)."""
    return spin_node(RecorderNode, "ea_recorder", args)


if __name__ == "__main__":
    sys.exit(main())
