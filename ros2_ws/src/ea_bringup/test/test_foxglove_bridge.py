"""ea_foxglove (ea_bringup.foxglove_node): the graph's topics over the Foxglove WebSocket protocol.

Real processes: the bridge runs as ``python -m ea_bringup.foxglove_node`` (LOCALHOST discovery,
ROS_DOMAIN_IDs 70-72, ports 18760-18762 on 127.0.0.1 only); two tests publish nav_msgs/Odometry
like the graph does (RELIABLE, KEEP_ALL) from their own rclpy context and read the stream with a
``websockets`` client speaking the protocol (JSON ``serverInfo``/``advertise``, a ``subscribe`` op,
binary message data: opcode 0x01, uint32 subscription id, uint64 log time, payload, little-endian);
one flies a short graph (1.5 s, lockstep) next to the bridge and watches what docs/foxglove/layout.json
shows: the derived /tf, /tf_static, /controller/ea_diagnostics, /flight/errors and /reference/path.

The bridge reads a topic only while a client watches it: checked through the publishers'
subscription counts.  Payloads are checked against rclpy's own deserializer *and* against mcap-ros2-support's decoder
built from the advertised schema text alone (what the Foxglove app does); the schema's dependency
list is checked against rclpy's type introspection.  Derived payloads (tf2_msgs has no rclpy class here)
are decoded by rosbags and by mcap-ros2-support from the advertised schema, and compared with the graph
messages they came from (the /odom pose, the DiagnosticArray values by key).  The layout itself is checked
without the app: valid JSON, every topic it uses served by the bridge, every message path a field of the
topic's type (rosbags' type store), every frame resolving to ``world`` through ea_ros.frames.  The SDK
(foxglove-sdk 0.30.3) negotiates the subprotocol ``foxglove.sdk.v1`` (the v1 protocol under its new name; it
refuses ``foxglove.websocket.v1`` with HTTP 400).  What the bridge costs a publisher is a benchmark, not a
test: ``bench_extra.foxglove_figures`` in scripts/bench_extra.py.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ea_bag import message_definition
from ea_bringup.derived_topics import DERIVED, EA_DIAGNOSTICS_FIELDS, FLIGHT_ERRORS_FIELDS
from ea_bringup.foxglove_node import (
    GRAPH_TOPICS,
    cdr_stamp_ns,
    exposure_warning,
    has_leading_sim_stamp,
    is_loopback_host,
    message_class,
    parse_topic_entries,
)
from ea_bringup.graph import run_graph
from ea_flight.flight_config import flight_config, with_duration
from ea_ros.frames import FRAME_TREE, chain_to_root
from ea_ros.topics import PARAMETER_EVENTS, TOPICS
from mcap.records import Schema as McapSchema
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Nodetype
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
LAYOUT = Path(__file__).resolve().parents[4] / "docs" / "foxglove" / "layout.json"
STORE = get_typestore(Stores.ROS2_JAZZY)
#: What the bridge serves at the root namespace: the graph's table (ea_ros.topics) and the derived channels.
SERVED = {**{t.name if t.name.startswith("/") else f"/{t.name}": t.type_name
             for t in TOPICS if t is not PARAMETER_EVENTS}, **{f"/{d.name}": d.type_name for d in DERIVED}}
FLIGHT_DOMAIN, FLIGHT_PORT, FLIGHT_S = 72, 18762, 1.5
GRAPH_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
RATE_HZ = 200.0
STEP_NS = 5_000_000  # stamps of message i: i * 5 ms (sim time), as the graph stamps t_k = k dt


# ---------------------------------------------------------------------------------------------- helpers


def _env(domain_id: int) -> dict[str, str]:
    assert 70 <= domain_id <= 79
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


class Bridge:
    """The bridge as a child process (output in a file, so no pipe ever fills); stopped by PID."""

    def __init__(self, log_dir: Path, domain_id: int, port: int, *ros_args: str) -> None:
        assert 18760 <= port <= 18769
        self.log_path = log_dir / f"bridge_{port}.log"
        self.port = port
        with self.log_path.open("wb") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "ea_bringup.foxglove_node", "--ros-args", "-p", f"port:={port}", *ros_args],
                env=_env(domain_id), stdout=log, stderr=subprocess.STDOUT)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int) -> int:
        """Send ``sig``, wait for the exit code (kill and fail after 10 s)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=5.0)
            pytest.fail(f"bridge did not exit within 10 s of signal {sig}; log:\n{self.log()}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5.0)


class FoxgloveClient:
    """A minimal Foxglove WebSocket client: handshake, advertisements, subscribe, collect message data."""

    def __init__(self, port: int, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while True:  # the bridge needs a moment to start
            try:
                self.ws: ClientConnection = connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                                                    open_timeout=2.0, max_size=None, legacy=True)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        assert self.ws.subprotocol == SUBPROTOCOL
        info = json.loads(self.ws.recv(timeout=5.0))
        assert info["op"] == "serverInfo", info
        self.server_info = info
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> advertised channel
        self.subscriptions: dict[int, str] = {}  # subscription id -> topic
        self.frames: list[tuple[int, int, bytes]] = []  # (subscription id, log time, payload)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.failure: BaseException | None = None  # what ended collection before close()/drop(), if anything

    def await_channels(self, topics: set[str], timeout_s: float = 5.0) -> None:
        """Read advertise ops until every topic of ``topics`` is advertised."""
        deadline = time.monotonic() + timeout_s
        while not topics <= set(self.channels):
            left = deadline - time.monotonic()
            assert left > 0, f"not advertised: {sorted(topics - set(self.channels))}"
            message = self.ws.recv(timeout=left)
            if isinstance(message, str):
                op = json.loads(message)
                if op["op"] == "advertise":
                    self.channels.update({c["topic"]: c for c in op["channels"]})

    def subscribe(self, topics: list[str]) -> None:
        first = 100 + len(self.subscriptions)  # subscription ids are the client's, unique per connection
        subs = [{"id": first + i, "channelId": self.channels[t]["id"]} for i, t in enumerate(topics)]
        self.subscriptions.update({s["id"]: t for s, t in zip(subs, topics, strict=True)})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def start(self) -> None:
        """Collect binary message-data frames on a thread until :meth:`close`."""
        self._thread = threading.Thread(target=self._collect, daemon=True)
        self._thread.start()

    def _collect(self) -> None:
        """Read frames until stopped. Anything else that ends it (the bridge closing the connection, a
        malformed frame) is kept in ``failure`` and fails the next :meth:`received`, not this thread."""
        try:
            while not self._stop.is_set():
                try:
                    message = self.ws.recv(timeout=0.1)
                except TimeoutError:
                    continue
                if isinstance(message, bytes) and message[:1] == b"\x01":
                    _opcode, sub_id, log_time = struct.unpack_from("<BIQ", message, 0)
                    self.frames.append((sub_id, log_time, message[13:]))
        except Exception as err:  # every cause is reported by received()
            self.failure = err

    def received(self, topic: str) -> list[tuple[int, bytes]]:
        """(log time, payload) of every frame received on ``topic`` so far; fails if collection stopped early."""
        if self.failure is not None:
            raise AssertionError(f"the client stopped collecting after {len(self.frames)} frames: "
                                 f"{self.failure!r}") from self.failure
        return [(t, data) for sub_id, t, data in list(self.frames) if self.subscriptions.get(sub_id) == topic]

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.ws.close()

    def drop(self) -> None:
        """Vanish without a closing handshake (a crashed or unplugged viewer)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.ws.socket.close()


@pytest.fixture
def ros(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> Iterator[Any]:
    """An rclpy node on its own context, in the test's ROS_DOMAIN_ID (param), LOCALHOST discovery."""
    domain_id = request.param
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node("foxglove_bridge_test", context=context, enable_rosout=False)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def _odometry(i: int, offset: float) -> Odometry:
    """Message i of a stream: every field distinct per i and per stream (offset)."""
    msg = Odometry()
    ns = i * STEP_NS
    msg.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    msg.header.frame_id = "world"
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x = 0.01 * i + offset
    msg.pose.pose.position.y = -0.02 * i
    msg.pose.pose.position.z = 1.5 + offset
    msg.pose.pose.orientation.w = 0.8
    msg.pose.pose.orientation.z = 0.6
    msg.twist.twist.linear.x = 0.1 * i
    msg.twist.twist.angular.z = -offset
    msg.pose.covariance[0] = 1e-4 * (i + 1)
    msg.twist.covariance[35] = offset
    return msg


def _stamp_ns(msg: Odometry) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _wait_matched(publishers: list[Any], count: int, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while any(p.get_subscription_count() != count for p in publishers):
        assert time.monotonic() < deadline, (
            f"publishers {[p.topic_name for p in publishers]}: {[p.get_subscription_count() for p in publishers]} "
            f"subscriptions after {timeout_s:g} s, expected {count}")
        time.sleep(0.02)


def _publish_stream(publishers: dict[str, Any], offsets: dict[str, float], first: int, count: int,
                    until: threading.Event | None = None) -> dict[str, dict[int, Odometry]]:
    """Publish messages first..first+count-1 on every topic at RATE_HZ (or from first on until ``until``
    is set); return what was published."""
    sent: dict[str, dict[int, Odometry]] = {topic: {} for topic in publishers}
    start = time.monotonic()
    for n, i in enumerate(range(first, first + count) if until is None else itertools.count(first)):
        if until is not None and until.is_set():
            break
        for topic, pub in publishers.items():
            msg = _odometry(i, offsets[topic])
            pub.publish(msg)
            sent[topic][i] = msg
        time.sleep(max(0.0, start + (n + 1) / RATE_HZ - time.monotonic()))
    return sent


def _msg_text(type_name: str) -> str:
    """The installed ``.msg`` file of a type, found through AMENT_PREFIX_PATH (as ament_index does)."""
    pkg, kind, name = type_name.split("/")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", sys.prefix).split(os.pathsep):
        path = Path(prefix) / "share" / pkg / kind / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    raise FileNotFoundError(type_name)


_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
               "int64", "uint64", "string", "wstring"}


def _fields(msg_text: str, package: str) -> list[tuple[str, str]]:
    """(type, name) of every field and constant of a ``.msg`` text of ``package``, message types qualified
    (``Pose`` -> ``geometry_msgs/Pose``, ``Header`` -> ``std_msgs/Header``); comments, blank lines and defaults
    dropped (a bag schema's definition, rosbags' like rosbag2's, leaves out comments and defaults)."""
    out = []
    for raw in msg_text.splitlines():
        line = raw.split("#", 1)[0].replace("=", " = ").strip()
        if not line:
            continue
        field_type, name = line.split()[:2]
        base = field_type.split("[")[0].split("<")[0]
        if "/" not in base and base not in _PRIMITIVES:
            field_type = f"std_msgs/{field_type}" if base == "Header" else f"{package}/{field_type}"
        out.append((field_type, name))
    return out


def _nested_types(cls: Any) -> set[str]:
    """Every message type a message class contains, by rclpy's introspection (independent of the bridge)."""
    out: set[str] = set()
    for field_type in cls.get_fields_and_field_types().values():
        base = field_type.removeprefix("sequence<").split("[")[0].split(",")[0].rstrip(">")
        if "/" in base:
            pkg, name = base.split("/")
            type_name = f"{pkg}/msg/{name}"
            if f"{pkg}/{name}" not in out:
                out.add(f"{pkg}/{name}")
                out |= _nested_types(message_class(type_name))
    return out


def _check_odometry_schema(channel: dict[str, Any]) -> Any:
    """The advertised Odometry channel carries the full ros2msg definition; returns its decoder."""
    assert channel["encoding"] == "cdr"
    assert channel["schemaName"] == "nav_msgs/msg/Odometry"
    assert channel["schemaEncoding"] == "ros2msg"
    schema: str = channel["schema"]
    blocks = schema.split(f"{'=' * 80}\n")  # the type's fields, then "MSG: pkg/Type" + fields per dependency
    assert _fields(blocks[0], "nav_msgs") == _fields(_msg_text("nav_msgs/msg/Odometry"), "nav_msgs")
    headers = {block.splitlines()[0][5:]: block.split("\n", 1)[1] for block in blocks[1:]}
    assert all(block.startswith("MSG: ") for block in blocks[1:])
    assert set(headers) == _nested_types(Odometry)
    for dep, text in headers.items():
        pkg, name = dep.split("/")
        assert _fields(text, pkg) == _fields(_msg_text(f"{pkg}/msg/{name}"), pkg), dep
    decoder = DecoderFactory().decoder_for(
        "cdr", McapSchema(id=1, name=channel["schemaName"], encoding="ros2msg", data=schema.encode()))
    assert decoder is not None
    return decoder


def _check_stream(client: FoxgloveClient, topic: str, sent: dict[int, Odometry], decoder: Any) -> int:
    """Every payload received on ``topic`` is a message published there, intact; log time = its stamp."""
    received = client.received(topic)
    assert received, f"no message received on {topic}"
    by_stamp = {_stamp_ns(m): m for m in sent.values()}
    matched = 0
    for log_time, payload in received:
        msg = deserialize_message(payload, Odometry)
        expected = by_stamp.get(_stamp_ns(msg))
        if expected is None:
            continue  # published before this window (the no-client phase): not in ``sent``
        assert msg == expected, f"{topic}: payload decodes to {msg}, published {expected}"
        assert log_time == _stamp_ns(expected)
        decoded = decoder(payload)  # the app's way: from the advertised schema text only
        assert decoded.pose.pose.position.x == expected.pose.pose.position.x
        assert decoded.pose.pose.orientation.z == expected.pose.pose.orientation.z
        assert list(decoded.pose.covariance) == list(expected.pose.covariance)
        assert decoded.twist.twist.linear.x == expected.twist.twist.linear.x
        assert decoded.header.frame_id == "world" and decoded.child_frame_id == "base_link"
        matched += 1
    assert matched, f"{topic}: none of the {len(received)} payloads was from the published window"
    return matched


# ------------------------------------------------------------------------------------------ pure logic


def test_exposure_warning_only_for_non_loopback_hosts() -> None:
    for host in ("127.0.0.1", "127.1.2.3", "::1", "[::1]", "localhost", "LOCALHOST"):
        assert is_loopback_host(host), host
        assert exposure_warning(host, 8765) is None
    for host in ("0.0.0.0", "::", "192.168.1.20", "10.0.0.1", "fe80::1", "robot.example.org"):
        text = exposure_warning(host, 8766)
        assert text is not None and host in text and "8766" in text and "anyone" in text, (host, text)


def test_cdr_stamp_of_every_graph_type_as_rclpy_serializes_it() -> None:
    stamp = Time(sec=1234, nanosec=567_890_123)
    expected_ns = 1234 * 1_000_000_000 + 567_890_123
    for type_name in sorted(set(GRAPH_TOPICS.values())):
        msg = message_class(type_name)()
        if hasattr(msg, "header"):
            msg.header.stamp = stamp
        elif hasattr(msg, "clock"):
            msg.clock = stamp
        else:
            msg.stamp = stamp  # rcl_interfaces/msg/Log: stamped, but by the system clock
        assert cdr_stamp_ns(serialize_message(msg)) == expected_ns, type_name
        assert has_leading_sim_stamp(type_name, message_definition(type_name)) == (
            type_name != "rcl_interfaces/msg/Log"), type_name
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 3, 5)
    assert cdr_stamp_ns(big_endian) == 3_000_000_005
    assert cdr_stamp_ns(b"\x00\x01\x00\x00\x01") is None
    assert cdr_stamp_ns(b"\x00\x01\x00\x00" + struct.pack("<iI", -1, 0)) is None


