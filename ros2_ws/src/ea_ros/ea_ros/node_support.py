"""The rclpy side every node of the flight graph shares: QoS, parameter declaration, raw wire I/O, serving.

Only the ``*_node.py`` modules import this (it imports rclpy). A :class:`FlightNode` declares the
schema sections it reads (with ``ParameterDescriptor``s built from the config dataclasses), the graph
parameters of its role, publishes pre-built CDR payloads (``ea_ros.protocol``) and subscribes raw:
a received payload is decoded to its float vector, its stamp put on the step grid and validated
(``ea_ros.validation``) before the node's handler sees ``(k, values)``.
"""

from __future__ import annotations

import gc
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from ea_bag.errors import PayloadLayoutError
from ea_model.config import FieldSpecs, Sections, allowed_text, from_params, sections_specs
from ea_model.settings import RunSettings
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ea_ros.protocol import layouts, step_of_stamp
from ea_ros.topics import BY_NAME, CLOCK, REAL_TIME_DEPTH, SIM_TIME_ROLES, Qos, Role, Topic
from ea_ros.validation import MessageGuard, validate

LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
REAL_TIME_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=REAL_TIME_DEPTH,
                           reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
ROSOUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
SYSTEM_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


def qos_for(topic: Topic, real_time: bool) -> QoSProfile:
    """The QoS of ``topic`` (see ea_ros.topics.Qos)."""
    if topic.qos == Qos.ROSOUT:
        return ROSOUT_QOS
    if topic.qos == Qos.SYSTEM:
        return SYSTEM_QOS
    return REAL_TIME_QOS if real_time else LOCKSTEP_QOS


#: Environment variable (set by the graph supervisor for every child): how many /parameter_events
#: subscriptions (the recorder's) must match before a node declares its parameters, so that their
#: events are recorded. rcl's /parameter_events publishers are VOLATILE: events published before the
#: match are lost.
PARAMETER_EVENT_SUBSCRIBERS_ENV = "EA_PARAMETER_EVENT_SUBSCRIBERS"

#: Node names of the flight graph's processes (whose subscriptions count at start-up).
_GRAPH_NODES = ("ea_sim", "ea_estimator", "ea_reference", "ea_controller", "ea_recorder", "ea_replay")
INPUTS_SUFFIX = "_inputs"
"""Real time: a node's subscriptions live on a companion node ``<name>_inputs`` that no executor serves (polled)."""
GRAPH_NODE_NAMES = frozenset({*_GRAPH_NODES, *(name + INPUTS_SUFFIX for name in _GRAPH_NODES)})

GRAPH_PARAMETERS: dict[str, tuple[Any, str]] = {
    "expected_subscribers": (
        [""], "per published topic 'topic:count': start only when that many subscriptions matched"
    ),
    "startup_timeout_s": (30.0, "give up when the expected subscribers have not matched by then [s]"),
    "step_timeout_s": (10.0, "give up when a step's inputs have not arrived by then [s]"),
    "real_time": (False, "pace the flight to the wall clock (otherwise lockstep, as fast as the graph allows)"),
    "floor": (False, "bench floor mode: the same topics, messages and waits with the computation removed"),
}


def graph_subscriptions(node: Node, publisher: Publisher, resolved_topic: str) -> int:
    """A lower bound on the subscriptions of the flight's own nodes (same namespace) matched to ``publisher``.

    Observers (the Foxglove bridge, ``ros2 topic echo``) and the nodes of another graph in the same domain
    (another namespace; /parameter_events is global) must never count: the publisher's matched count
    minus every foreign subscription discovered, and at most the graph's own subscriptions discovered.
    """
    infos = node.get_subscriptions_info_by_topic(resolved_topic)
    namespace = node.get_namespace()
    own = sum(1 for info in infos if info.node_name in GRAPH_NODE_NAMES and info.node_namespace == namespace)
    foreign = len(infos) - own
    return max(min(publisher.get_subscription_count() - foreign, own), 0)


