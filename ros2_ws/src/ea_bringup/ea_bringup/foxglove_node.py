"""ea_foxglove: watch a flight live in the Foxglove app (a Foxglove WebSocket bridge of the graph's topics).

How to look while it flies:

1. Start a flight and, next to it (same ROS_DOMAIN_ID, same ROS_AUTOMATIC_DISCOVERY_RANGE), the bridge::

       python -m ea_bringup.foxglove_node                       # ws://127.0.0.1:8765
       python -m ea_bringup.foxglove_node --ros-args -p port:=8766 -r __ns:=/uav1   # a namespaced graph

2. In the Foxglove app: "Open connection" -> "Foxglove WebSocket" -> ``ws://127.0.0.1:8765``.
3. Layouts -> "Import from file..." -> ``docs/foxglove/layout.json`` (how: docs/foxglove/README.md): a 3D
   panel in ``world`` with the estimate (``base_link``), the truth (``base_link_truth``), the reference
   frame and path; plots of the tracking and estimation errors, ‖Δ(η)‖ and 1 − det Σ̄; the mode.
   Other panels that make sense: Plot of ``/odom.pose.pose.position.x`` with
   ``/sim/ground_truth.pose.pose.position.x`` (log time = header stamp, so the x axis is sim time);
   Raw Messages of ``/cmd``, ``/controller/diagnostics``, ``/sim/step``; Log panel: ``/rosout``.
   The 3D panel draws poses from /tf (below): nav_msgs/Odometry itself is not drawn by every app
   version (the open-source Studio/Lichtblick 3D panel lists PoseStamped, PoseWithCovarianceStamped,
   Path, not Odometry); ``/position`` (the position fixes with their covariance) draws too.

Derived channels (ea_bringup.derived_topics, computed here from the graph's payloads):

* ``/tf`` (tf2_msgs/msg/TFMessage): odom → base_link from /odom, world → base_link_truth from
  /sim/ground_truth, world → reference from /reference, each stamped with its source's stamp (the
  REP-105 frame tree of ea_ros.frames); ``/tf_static``: world → odom (identity), sent to every client
  when it subscribes (latched; the clients already subscribed get it again, harmless for a static
  transform).
* ``/controller/ea_diagnostics`` (std_msgs/msg/Float64MultiArray): the controller's diagnostics
  vector as numbers, field order in ``layout.dim[0].label`` (det_corr, delta_norm, ea, saturated, ...,
  gain_scale, one_minus_det_corr), from /controller/diagnostics (DiagnosticArray strings, unchanged).
* ``/flight/errors`` (Float64MultiArray): tracking error ξ_ref − ξ and estimation error ξ̂ − ξ with
  their norms at each control instant, from /reference, /sim/ground_truth and /odom paired by stamp.
* ``/reference/path`` (nav_msgs/msg/Path): the reference positions so far (one per 50 ms of reference
  time), re-sent every 250 ms of reference time.

Why /tf is derived here and not published by the nodes: this environment's ROS 2 comes from PyPI
wheels without tf2_msgs (no Python message class, no typesupport), so no rclpy node can create a
/tf publisher over DDS; the bridge needs none: it sends CDR it encodes itself (ea_ros.frames) with
the schema text from rosbags' Jazzy type store.  With a system ROS 2 install that has tf2_msgs, the
estimator, the sim and the reference node could publish /tf (and a latched /tf_static) directly,
for every ROS tool on the domain (rviz2, tf2_echo), from the same encoders; the recorder can write
the same derived topics into a bag (``DerivedTopics.derive``).  A derived channel's sources are read
only while a client watches it, exactly like a forwarded topic (below): nothing changes for the
graph, in lockstep or not.

What it does: every topic of ``topics`` (and every derived channel) is advertised as a Foxglove
channel from the start, and read only while at least one client watches it or a channel derived from
it (subscribed in the app: a panel shows it): a topic nobody watches has no reader, so it costs the
graph nothing.  A watched topic is read serialized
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
``name:pkg/msg/Type`` for any other topic; the derived channels are always served, relative like the
graph's names (``-r __ns:=/uav1`` gives ``/uav1/tf``).
The WebSocket subprotocol is the SDK's ``foxglove.sdk.v1`` (the v1 protocol under its current name;
viewers that offer only ``foxglove.websocket.v1``, e.g. older Lichtblick releases, are refused with
HTTP 400).

Log time of a forwarded message: its stamp (sim time), read from CDR bytes 4..12 for every type whose
first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time`` (all of the graph's types; for
``/clock`` it is the clock itself).  Messages without one (and ``/rosout``, whose stamps are wall
time) get the latest sim stamp forwarded, i.e. the graph's clock when they arrived, so that the
app's timeline stays on one clock; before any stamp was seen (e.g. /rosout watched alone), the
wall-clock receive time.

Never in the way: the callbacks only read 12 bytes (and, for a watched derived channel, decode and
encode a few dozen: 5-50 µs per source message, see ea_bringup.derived_topics) and hand the bytes to
the SDK, which queues them per client (oldest dropped when a client is slow) and returns at once; any error is logged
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
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import foxglove
from ea_bag import message_definition
from ea_ros.frames import tf_static_payload
from ea_ros.node_support import spin, spin_node
from ea_ros.topics import PARAMETER_EVENTS, TOPICS
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ea_bringup.derived_topics import DERIVED, TF_STATIC, DerivedTopics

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
    """One bridged topic: ROS name as given and resolved, type, stamped or not, channel."""

    name: str
    topic: str
    type_name: str
    stamped: bool
    channel: foxglove.Channel


@dataclass
class _Source:
    """One ROS topic the bridge may read: for its own channel (``route``) and/or for derived channels (``feeds``).

    ``forward`` and ``outputs`` say what a message does now (set by follow_watchers, read by the callback, both
    on the executor thread); the subscription exists while either is non-empty.
    """

    name: str  # subscription name (relative names follow the node namespace)
    topic: str  # resolved
    type_name: str
    stamped: bool
    route: _Route | None = None
    feeds: frozenset[str] = frozenset()  # derived channels (relative names) computed from it
    forward: bool = False
    outputs: frozenset[str] = frozenset()
    subscription: Any = None


class _Watchers(foxglove.ServerListener):
    """Foxglove server listener: which clients watch which channel (called on the SDK's threads).

    It only records (and counts changes in ``version``); the node's spin loop makes and drops the
    subscriptions (rclpy's EventsExecutor has no guard conditions to wake it with).  ``on_subscribe_hooks``:
    channel id -> a callable run (on the SDK's thread) each time a client subscribes to that channel, once the
    subscription is in place (the SDK registers it before it calls the listener): how /tf_static is latched.
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.clients: dict[int, set[int]] = {}  # channel id -> ids of the clients subscribed to it
        self.version = 0
        self.on_subscribe_hooks: dict[int, Callable[[], None]] = {}

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.clients.setdefault(channel.id, set()).add(client.id)
            self.version += 1
        hook = self.on_subscribe_hooks.get(channel.id)
        if hook is not None:
            hook()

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


def _schema(type_name: str) -> tuple[foxglove.Schema, str]:
    """The ros2msg schema of a type (its definition from rosbags' Jazzy type store, as a bag holds it)."""
    definition = message_definition(type_name)
    return foxglove.Schema(name=type_name, encoding="ros2msg", data=definition.encode("utf-8")), definition


class FoxgloveBridgeNode(Node):
    """Streams the graph's topics, as CDR with their ros2msg schemas, over the Foxglove WebSocket protocol,
    plus the derived channels (/tf, /tf_static, numeric diagnostics, errors, the reference path).

    Every channel is advertised from the start; the ROS reader of a topic exists only while at least one
    client watches it or a channel derived from it, so what nobody looks at costs the graph nothing.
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
        self.sources: dict[str, _Source] = {}  # resolved topic -> source
        for name, type_name in parse_topic_entries(entries):
            message_class(type_name)  # fail at start, naming the type, if it is not installed
            topic = self.resolve_topic_name(name)
            if topic in self.sources:
                self.get_logger().warning(f"topics entry '{name}': {topic} is bridged already; entry ignored")
                continue
            schema, definition = _schema(type_name)
            channel = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self.foxglove_context)
            route = _Route(name, topic, type_name, has_leading_sim_stamp(type_name, definition), channel)
            self.routes.append(route)
            self.sources[topic] = _Source(name, topic, type_name, route.stamped, route)
        derived_names = [topic.name for topic in DERIVED]  # all of them: each costs nothing until watched
        # /tf_static goes out when a client subscribes (below), never through derive()
        self.deriver = DerivedTopics([n for n in derived_names if n != TF_STATIC], self.get_namespace())
        self.derived_channels: dict[str, foxglove.Channel] = {}  # relative derived name -> channel
        self._derived_by_topic = {resolved: name for name, resolved in self.deriver.names.items()}
        by_name = {topic.name: topic for topic in DERIVED}
        for name in derived_names:
            schema, _ = _schema(by_name[name].type_name)
            self.derived_channels[name] = foxglove.Channel(
                self.deriver.names[name], schema=schema, message_encoding="cdr", context=self.foxglove_context)
            for source_name in by_name[name].sources:
                topic = self.resolve_topic_name(source_name)
                if topic not in self.sources:
                    type_name = GRAPH_TOPICS[source_name]
                    self.sources[topic] = _Source(source_name, topic, type_name,
                                                  has_leading_sim_stamp(type_name, message_definition(type_name)))
                self.sources[topic].feeds |= {name}
        self.watchers = _Watchers()
        if TF_STATIC in self.derived_channels:
            self.watchers.on_subscribe_hooks[self.derived_channels[TF_STATIC].id()] = self._send_static
        self.followed_version = 0
        try:
            server = foxglove.start_server(name="ea_foxglove", host=self.host, port=self.port,
                                           context=self.foxglove_context, server_listener=self.watchers)
        except Exception as err:  # port taken, address not local, ...
            raise RuntimeError(f"cannot serve Foxglove WebSocket on {self.host}:{self.port}: {err}") from None
        self.server: foxglove.WebSocketServer | None = server
        served = [r.topic for r in self.routes] + [self.deriver.names[n] for n in self.derived_channels]
        self.get_logger().info(f"Foxglove WebSocket on ws://{self.host}:{server.port} "
                               f"({len(served)} channels: {', '.join(served)})")

    def follow_watchers(self) -> None:
        """Read the topics clients watch (directly or through a derived channel), drop the others (executor
        thread, between callbacks)."""
        if self.watchers.version == self.followed_version:
            return
        self.followed_version, watched = self.watchers.watched()
        derived_watched = frozenset(name for name, channel in self.derived_channels.items() if channel.id() in watched)
        for source in self.sources.values():
            source.forward = source.route is not None and source.route.channel.id() in watched
            source.outputs = source.feeds & derived_watched
            readers = ([f"{watched[source.route.channel.id()]} client(s)"] if source.forward and source.route else [])
            readers += sorted(self.deriver.names[n] for n in source.outputs)
            if (source.forward or source.outputs) and source.subscription is None:
                source.subscription = self.create_subscription(
                    message_class(source.type_name), source.name, functools.partial(self._forward, source.topic),
                    BRIDGE_QOS, raw=True)
                self.get_logger().info(f"reading {source.topic}: for {', '.join(readers)}")
            elif not (source.forward or source.outputs) and source.subscription is not None:
                self.destroy_subscription(source.subscription)
                source.subscription = None
                self.get_logger().info(f"stopped reading {source.topic}: nobody watching")

    def _forward(self, topic: str, data: bytes) -> None:
        """Subscription callback: hand the CDR bytes (and what is derived from them) to the SDK (never blocks,
        never raises)."""
        try:
            source = self.sources[topic]
            stamp = cdr_stamp_ns(data) if source.stamped else None
            if stamp is not None:
                self.clock_ns = stamp
            elif self.clock_ns is not None:
                stamp = self.clock_ns
            else:
                stamp = time.time_ns()
            if source.forward and source.route is not None:
                source.route.channel.log(data, log_time=stamp)
            if source.outputs:
                channels = self.derived_channels
                for name, payload in self.deriver.derive(topic, stamp, data, source.outputs):
                    channels[self._derived_by_topic[name]].log(payload, log_time=stamp)
        except Exception as err:  # a bridge must not take the node down: report and go on
            self.get_logger().error(f"forwarding {topic}: {type(err).__name__}: {err}", throttle_duration_sec=5.0)

    def _send_static(self) -> None:
        """/tf_static to the clients subscribed to it (SDK thread, when one subscribes): latched by re-sending."""
        try:
            stamp = self.clock_ns if self.clock_ns is not None else time.time_ns()
            self.derived_channels[TF_STATIC].log(tf_static_payload(), log_time=stamp)
        except Exception as err:  # never raise into the SDK
            self.get_logger().error(f"sending /tf_static: {type(err).__name__}: {err}", throttle_duration_sec=5.0)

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
            for channel in self.derived_channels.values():
                channel.close()


def main(args: Sequence[str] | None = None) -> int:
    return spin_node(FoxgloveBridgeNode, "ea_foxglove", list(args) if args is not None else None)


if __name__ == "__main__":
    sys.exit(main())