def test_topic_entries() -> None:
    assert parse_topic_entries(GRAPH_TOPICS) == list(GRAPH_TOPICS.items())
    assert parse_topic_entries(["/odom", "odom", "sim/ground_truth", "", "chatter:std_msgs/msg/String"]) == [
        ("/odom", "nav_msgs/msg/Odometry"), ("odom", "nav_msgs/msg/Odometry"),
        ("sim/ground_truth", "nav_msgs/msg/Odometry"), ("chatter", "std_msgs/msg/String")]
    with pytest.raises(ValueError, match=r"'nonsense'.*unknown topic"):
        parse_topic_entries(["nonsense"])
    with pytest.raises(ValueError, match=r"'x:String'.*pkg/msg/Type"):
        parse_topic_entries(["x:String"])
    with pytest.raises(ValueError, match="empty"):
        parse_topic_entries([""])


# --------------------------------------------------------------------------------------- real processes


@pytest.mark.parametrize("ros", [70], indirect=True)
def test_streams_odometry_round_trip_and_stops_on_sigint(ros: Any, tmp_path: Path) -> None:
    topics = {"/sim/ground_truth": 0.0, "/odom": 0.25}
    pubs = {t: ros.create_publisher(Odometry, t, GRAPH_QOS) for t in topics}
    bridge = Bridge(tmp_path, 70, 18760)
    client = None
    try:
        client = FoxgloveClient(bridge.port)
        client.await_channels({t if t.startswith("/") else f"/{t}" for t in GRAPH_TOPICS})
        decoders = {t: _check_odometry_schema(client.channels[t]) for t in topics}
        _publish_stream(pubs, topics, 0, 100)  # a client, but nobody watches: the bridge reads nothing
        assert [p.get_subscription_count() for p in pubs.values()] == [0, 0]
        assert bridge.alive(), bridge.log()

        client.subscribe(["/odom"])
        client.start()
        _wait_matched([pubs["/odom"]], 1)  # watched: the bridge reads it now
        streamed: dict[str, dict[str, dict[int, Odometry]]] = {}
        enough = threading.Event()
        publisher = threading.Thread(target=lambda: streamed.update(
            sent=_publish_stream(pubs, topics, 1000, 0, until=enough)))
        publisher.start()  # at 200 Hz, stamps from 5 s on
        time.sleep(0.5)
        client.subscribe(["/sim/ground_truth"])  # a new watcher while /odom is being forwarded
        _wait_matched([pubs["/sim/ground_truth"]], 1)
        time.sleep(1.0)
        enough.set()
        publisher.join()
        time.sleep(0.5)
        sent = streamed["sent"]
        for t in topics:
            _check_stream(client, t, sent[t], decoders[t])
        client.close()
        client = None
        _wait_matched(list(pubs.values()), 0)  # the last watcher left: the bridge stopped reading

        code = bridge.stop(signal.SIGINT)
        log = bridge.log()
        assert code == 0, log
        assert "Traceback" not in log, log
    finally:
        if client is not None:
            client.close()
        bridge.kill()


