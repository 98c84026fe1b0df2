"""ea_foxglove: watch a flight live in the Foxglove app (a Foxglove WebSocket bridge of the graph's topics).

How to look while it flies:

1. Start a flight and, next to it (same ROS_DOMAIN_ID, same ROS_AUTOMATIC_DISCOVERY_RANGE), the bridge::

       python -m ea_bringup.foxglove_node                       # ws://127.0.0.1:8765
       python -m ea_bringup.foxglove_node --ros-args -p port:=8766 -r __ns:=/uav1   # a namespaced graph

2. In the Foxglove app: "Open connection" -> "Foxglove WebSocket" -> ``ws://127.0.0.1:8765``.
3. Panels that make sense:

   * Plot: ``/odom.pose.pose.position.x`` with ``/sim/ground_truth.pose.pose.position.x`` (and y, z;
     or ``.twist.twist.linear``): the estimate against the truth, i.e. the estimation error the
     controller flies on.  Log time = header stamp, so the x axis is sim time either way.
   * 3D, display frame ``world`` (the header frame of every pose here; there is no /tf): add
     ``/sim/ground_truth`` and ``/odom``.  They are nav_msgs/Odometry: app versions whose 3D panel
     does not draw that type (the open-source Studio/Lichtblick 3D panel lists PoseStamped and
     PoseWithCovarianceStamped, not Odometry) show nothing for them; ``/position``
     (PoseWithCovarianceStamped, the position fixes with their covariance) always draws.  A Foxglove
     User Script mapping Odometry to geometry_msgs/PoseStamped also works.
   * Raw Messages or Plot of ``/cmd`` (thrust and torques), ``/controller/diagnostics``, ``/sim/step``;
     Log panel: ``/rosout``.

What it does: every topic of ``topics`` is advertised as a Foxglove channel from the start, and read
only while at least one client watches it (subscribed in the app: a panel shows it): a topic nobody
watches has no reader, so it costs the graph nothing.  A watched topic is read serialized
(``raw=True``: never deserialized) with a BEST_EFFORT, KEEP_LAST(10), VOLATILE reader, so it is never
part of the lockstep: a RELIABLE writer does not wait for a best-effort reader's acknowledgements,
and a best-effort reader matches every writer, RELIABLE or not, VOLATILE or TRANSIENT_LOCAL (rcl's
/rosout).  The CDR bytes go unchanged to the Foxglove channel (foxglove-sdk, a Rust server on its
own threads): message encoding ``cdr``, schema name = the ROS type (``nav_msgs/msg/Odometry``),
schema encoding ``ros2msg``, schema data = the full concatenated message definition exactly as
rosbag2 stores it in a bag (so the app decodes it as it decodes a recorded bag).  The channel topic
is the fully resolved ROS name: the default topic names are relative (``sim/ground_truth``), so
``-r __ns:=/uav1`` moves the bridge under ``/uav1``; ``/rosout`` stays absolute (rcl always publishes
it there).  ``topics`` entries are ``name`` (a name of the graph's table, relative or absolute) or
``name:pkg/msg/Type`` for any other topic.  The WebSocket subprotocol is the SDK's
``foxglove.sdk.v1`` (the v1 protocol under its current name; viewers that offer only
``foxglove.websocket.v1``, e.g. older Lichtblick releases, are refused with HTTP 400).

Log time of a forwarded message: its stamp (sim time), read from CDR bytes 4..12 for every type whose
first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time`` (all of the graph's types; for
``/clock`` it is the clock itself).  Messages without one (and ``/rosout``, whose stamps are wall
time) get the latest sim stamp forwarded, i.e. the graph's clock when they arrived, so that the
app's timeline stays on one clock; before any stamp was seen (e.g. /rosout watched alone), the
wall-clock receive time.

Never in the way: the callbacks only read 12 bytes and hand the bytes to the SDK, which queues them
per client (oldest dropped when a client is slow) and returns at once; any error is logged
(throttled) and swallowed.  What remains is CPU: each watched message costs the bridge process a
Python callback, on a machine the graph shares; watch what you need (or narrow ``topics``).  The
bridge's node has no /rosout publisher of its own (``enable_rosout=False``: its log goes to the
console only), so the recorder's end-of-run /rosout drain does not wait for it.  SIGINT/SIGTERM
stop the server and exit 0.

Start-up caveat (the graph's, not the bridge's): a graph node starts stepping once each of its
publishers has *counted* its expected number of matched subscriptions (``expected_subscribers``,
ea_ros.node_support.FlightNode.wait_for_subscribers), and a bridge reader counts like any other.
A topic watched while the graph starts can thus open a node's gate before a real subscriber has
matched; that subscriber misses step 0 and the flight stops with a step timeout (seen in 5 of 6
flights started with every topic already watched; every flight watched only after the sim logged
"all subscribers matched" flew to the end).  Until the gate ignores observers: connect, or open
the panels, once the flight flies, and disconnect before starting the next one.

Anyone who can reach the port sees the flight: ``host`` defaults to 127.0.0.1 and any non-loopback
``host`` is logged as a WARNING.
"""