def wait_for_parameter_event_subscribers(node: Node, timeout_s: float = 30.0) -> bool:
    """Block until $EA_PARAMETER_EVENT_SUBSCRIBERS subscriptions of the node's own graph (its recorder, same
    namespace) matched /parameter_events (no spin needed: the graph cache is kept by the middleware)."""
    wanted = int(os.environ.get(PARAMETER_EVENT_SUBSCRIBERS_ENV, "0") or 0)
    publisher = getattr(node, "_parameter_event_publisher", None)
    if wanted <= 0 or publisher is None:
        return True
    deadline = time.monotonic() + timeout_s
    while (have := graph_subscriptions(node, publisher, "/parameter_events")) < wanted:
        if _STOP_REQUESTS:  # stopped while starting (the recorder may be gone already)
            raise KeyboardInterrupt(f"signal {_STOP_REQUESTS[0]}")
        if time.monotonic() > deadline:
            node.get_logger().warning(f"/parameter_events: {have}/{wanted} subscribers of the graph after "
                                      f"{timeout_s:g} s; declaring anyway")
            return False
        time.sleep(0.005)
    return True


_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_ARRAY_TYPES = {bool: ParameterType.PARAMETER_BOOL_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                float: ParameterType.PARAMETER_DOUBLE_ARRAY, str: ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(name: str, default: Any, meta: Mapping[str, Any]) -> ParameterDescriptor:
    """A ParameterDescriptor from the dataclass spec metadata (description, range, read-only)."""
    desc = ParameterDescriptor(name=name)
    kind = type(default[0]) if isinstance(default, list) and default else type(default)
    desc.type = (_ARRAY_TYPES if isinstance(default, list) else _TYPES).get(kind, ParameterType.PARAMETER_NOT_SET)
    text = str(meta.get("description", ""))
    if meta.get("minimum") is not None or meta.get("maximum") is not None or meta.get("choices"):
        text += f" (allowed: {allowed_text(meta)})"
    desc.description = text
    desc.read_only = bool(meta.get("read_only", True))
    if meta.get("choices"):
        desc.additional_constraints = "one of: " + ", ".join(str(c) for c in meta["choices"])
    lo, hi = meta.get("minimum"), meta.get("maximum")
    if not isinstance(default, list) and (lo is not None or hi is not None):
        if kind is float:
            desc.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if lo is None else float(lo), to_value=math.inf if hi is None else float(hi),
                step=0.0)]
        elif kind is int:
            desc.integer_range = [IntegerRange(
                from_value=-(2**62) if lo is None else int(lo), to_value=2**62 if hi is None else int(hi), step=1)]
    return desc


def declare_specs(node: Node, specs: FieldSpecs) -> dict[str, Any]:
    """Declare every ``{name: (default, metadata)}`` parameter; return the flat values it got."""
    flat: dict[str, Any] = {}
    for name, (default, meta) in specs.items():
        value = node.declare_parameter(name, default, descriptor(name, default, meta)).value
        flat[name] = list(value) if isinstance(value, list | tuple) or hasattr(value, "tolist") else value
    return flat


def parse_expected(items: list[str]) -> dict[str, int]:
    """['odom:3', ...] → {'odom': 3}."""
    out = {}
    for item in items:
        if item:
            topic, _, count = item.rpartition(":")
            out[topic] = int(count)
    return out


Handler = Callable[[int, np.ndarray], None]

_STOP_REQUESTS: list[int] = []  # signals received (SIGINT/SIGTERM): the node ends at its next spin


def spin(executor: Any, timeout_sec: float) -> None:
    """One ``executor.spin_once``, then end the node (KeyboardInterrupt) if a stop signal arrived meanwhile.

    The signal handler only records the request, so a stop never interrupts a subscription callback
    half-way (no 'Exception in callback' traceback); it takes effect here, between callbacks.
    """
    executor.spin_once(timeout_sec=timeout_sec)
    if _STOP_REQUESTS:
        raise KeyboardInterrupt(f"signal {_STOP_REQUESTS[0]}")


REAL_TIME_POLL_S = 0.0001
"""Real time: how long a polling node whose inputs are all taken sleeps before it polls them again [s]."""

RawInputs = list[tuple[Any, Callable[[bytes], None]]]
"""Raw subscriptions with the callback each payload goes to."""