@pytest.mark.parametrize("ros", [71], indirect=True)
def test_namespaced_bridge_survives_absent_and_vanishing_clients_and_stops_on_sigterm(
        ros: Any, tmp_path: Path) -> None:
    topic = "/uav1/sim/ground_truth"
    pubs = {topic: ros.create_publisher(Odometry, topic, GRAPH_QOS)}
    bridge = Bridge(tmp_path, 71, 18761, "-r", "__ns:=/uav1")
    clients: list[FoxgloveClient] = []
    try:
        _publish_stream(pubs, {topic: 0.0}, 0, 400)  # 2 s without any client (the bridge starts meanwhile)
        assert bridge.alive(), bridge.log()

        first = FoxgloveClient(bridge.port)
        clients.append(first)
        expected = {t if t.startswith("/") else f"/uav1/{t}" for t in (*GRAPH_TOPICS, *(d.name for d in DERIVED))}
        first.await_channels(expected)
        assert set(first.channels) == expected
        decoder = _check_odometry_schema(first.channels[topic])
        first.subscribe([topic, "/uav1/tf_static"])  # latched: each subscriber gets the static transforms
        first.start()
        _wait_matched(list(pubs.values()), 1)
        sent = _publish_stream(pubs, {topic: 0.0}, 1000, 100)
        time.sleep(0.3)
        _check_stream(first, topic, sent[topic], decoder)
        assert len(first.received("/uav1/tf_static")) == 1
        first.drop()  # gone without a goodbye
        _wait_matched(list(pubs.values()), 0)  # noticed: nobody watches, the bridge stopped reading
        _publish_stream(pubs, {topic: 0.0}, 2000, 100)
        assert bridge.alive(), bridge.log()

        second = FoxgloveClient(bridge.port)
        clients.append(second)
        second.await_channels({topic})
        second.subscribe([topic, "/uav1/tf_static"])
        second.start()
        _wait_matched(list(pubs.values()), 1)
        sent = _publish_stream(pubs, {topic: 0.0}, 3000, 100)
        time.sleep(0.3)
        _check_stream(second, topic, sent[topic], decoder)
        [(_, static)] = second.received("/uav1/tf_static")
        [link] = STORE.deserialize_cdr(static, "tf2_msgs/msg/TFMessage").transforms
        assert (link.header.frame_id, link.child_frame_id, link.transform.rotation.w) == ("world", "odom", 1.0)
        second.close()

        code = bridge.stop(signal.SIGTERM)
        log = bridge.log()
        assert code == 0, log
        assert "Traceback" not in log, log
        assert "WARN" not in log, log  # loopback: no exposure warning
    finally:
        for client in clients:
            client.close()
        bridge.kill()