from __future__ import annotations

import functools
import importlib
import ipaddress
import struct
import sys
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import foxglove
from ea_bag import message_definition
from ea_ros.node_support import spin, spin_node
from ea_ros.topics import PARAMETER_EVENTS, TOPICS
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Every topic of the graph (ea_ros.topics, without /parameter_events): subscription name -> ROS type.
#: Relative names, so that the node namespace (``-r __ns:=/uav1``) applies, ``clock`` included;
#: /rosout stays absolute (rcl publishes every node's log there, whatever its namespace).
GRAPH_TOPICS: dict[str, str] = {topic.name: topic.type_name for topic in TOPICS if topic is not PARAMETER_EVENTS}
#: Types whose leading Time is not sim time (rcl stamps log lines with the system clock).
WALL_CLOCK_STAMPED = frozenset({"rcl_interfaces/msg/Log"})
#: The bridge's reader: never acknowledges, never blocks a writer, keeps only the freshest samples.
BRIDGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
_LEADING_TIME_TYPES = frozenset({"std_msgs/Header", "builtin_interfaces/Time"})
_NS_PER_S = 1_000_000_000


def is_loopback_host(host: str) -> bool:
    """True when binding ``host`` is reachable from this machine only (127.0.0.0/8, ::1, 'localhost')."""
    name = host.strip().strip("[]").lower()
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:  # a host name other than localhost: it may resolve to anything
        return False


def exposure_warning(host: str, port: int) -> str | None:
    """The warning to log when the server would be reachable from other machines, else None."""
    if is_loopback_host(host):
        return None
    return (f"host '{host}' is not a loopback address: anyone who can reach port {port} of this machine "
            f"sees the flight (every bridged topic); use host:=127.0.0.1 unless that is intended")


def parse_topic_entries(entries: Iterable[str], known: Mapping[str, str] = GRAPH_TOPICS) -> list[tuple[str, str]]:
    """``topics`` parameter entries -> [(subscription name, ROS type)], in order, without duplicates.

    An entry is ``name`` (looked up in ``known``, with or without its leading '/') or ``name:pkg/msg/Type``.
    Raises ValueError naming the entry and what is allowed.
    """
    plain = {name.lstrip("/"): type_name for name, type_name in known.items()}
    out: list[tuple[str, str]] = []
    for entry in entries:
        text = entry.strip()
        if not text:
            continue
        name, _, type_name = text.partition(":")
        if not type_name:
            type_name = plain.get(name.lstrip("/"), "")
        if not type_name:
            raise ValueError(f"topics entry '{entry}': unknown topic; allowed: one of {sorted(known)} "
                             f"(relative or absolute) or 'name:pkg/msg/Type'")
        if type_name.count("/") != 2 or not all(type_name.split("/")):
            raise ValueError(f"topics entry '{entry}': type '{type_name}' is not of the form pkg/msg/Type")
        if name not in [n for n, _ in out]:
            out.append((name, type_name))
    if not out:
        raise ValueError("topics: empty; allowed: topic names of the graph or 'name:pkg/msg/Type' entries")
    return out