def take_pending(inputs: RawInputs) -> int:
    """Take every pending message of each raw subscription directly and hand it to its callback; the count.

    This is what rclpy's executors do for a ready subscription (``handle.take_message``), without their
    per-event cost (see :meth:`FlightNode.poll`); the executor's later events for these messages find none.
    """
    taken = 0
    for subscription, on_payload in inputs:
        while True:
            with subscription.handle:
                message = subscription.handle.take_message(subscription.msg_type, True)
            if message is None:
                break
            on_payload(message[0])
            taken += 1
    return taken


def inputs_node(node: Node) -> Node:
    """The companion node that holds ``node``'s subscriptions in real time (same context and namespace; no
    parameter services, no /rosout, no global arguments: it declares nothing and never runs on an executor)."""
    import rclpy

    return rclpy.create_node(node.get_name() + INPUTS_SUFFIX, namespace=node.get_namespace(), context=node.context,
                             use_global_arguments=False, start_parameter_services=False, enable_rosout=False)


class FlightNode(Node):
    """A node of the flight graph: schema parameters, graph parameters, raw wire I/O, lockstep serving.

    Subclasses build their ROS-free component from ``self.flat`` (the declared parameter values),
    create publishers with :meth:`advertise` and subscriptions with :meth:`listen`, implement
    ``_advance()`` (do every step whose inputs are complete, stamping ``last_progress``; a no-op until
    ``ready``), call :meth:`poke` from their handlers once an input is buffered, and call :meth:`serve`
    from ``run``.

    Lockstep: ``poke`` advances at once (each input may complete a step). Real time: handlers only
    buffer; the message that woke the node is followed by *every* message already pending (:meth:`poll`),
    then the node advances once — a node that fell behind processes its whole backlog in one step over the
    batch and acts on the newest state instead of working through stale steps one callback at a time (the
    lag of a burst does not persist).
    """

    ready: bool = False
    #: Real time: True = the node polls its inputs itself (the sim, which paces the flight: they live on an
    #: :func:`inputs_node`); False = the executor wakes the node at a message and it then takes every other
    #: pending one at once (:meth:`poll`) before it advances once.
    polls_inputs: bool = False
    real_time_poll_s: float = REAL_TIME_POLL_S  # real time, polling node: sleep between polls [s]

    def __init__(self, node_name: str, sections: Sections, extra: FieldSpecs | None = None) -> None:
        super().__init__(node_name)
        wait_for_parameter_event_subscribers(self)
        self.flat = declare_specs(self, {**sections_specs(sections), **(extra or {})})
        self.graph: dict[str, Any] = {}
        for name, (default, text) in GRAPH_PARAMETERS.items():
            self.graph[name] = self.declare_parameter(name, default, ParameterDescriptor(
                name=name, description=text, read_only=True)).value
        self.graph["expected_subscribers"] = parse_expected(list(self.graph["expected_subscribers"]))
        self.real_time = bool(self.graph["real_time"])
        self.floor = bool(self.graph["floor"])
        self.source = f"{node_name} parameters"
        self.dt = from_params(RunSettings, self.flat, "", self.source).dt
        self.layouts = layouts()
        self.guard = MessageGuard(self.get_logger())
        self.pubs: dict[str, Publisher] = {}
        self.published: Counter[str] = Counter()
        self.batches = 0  # real time: advances, each over every input pending at the time
        self._advance_requested = False
        self._raw_inputs: RawInputs = []
        # Real time: a polling node keeps its inputs on a companion node the executor does not serve (no event
        # per message is ever queued: rclpy's EventsExecutor runs one event per spin).
        self.inputs_node = inputs_node(self) if self.real_time and self.polls_inputs else None
        self._taking = False
        self.last_progress = time.monotonic()

    # ------------------------------------------------------------------ wire

    def advertise(self, topic: Topic, message_type: type) -> Publisher:
        """A publisher of ``topic`` (its QoS by the run mode); publish payloads with :meth:`send`."""
        publisher = self.create_publisher(message_type, topic.name, qos_for(topic, self.real_time))
        self.pubs[topic.name] = publisher
        return publisher

    def send(self, topic: Topic, payload: bytes) -> None:
        """Publish a pre-built CDR payload on ``topic`` and count it."""
        self.pubs[topic.name].publish(payload)
        self.published[topic.name] += 1

    def listen(self, topic: Topic, message_type: type, kind: str | None, handler: Handler) -> None:
        """Subscribe raw to ``topic``: each payload is decoded with the topic's layout, its stamp put on the step
        grid and (with ``kind``) validated; a bad message is dropped and counted, a good one goes to
        ``handler(k, values)``. Topics without a fixed layout hand the raw payload to ``handler(0, payload)``."""
        layout = self.layouts.get(topic.name)
        name = topic.name
        guard = self.guard
        dt = self.dt

        def on_payload(payload: bytes) -> None:
            if layout is None:
                handler(0, payload)  # type: ignore[arg-type]
                return
            try:
                stamp, values = layout.decode(payload)
            except PayloadLayoutError as err:
                guard.drop(name, str(err).split(": ", 1)[-1])
                return
            try:
                k = step_of_stamp(stamp, dt)
            except ValueError as err:
                guard.drop(name, str(err))
                return
            if kind is not None:
                reason = validate(kind, values, layout.field_names)
                if reason:
                    guard.drop(name, reason)
                    return
            handler(k, values)

        def on_message(payload: bytes) -> None:  # real time, woken by the executor: take the whole backlog
            on_payload(payload)
            if self._taking:
                return
            self._taking = True
            try:
                self.poll()
            finally:
                self._taking = False
            self._advance_if_requested()

        owner = self if self.inputs_node is None else self.inputs_node
        callback = on_message if self.real_time and self.inputs_node is None else on_payload
        subscription = owner.create_subscription(message_type, topic.name, callback, qos_for(topic, self.real_time),
                                                 raw=True)
        self._raw_inputs.append((subscription, on_payload))

    def poll(self) -> int:
        """Take every pending message of every subscription directly (no executor); the number taken.

        Real time on a small machine: rclpy's EventsExecutor costs ~40 µs per message event, and once a node
        is behind it works through its backlog one event per spin; a direct take costs ~23 µs per message and
        ~4 µs when there is none, and takes a whole backlog at once; the executor's later events for messages
        taken here find nothing (~11 µs each, in C++). Measured here.
        """
        return take_pending(self._raw_inputs)

    # ------------------------------------------------------------------ serving

    def matched_subscribers(self, topic: str) -> int:
        """A lower bound on the subscriptions of the flight's own nodes (same namespace) matched to ``topic``.

        Observers (the Foxglove bridge, ``ros2 topic echo``) must never make a node start before the
        graph's own subscribers matched: the publisher's matched count minus every foreign subscription
        discovered, and at most the graph's own subscriptions discovered.
        """
        return graph_subscriptions(self, self.pubs[topic], self.resolve_topic_name(topic))

    def wait_for_subscribers(self, executor: Any) -> None:
        """Spin until every publisher has its expected number of matched subscriptions of the graph's nodes
        (RuntimeError naming the topics still short at the timeout)."""
        expected = self.graph["expected_subscribers"]
        timeout_s = self.graph["startup_timeout_s"]
        deadline = time.monotonic() + timeout_s
        while True:
            missing = {}
            for topic, n in expected.items():
                if topic in self.pubs:
                    have = self.matched_subscribers(topic)
                    if have < n:
                        missing[topic] = (have, n)
            if not missing:
                # Everything alive now lives for the whole flight: keep it out of the cyclic collector,
                # whose full passes over it would otherwise pause a real-time step by milliseconds.
                gc.collect()
                gc.freeze()
                return
            if time.monotonic() > deadline:
                text = ", ".join(f"{t} ({have}/{n} subscribers)" for t, (have, n) in sorted(missing.items()))
                absent = self._absent_subscribers(missing)
                hint = (f"; not in the graph: {', '.join(absent)} (not started, hung or crashed: see its log)"
                        if absent else "")
                raise RuntimeError(f"{self.get_name()}: start-up timeout after {timeout_s:g} s waiting for {text}"
                                   f"{hint}")
            spin(executor, 0.01)

    def _absent_subscribers(self, topics: Mapping[str, object]) -> list[str]:
        """The graph nodes that should subscribe one of ``topics`` (ea_ros.topics) but are not discovered at all."""
        present = {name for name, namespace in self.get_node_names_and_namespaces()
                   if namespace == self.get_namespace()}
        wanted: set[str] = set()
        for name in topics:
            topic = BY_NAME.get(name)
            if topic is None:
                continue
            roles = (*topic.subscribers, *(SIM_TIME_ROLES if topic is CLOCK else ()))
            wanted |= {f"ea_{role.value}" for role in roles if role != Role.REPLAY}
        return sorted(wanted - present)

    def _advance(self) -> None:
        raise NotImplementedError

    def destroy_node(self) -> None:
        """Destroy the real-time inputs node with this one."""
        if self.inputs_node is not None:
            self.inputs_node.destroy_node()
            self.inputs_node = None
        super().destroy_node()

    def _advance_if_requested(self) -> None:
        if self._advance_requested and self.ready:
            self._advance_requested = False
            self.batches += 1
            self._advance()

    def poke(self) -> None:
        """An input was buffered: advance now (lockstep) or once every pending input is taken (real time)."""
        if self.real_time:
            self._advance_requested = True
        else:
            self._advance()

    def serve(self, executor: Any, done: Callable[[], bool], waiting_for: Callable[[], str]) -> None:
        """Match the subscribers, then spin until ``done()``; a step that makes no progress for
        ``step_timeout_s`` raises RuntimeError naming what the node is ``waiting_for()``."""
        self.wait_for_subscribers(executor)
        self.ready = True
        self._advance()
        started = self.last_progress = time.monotonic()
        step_timeout = self.graph["step_timeout_s"]
        while not done():
            spin(executor, 0.05)
            if self.real_time:
                self._advance_if_requested()
            # the first step may wait for a slow start of the others (loading compiled kernels): start-up timeout
            timeout = step_timeout if self.last_progress > started else max(step_timeout,
                                                                             self.graph["startup_timeout_s"])
            if time.monotonic() - self.last_progress > timeout:
                raise RuntimeError(f"{self.get_name()}: timeout after {timeout:g} s waiting for {waiting_for()}")

    def finish(self, executor: Any, message: str, linger_s: float = 0.3) -> None:
        """End of a run: wait for every acknowledgement, log the final line, and linger briefly (so the
        recorder takes the final /rosout line before this process goes away)."""
        from rclpy.duration import Duration

        for topic, publisher in self.pubs.items():
            if not publisher.wait_for_all_acked(Duration(seconds=5.0)):
                self.get_logger().warning(f"not all subscribers acknowledged {topic}")
        self.get_logger().info(message)
        end = time.monotonic() + linger_s
        while time.monotonic() < end:
            spin(executor, 0.02)


