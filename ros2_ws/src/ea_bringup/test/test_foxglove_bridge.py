"""ea_foxglove (ea_bringup.foxglove_node): the graph's topics over the Foxglove WebSocket protocol.

Real processes: the bridge runs as ``python -m ea_bringup.foxglove_node`` (LOCALHOST discovery,
ROS_DOMAIN_IDs 160-161, ports 18760-18761 on 127.0.0.1 only); this test publishes nav_msgs/Odometry
like the graph does (RELIABLE, KEEP_ALL) from its own rclpy context and reads the stream with a
``websockets`` client speaking the protocol (JSON ``serverInfo``/``advertise``, a ``subscribe`` op,
binary message data: opcode 0x01, uint32 subscription id, uint64 log time, payload, little-endian).

The bridge reads a topic only while a client watches it: checked through the publishers'
subscription counts.  Payloads are checked against rclpy's own deserializer *and* against mcap-ros2-support's decoder
built from the advertised schema text alone (what the Foxglove app does); the schema's dependency
list is checked against rclpy's type introspection.  The SDK (foxglove-sdk 0.30.3) negotiates the
subprotocol ``foxglove.sdk.v1`` (the v1 protocol under its new name; it refuses
``foxglove.websocket.v1`` with HTTP 400).  What the bridge costs a publisher is a benchmark, not a test:
``bench_extra.foxglove_figures`` in scripts/bench_extra.py.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import rclpy
from builtin_interfaces.msg import Time
from ea_bag import message_definition
from ea_bringup.foxglove_node import (
    GRAPH_TOPICS,
    cdr_stamp_ns,
    exposure_warning,
    has_leading_sim_stamp,
    is_loopback_host,
    message_class,
    parse_topic_entries,
)
from mcap.records import Schema as McapSchema
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOL = "foxglove.sdk.v1"
GRAPH_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
RATE_HZ = 200.0
STEP_NS = 5_000_000  # stamps of message i: i * 5 ms (sim time), as the graph stamps t_k = k dt


# ---------------------------------------------------------------------------------------------- helpers


def _env(domain_id: int) -> dict[str, str]:
    assert 160 <= domain_id <= 169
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
    assert schema.startswith(_msg_text("nav_msgs/msg/Odometry"))
    headers = {line[5:] for line in schema.splitlines() if line.startswith("MSG: ")}
    assert headers == _nested_types(Odometry)
    for dep in headers:
        pkg, name = dep.split("/")
        assert f"\n{'=' * 80}\nMSG: {dep}\n{_msg_text(f'{pkg}/msg/{name}')}" in schema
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


@pytest.mark.parametrize("ros", [160], indirect=True)
def test_streams_odometry_round_trip_and_stops_on_sigint(ros: Any, tmp_path: Path) -> None:
    topics = {"/sim/ground_truth": 0.0, "/odom": 0.25}
    pubs = {t: ros.create_publisher(Odometry, t, GRAPH_QOS) for t in topics}
    bridge = Bridge(tmp_path, 160, 18760)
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


@pytest.mark.parametrize("ros", [161], indirect=True)
def test_namespaced_bridge_survives_absent_and_vanishing_clients_and_stops_on_sigterm(
        ros: Any, tmp_path: Path) -> None:
    topic = "/uav1/sim/ground_truth"
    pubs = {topic: ros.create_publisher(Odometry, topic, GRAPH_QOS)}
    bridge = Bridge(tmp_path, 161, 18761, "-r", "__ns:=/uav1")
    clients: list[FoxgloveClient] = []
    try:
        _publish_stream(pubs, {topic: 0.0}, 0, 400)  # 2 s without any client (the bridge starts meanwhile)
        assert bridge.alive(), bridge.log()

        first = FoxgloveClient(bridge.port)
        clients.append(first)
        expected = {t if t.startswith("/") else f"/uav1/{t}" for t in GRAPH_TOPICS}
        first.await_channels(expected)
        assert set(first.channels) == expected
        decoder = _check_odometry_schema(first.channels[topic])
        first.subscribe([topic])
        first.start()
        _wait_matched(list(pubs.values()), 1)
        sent = _publish_stream(pubs, {topic: 0.0}, 1000, 100)
        time.sleep(0.3)
        _check_stream(first, topic, sent[topic], decoder)
        first.drop()  # gone without a goodbye
        _wait_matched(list(pubs.values()), 0)  # noticed: nobody watches, the bridge stopped reading
        _publish_stream(pubs, {topic: 0.0}, 2000, 100)
        assert bridge.alive(), bridge.log()

        second = FoxgloveClient(bridge.port)
        clients.append(second)
        second.await_channels({topic})
        second.subscribe([topic])
        second.start()
        _wait_matched(list(pubs.values()), 1)
        sent = _publish_stream(pubs, {topic: 0.0}, 3000, 100)
        time.sleep(0.3)
        _check_stream(second, topic, sent[topic], decoder)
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