def first_field_type(definition: str) -> str | None:
    """The type of the first field (not constant) of a ``.msg`` text, e.g. ``std_msgs/Header``."""
    for line in definition.splitlines():
        if line.startswith("MSG: ") or line.startswith("====="):
            return None  # the root message has no field (only dependencies follow)
        code = line.split("#", 1)[0].strip()
        if not code:
            continue
        field_type, _, rest = code.partition(" ")
        if "=" in rest.split(maxsplit=1)[0]:
            continue  # a constant (TYPE NAME=value) occupies no bytes
        return "std_msgs/Header" if field_type == "Header" else field_type
    return None


def has_leading_sim_stamp(type_name: str, definition: str) -> bool:
    """True when CDR bytes 4..12 of ``type_name`` hold a sim-time stamp (a leading Header or Time)."""
    return type_name not in WALL_CLOCK_STAMPED and first_field_type(definition) in _LEADING_TIME_TYPES


def cdr_stamp_ns(data: bytes) -> int | None:
    """The leading ``builtin_interfaces/Time`` of a CDR payload in ns (None when absent or invalid).

    Bytes 0..4 are the encapsulation header (byte 1: 1 little-endian, 0 big-endian); an int32 sec and
    a uint32 nanosec follow at offset 4, aligned, as the first field of the message or of its header.
    """
    if len(data) < 12:
        return None
    sec, nanosec = struct.unpack_from("<iI" if data[1] & 1 else ">iI", data, 4)
    if sec < 0 or nanosec >= _NS_PER_S:
        return None
    return sec * _NS_PER_S + nanosec


def message_class(type_name: str) -> Any:
    """The rclpy message class of ``pkg/msg/Type`` (ValueError naming the type if not installed)."""
    pkg, kind, name = type_name.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"topics: type '{type_name}' is not an installed message type ({err})") from None


@dataclass
class _Route:
    """One bridged topic: ROS name as given and resolved, type, stamped or not, channel, reader if watched."""

    name: str
    topic: str
    type_name: str
    stamped: bool
    channel: foxglove.Channel
    subscription: Any = None