# ---------------------------------------------------------------------------------------------- the layout


def _field_type(type_name: str, path: str) -> str:
    """The ROS type of a message path's field (``.status[0].message`` of a DiagnosticArray: 'string'), walked
    through rosbags' definitions; AssertionError naming the missing field."""
    current: tuple[Any, Any] = (Nodetype.NAME, type_name)
    for name, index in re.findall(r"\.(\w+)((?:\[\d+\])?)", path):
        assert current[0] == Nodetype.NAME, f"{type_name}{path}: '{name}' of a non-message field"
        fields = dict(STORE.fielddefs[current[1]][1])
        assert name in fields, f"{type_name}{path}: no field '{name}' in {current[1]} (fields: {sorted(fields)})"
        current = fields[name]
        if current[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            assert index, f"{type_name}{path}: '{name}' is an array: index it"
            current = current[1][0]
    assert current[0] == Nodetype.BASE, f"{type_name}{path}: ends at a message, not a value"
    return str(current[1][0])


def _layout_uses() -> tuple[dict[str, list[tuple[str, str]]], set[str]]:
    """({topic: [(message path, label)]}, frames) that docs/foxglove/layout.json refers to."""
    layout = json.loads(LAYOUT.read_text())
    topics: dict[str, list[tuple[str, str]]] = {}
    frames: set[str] = set()
    for panel_id, config in layout["configById"].items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            frames.add(config["followTf"])
            frames |= {key.removeprefix("frame:") for key in config["transforms"]}
            frames |= {layer["frameId"] for layer in config["layers"].values() if "frameId" in layer}
            for topic in config["topics"]:
                topics.setdefault(topic, [])
        else:
            assert kind in ("Plot", "StateTransitions"), panel_id
            for series in config["paths"]:
                topic, dot, rest = series["value"].partition(".")
                topics.setdefault(topic, []).append((dot + rest, series["label"]))
    return topics, frames


def test_layout_uses_only_served_topics_existing_fields_and_frames_that_resolve_to_world() -> None:
    layout = json.loads(LAYOUT.read_text())
    panels: list[str] = []

    def leaves(node: Any) -> None:
        if isinstance(node, str):
            panels.append(node)
        else:
            assert node["direction"] in ("row", "column")
            leaves(node["first"])
            leaves(node["second"])

    leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])  # every panel placed, none dangling
    topics, frames = _layout_uses()
    assert set(topics) <= set(SERVED), f"not served by the bridge: {sorted(set(topics) - set(SERVED))}"
    assert {"/controller/ea_diagnostics", "/flight/errors", "/reference/path"} <= set(topics)  # /tf: always read
    fields = {"/controller/ea_diagnostics": EA_DIAGNOSTICS_FIELDS, "/flight/errors": FLIGHT_ERRORS_FIELDS}
    for topic, series in topics.items():
        for path, label in series:
            assert _field_type(SERVED[topic], path) in ("float64", "string"), (topic, path)
            if topic in fields:  # data[i] is the field its label names
                index = int(re.fullmatch(r"\.data\[(\d+)\]", path).group(1))  # type: ignore[union-attr]
                assert fields[topic][index] in label, (topic, path, label)
    plotted = {path for series in topics.values() for path, _ in series}
    assert {".data[1]", ".data[16]"} <= plotted  # ‖Δ(η)‖ and 1 - det Σ̄
    assert {"base_link", "base_link_truth", "reference", "world"} <= frames
    for frame in frames:
        assert chain_to_root(frame)[-1] == "world", frame
    config = layout["configById"]["3D!flight"]
    assert config["followTf"] == "world"
    assert config["topics"]["/reference/path"]["visible"] is True