def _request_stop(signum: int, _frame: Any) -> None:
    _STOP_REQUESTS.append(signum)


def spin_node(factory: Callable[[], Any], label: str, args: list[str] | None = None) -> int:
    """The standard ``main()`` of a graph node: build it, run it, map failures to exit codes.

    ``factory()`` builds the node; its ``run(executor)`` sequences the flight and may return an exit
    code; an optional ``close()`` is always called (the recorder closes its bag there). Exit codes:
    0 done, 1 error (printed with ``label``), 130 interrupted. SIGINT/SIGTERM end the node quietly at
    its next :func:`spin` (no traceback). The graph supervisor starts the nodes with SIGINT blocked (a
    Ctrl-C while the interpreter still imports would print a KeyboardInterrupt traceback): it is unblocked
    here, once the quiet handler is in place, and a SIGINT that came earlier ends the node now. The
    executor is rclpy's EventsExecutor (``EA_EXECUTOR=single`` selects the SingleThreadedExecutor); only
    ``spin_once(timeout_sec=...)`` is used.
    """
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _request_stop)
    signal.signal(signal.SIGTERM, _request_stop)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # a pending SIGINT is delivered now
    code = 0
    node = None
    try:
        if _STOP_REQUESTS:
            raise KeyboardInterrupt(f"signal {_STOP_REQUESTS[0]}")
        node = factory()
        if os.environ.get("EA_EXECUTOR", "events") == "events":
            from rclpy.experimental import EventsExecutor

            executor: Any = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        executor.add_node(node)
        code = node.run(executor) or 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except Exception as err:  # a node error ends the node with a one-line message, not a traceback
        print(f"{label}: error: {err}", file=sys.stderr, flush=True)
        code = 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            try:
                node.destroy_node()
            except Exception as err:  # an interrupted node may have half-torn-down entities: say so, quietly
                print(f"{label}: shutdown: {err}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
    return code