class _Watchers(foxglove.ServerListener):
    """Foxglove server listener: which clients watch which channel (called on the SDK's threads).

    It only records (and counts changes in ``version``); the node's spin loop makes and drops the
    subscriptions (rclpy's EventsExecutor has no guard conditions to wake it with).
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.clients: dict[int, set[int]] = {}  # channel id -> ids of the clients subscribed to it
        self.version = 0

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.clients.setdefault(channel.id, set()).add(client.id)
            self.version += 1

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.clients.get(channel.id, set()).discard(client.id)
            self.version += 1

    def watched(self) -> tuple[int, dict[int, int]]:
        """(version, channel id -> number of clients watching it), channels with at least one client."""
        with self.lock:
            return self.version, {channel: len(clients) for channel, clients in self.clients.items() if clients}


def _descriptor(name: str, kind: int, text: str, **extra: Any) -> ParameterDescriptor:
    """A read-only parameter descriptor (the bridge reads its parameters once, at start)."""
    return ParameterDescriptor(name=name, type=kind, description=text, read_only=True, **extra)


class FoxgloveBridgeNode(Node):
    """Streams the graph's topics, as CDR with their ros2msg schemas, over the Foxglove WebSocket protocol.

    Every topic is advertised from the start; the ROS reader of a topic exists only while at least
    one client watches it, so topics nobody looks at cost the graph nothing (no reader to send to).
    """

    def __init__(self) -> None:
        super().__init__("ea_foxglove", enable_rosout=False)
        self.port = self.declare_parameter("port", 8765, _descriptor(
            "port", ParameterType.PARAMETER_INTEGER, "TCP port of the Foxglove WebSocket server (0: any free one)",
            integer_range=[IntegerRange(from_value=0, to_value=65535, step=1)])).value
        self.host = self.declare_parameter("host", "127.0.0.1", _descriptor(
            "host", ParameterType.PARAMETER_STRING,
            "address to bind; anything but loopback lets other machines watch the flight")).value
        entries = self.declare_parameter("topics", list(GRAPH_TOPICS), _descriptor(
            "topics", ParameterType.PARAMETER_STRING_ARRAY,
            "topics to bridge: names of the graph (relative names follow the node namespace) "
            "or 'name:pkg/msg/Type'")).value
        warning = exposure_warning(self.host, self.port)
        if warning:
            self.get_logger().warning(warning)
        self.clock_ns: int | None = None  # latest sim stamp seen: log time of unstamped messages
        self.foxglove_context = foxglove.Context()  # private: nothing else in the process logs to this server
        self.routes: list[_Route] = []
        for name, type_name in parse_topic_entries(entries):
            message_class(type_name)  # fail at start, naming the type, if it is not installed
            definition = message_definition(type_name)
            topic = self.resolve_topic_name(name)
            schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=definition.encode("utf-8"))
            channel = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self.foxglove_context)
            self.routes.append(_Route(name, topic, type_name, has_leading_sim_stamp(type_name, definition), channel))
        self.watchers = _Watchers()
        self.followed_version = 0
        try:
            server = foxglove.start_server(name="ea_foxglove", host=self.host, port=self.port,
                                           context=self.foxglove_context, server_listener=self.watchers)
        except Exception as err:  # port taken, address not local, ...
            raise RuntimeError(f"cannot serve Foxglove WebSocket on {self.host}:{self.port}: {err}") from None
        self.server: foxglove.WebSocketServer | None = server
        self.get_logger().info(f"Foxglove WebSocket on ws://{self.host}:{server.port} "
                               f"({len(self.routes)} topics: {', '.join(r.topic for r in self.routes)})")

    def follow_watchers(self) -> None:
        """Read the topics clients watch, drop the others (executor thread, between callbacks)."""
        if self.watchers.version == self.followed_version:
            return
        self.followed_version, watched = self.watchers.watched()
        for index, route in enumerate(self.routes):
            clients = watched.get(route.channel.id(), 0)
            if clients and route.subscription is None:
                route.subscription = self.create_subscription(
                    message_class(route.type_name), route.name, functools.partial(self._forward, index),
                    BRIDGE_QOS, raw=True)
                self.get_logger().info(f"reading {route.topic}: {clients} client(s) watching")
            elif not clients and route.subscription is not None:
                self.destroy_subscription(route.subscription)
                route.subscription = None
                self.get_logger().info(f"stopped reading {route.topic}: nobody watching")

    def _forward(self, index: int, data: bytes) -> None:
        """Subscription callback: hand the CDR bytes to the SDK (never blocks, never raises)."""
        try:
            route = self.routes[index]
            stamp = cdr_stamp_ns(data) if route.stamped else None
            if stamp is not None:
                self.clock_ns = stamp
            elif self.clock_ns is not None:
                stamp = self.clock_ns
            else:
                stamp = time.time_ns()
            route.channel.log(data, log_time=stamp)
        except Exception as err:  # a bridge must not take the node down: report and go on
            self.get_logger().error(f"forwarding topic #{index}: {type(err).__name__}: {err}",
                                    throttle_duration_sec=5.0)

    def run(self, executor: Any) -> int:
        """Spin until SIGINT/SIGTERM (ea_ros.node_support.spin ends the loop between callbacks), then 0."""
        try:
            while self.context.ok():
                self.follow_watchers()
                spin(executor, 0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return 0

    def close(self) -> None:
        """Stop the server and close the channels (idempotent; spin_node calls it on every exit)."""
        server = getattr(self, "server", None)
        if server is not None:
            self.server = None
            server.stop()
            for route in self.routes:
                route.channel.close()


def main(args: Sequence[str] | None = None) -> int:
    return spin_node(FoxgloveBridgeNode, "ea_foxglove", list(args) if args is not None else None)


if __name__ == "__main__":
    sys.exit(main())