# ------------------------------------------------------------------------------------ a graph flight, watched


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _decode(client: FoxgloveClient, topic: str) -> list[tuple[int, Any, Any]]:
    """(log time, rosbags message, mcap-ros2 message from the advertised schema) of every frame on ``topic``."""
    channel = client.channels[topic]
    assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == ("cdr", "ros2msg", SERVED[topic])
    assert channel["schema"] == STORE.generate_msgdef(SERVED[topic], ros_version=2)[0]  # rosbags' definition
    decoder = DecoderFactory().decoder_for(
        "cdr", McapSchema(id=1, name=SERVED[topic], encoding="ros2msg", data=channel["schema"].encode()))
    assert decoder is not None
    return [(t, STORE.deserialize_cdr(data, SERVED[topic]), decoder(data)) for t, data in client.received(topic)]


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def test_graph_flight_serves_the_derived_channels_the_layout_shows(tmp_path: Path) -> None:
    """A 1.5 s lockstep flight with the bridge next to it: the client watches every topic of the layout (and
    /odom) once the graph steps; /tf and /tf_static arrive and resolve to world, base_link is the /odom pose it
    came from, controller/ea_diagnostics is the DiagnosticArray as numbers, flight/errors the /tf differences."""
    layout_topics, layout_frames = _layout_uses()
    watch = sorted({*layout_topics, "/tf", "/tf_static", "/odom"})  # a 3D panel always reads /tf, /tf_static
    bridge = Bridge(tmp_path, FLIGHT_DOMAIN, FLIGHT_PORT)
    client = None
    watched: dict[str, float] = {}
    try:
        client = FoxgloveClient(FLIGHT_PORT)
        client.await_channels(set(SERVED))
        client.start()

        def progress(state: Any) -> None:  # watch once the graph steps (a reader may not join its start gate)
            if state.step > 0 and not watched:
                watched["cpu_s"] = _cpu_s(bridge.proc.pid)
                client.subscribe(watch)

        run_graph(with_duration(flight_config("paper_text"), FLIGHT_S), tmp_path / "run", FLIGHT_DOMAIN,
                  progress=progress)
        assert watched, "the flight ended before the sim reported a step"
        time.sleep(0.3)
        cpu_s = _cpu_s(bridge.proc.pid) - watched["cpu_s"]
        client.close()
        code = bridge.stop(signal.SIGINT)
        log = bridge.log()
        assert code == 0 and "Traceback" not in log and "ERROR" not in log, log
        for topic in watch:
            assert client.received(topic), f"nothing received on {topic} (layout topic)"

        links: dict[str, str] = {}  # child -> parent, from what arrived
        [(_, static, static_app)] = _decode(client, "/tf_static")[:1]
        for t, t_app in zip(static.transforms, static_app.transforms, strict=True):
            assert (t.header.frame_id, t.child_frame_id) == (t_app.header.frame_id, t_app.child_frame_id)
            assert (t.transform.rotation.w, t.transform.translation.x) == (1.0, 0.0)
            links[t.child_frame_id] = t.header.frame_id
        poses: dict[tuple[str, int], list[float]] = {}  # (child, stamp) -> pose
        for log_time, msg, app in _decode(client, "/tf"):
            [t] = msg.transforms
            assert app.transforms[0].child_frame_id == t.child_frame_id
            assert app.transforms[0].transform.translation.x == t.transform.translation.x
            assert log_time == _ns(t.header.stamp)
            links[t.child_frame_id] = t.header.frame_id
            tr, rot = t.transform.translation, t.transform.rotation
            poses[(t.child_frame_id, _ns(t.header.stamp))] = [tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w]
        assert links == {link.child: link.parent for link in FRAME_TREE}
        for frame in layout_frames:  # every frame the layout uses resolves to world through what arrived
            chain = [frame]
            while chain[-1] in links:
                chain.append(links[chain[-1]])
            assert chain[-1] == "world", chain

        matched = 0
        for _, data in client.received("/odom"):  # base_link is exactly the pose of the /odom it came from
            odom = deserialize_message(data, Odometry)
            pose = poses.get(("base_link", _ns(odom.header.stamp)))
            if pose is not None:
                p, q = odom.pose.pose.position, odom.pose.pose.orientation
                assert pose == [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
                matched += 1
        assert matched >= 100, f"only {matched} /odom messages had their /tf"

        diagnostics = {t: deserialize_message(data, DiagnosticArray) for t, data in
                       client.received("/controller/diagnostics")}
        compared = 0
        for log_time, msg, app in _decode(client, "/controller/ea_diagnostics"):
            assert msg.layout.dim[0].label == app.layout.dim[0].label == ",".join(EA_DIAGNOSTICS_FIELDS)
            assert list(app.data) == list(msg.data)
            source = diagnostics.get(log_time)
            if source is None:
                continue
            values = {kv.key: kv.value for kv in source.status[0].values}
            row = dict(zip(EA_DIAGNOSTICS_FIELDS, msg.data, strict=True))
            for field, value in row.items():
                if field == "ea":
                    assert value == float(values["mode"] == "ea")
                elif field == "one_minus_det_corr":
                    np.testing.assert_equal(value, 1.0 - float(values["det_corr"]))
                elif values[field] in ("true", "false"):
                    assert value == float(values[field] == "true"), field
                else:
                    np.testing.assert_equal(value, float(values[field]), err_msg=field)
            compared += 1
        assert compared >= 100, f"only {compared} ea_diagnostics had their DiagnosticArray"

        checked = 0
        for log_time, msg, _app in _decode(client, "/flight/errors"):
            row = dict(zip(msg.layout.dim[0].label.split(","), msg.data, strict=True))
            truth, reference, estimate = (poses.get((f, log_time)) for f in ("base_link_truth", "reference",
                                                                             "base_link"))
            if truth is None or reference is None or estimate is None:
                continue
            for axis, i in (("x", 0), ("y", 1), ("z", 2)):
                assert row[f"tracking_{axis}"] == reference[i] - truth[i]
                assert row[f"estimation_{axis}"] == estimate[i] - truth[i]
            checked += 1
        assert checked >= 50, f"only {checked} flight/errors had all three transforms"

        [(_, path, _app)] = _decode(client, "/reference/path")[-1:]
        assert path.header.frame_id == "world" and len(path.poses) >= 10
        stamps = [_ns(p.header.stamp) for p in path.poses]
        assert stamps == sorted(stamps) and all(b - a >= 50_000_000 for a, b in itertools.pairwise(stamps))
        sources = len(poses) + len(diagnostics)  # one /tf per odom, truth or reference message read
        print(f"\nbridge CPU while watched: {cpu_s:.2f} s for {sources} source messages ({len(poses)} /tf, "
              f"{len(diagnostics)} diagnostics; /odom forwarded too): {1e6 * cpu_s / max(sources, 1):.0f} µs each")
    finally:
        if client is not None:
            client.close()
        bridge.kill()
