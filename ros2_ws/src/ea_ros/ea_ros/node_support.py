"""The rclpy side every node of the flight graph shares: QoS, parameter declaration, raw wire I/O, serving.

Only the ``*_node.py`` modules import this (it imports rclpy). A :class:`FlightNode` declares the
schema sections it reads (with ``ParameterDescriptor``s built from the config dataclasses) and the graph
parameters of its role, declares its outputs (:meth:`FlightNode.advertise`; it publishes pre-built CDR
payloads, ``ea_ros.protocol``) and its inputs (:meth:`FlightNode.listen`: raw subscriptions feeding
``ea_ros.lockstep.StampedInput`` buffers), and hands its step function to the protocol
(:meth:`FlightNode.follow`, an ``ea_ros.lockstep.Lockstep``), which :meth:`FlightNode.serve` runs. This
module is the protocol's :class:`~ea_ros.lockstep.Wire`: executors, the subscribers' start-up match, the
real-time direct takes.
"""

from __future__ import annotations

import gc
import math
import os
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Mapping
from types import FrameType
from typing import Protocol, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from ea_model.config import FieldMeta, FieldSpecs, ParameterValue, Sections, allowed_text, from_params, sections_specs
from ea_model.settings import RunSettings
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from ea_ros.lockstep import (
    UNLIMITED,
    CatchUp,
    Lockstep,
    Needs,
    Policy,
    StaleHandler,
    StampedInput,
    StepFunction,
)
from ea_ros.protocol import layouts
from ea_ros.topics import BY_NAME, CLOCK, REAL_TIME_DEPTH, SIM_STEP, SIM_TIME_ROLES, Qos, Role, Topic
from ea_ros.validation import MessageGuard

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

GRAPH_PARAMETERS: dict[str, tuple[ParameterValue, str]] = {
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


def descriptor(name: str, default: object, meta: FieldMeta) -> ParameterDescriptor:
    """A ParameterDescriptor from the dataclass spec metadata (description, range, read-only)."""
    desc = ParameterDescriptor(name=name)
    kind = type(default[0]) if isinstance(default, list) and default else type(default)
    desc.type = (_ARRAY_TYPES if isinstance(default, list) else _TYPES).get(kind, ParameterType.PARAMETER_NOT_SET)
    text = str(meta.get("description", ""))
    choices = meta.get("choices")
    if meta.get("minimum") is not None or meta.get("maximum") is not None or choices:
        text += f" (allowed: {allowed_text(meta)})"
    desc.description = text
    desc.read_only = bool(meta.get("read_only", True))
    if isinstance(choices, tuple | list) and choices:
        desc.additional_constraints = "one of: " + ", ".join(str(c) for c in choices)
    lo, hi = meta.get("minimum"), meta.get("maximum")
    if not isinstance(default, list) and (lo is not None or hi is not None):
        if kind is float:
            desc.floating_point_range = [FloatingPointRange(
                from_value=-math.inf if not isinstance(lo, int | float) else float(lo),
                to_value=math.inf if not isinstance(hi, int | float) else float(hi), step=0.0)]
        elif kind is int:
            desc.integer_range = [IntegerRange(
                from_value=-(2**62) if not isinstance(lo, int | float) else int(lo),
                to_value=2**62 if not isinstance(hi, int | float) else int(hi), step=1)]
    return desc


def declare_specs(node: Node, specs: FieldSpecs) -> dict[str, object]:
    """Declare every ``{name: (default, metadata)}`` parameter; return the flat values it got."""
    flat: dict[str, object] = {}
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


_STOP_REQUESTS: list[int] = []  # signals received (SIGINT/SIGTERM): the node ends at its next spin


def spin(executor: Executor, timeout_sec: float) -> None:
    """One ``executor.spin_once``, then end the node (KeyboardInterrupt) if a stop signal arrived meanwhile.

    The signal handler only records the request, so a stop never interrupts a subscription callback
    half-way (no 'Exception in callback' traceback); it takes effect here, between callbacks.
    """
    executor.spin_once(timeout_sec=timeout_sec)
    if _STOP_REQUESTS:
        raise KeyboardInterrupt(f"signal {_STOP_REQUESTS[0]}")


RawInputs = list[tuple[Subscription, Callable[[bytes], object]]]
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
    return rclpy.create_node(node.get_name() + INPUTS_SUFFIX, namespace=node.get_namespace(), context=node.context,
                             use_global_arguments=False, start_parameter_services=False, enable_rosout=False)


Value = TypeVar("Value", bool, int, float, str, list)


class FlightNode(Node):
    """A node of the flight graph: schema parameters, graph parameters, raw wire I/O, the lockstep protocol.

    A subclass builds its ROS-free component from ``self.flat`` (the declared parameter values), declares its
    outputs with :meth:`advertise` and its inputs with :meth:`listen`, hands its step function and what each
    step needs to :meth:`follow`, and calls :meth:`serve` then :meth:`finish` from ``run``.

    Real time: a wake node's subscription callback (the executor woke it at a message) takes every other
    pending message at once (:meth:`poll`) before the protocol advances once — a node that fell behind
    processes its whole backlog in one advance and acts on the newest state instead of working through stale
    steps one callback at a time. A polling node (``polls_inputs``: the sim, which paces the flight) keeps its
    subscriptions on an :func:`inputs_node` that no executor serves and polls them itself.
    """

    polls_inputs: bool = False

    def __init__(self, node_name: str, sections: Sections, extra: FieldSpecs | None = None) -> None:
        super().__init__(node_name)
        wait_for_parameter_event_subscribers(self)
        self.flat = declare_specs(self, {**sections_specs(sections), **(extra or {})})
        graph = {name: self.declare_parameter(name, default, ParameterDescriptor(
            name=name, description=text, read_only=True)).value for name, (default, text) in GRAPH_PARAMETERS.items()}
        self.expected_subscribers = parse_expected([str(item) for item in graph["expected_subscribers"]])
        self.startup_timeout_s = float(graph["startup_timeout_s"])
        self.step_timeout_s = float(graph["step_timeout_s"])
        self.real_time = bool(graph["real_time"])
        self.floor = bool(graph["floor"])
        self.source = f"{node_name} parameters"
        self.dt = from_params(RunSettings, self.flat, "", self.source).dt
        self.layouts = layouts()
        self.guard = MessageGuard(self.get_logger())
        self.pubs: dict[str, Publisher] = {}
        self.published: Counter[str] = Counter()
        self.lockstep: Lockstep  # set by follow()
        self._raw_inputs: RawInputs = []
        # Real time: a polling node keeps its inputs on a companion node the executor does not serve (no event
        # per message is ever queued: rclpy's EventsExecutor runs one event per spin).
        self.inputs_node = inputs_node(self) if self.real_time and self.polls_inputs else None
        self._taking = False
        self._executor: Executor | None = None

    def parameter(self, name: str, kind: type[Value]) -> Value:
        """The declared value of parameter ``name``, which must be a ``kind`` (TypeError otherwise)."""
        value = self.flat[name]
        if not isinstance(value, kind):
            raise TypeError(f"{self.get_name()}: parameter {name} = {value!r} is not a {kind.__name__}")
        return value

    # ------------------------------------------------------------------ wire

    def advertise(self, topic: Topic, message_type: type) -> None:
        """Declare an output: a publisher of ``topic`` (its QoS by the run mode); publish payloads with :meth:`send`."""
        self.pubs[topic.name] = self.create_publisher(message_type, topic.name, qos_for(topic, self.real_time))

    def send(self, topic: Topic, payload: bytes) -> None:
        """Publish a pre-built CDR payload on ``topic`` and count it."""
        self.pubs[topic.name].publish(payload)
        self.published[topic.name] += 1

    def listen(self, topic: Topic, message_type: type, kind: str | None, *, slack: int = UNLIMITED, every: int = 1,
               policy: Policy = Policy.WAIT, watermark: bool = False,
               stale: StaleHandler | None = None) -> StampedInput:
        """Declare an input: subscribe raw to ``topic`` and buffer its messages by stamp (validated as ``kind``;
        the options are :class:`~ea_ros.lockstep.StampedInput`'s). Each new message pokes the protocol."""
        source = StampedInput(topic.name, self.layouts[topic.name], self.dt, self.guard, kind=kind, slack=slack,
                              every=every, policy=policy, watermark=watermark, stale=stale, real_time=self.real_time)

        def on_payload(payload: bytes) -> None:
            if source.receive(payload):
                self.lockstep.poke(source.newest)

        self._subscribe(topic, message_type, on_payload)
        return source

    def follow(self, step: StepFunction, needs: Needs, *, end: int, stride: int = 1,
               catch_up: CatchUp = CatchUp.EACH, follows_manifest: bool = True,
               on_start: Callable[[], None] | None = None) -> Lockstep:
        """Hand the node's step function and what each step needs to the protocol (ea_ros.lockstep.Lockstep);
        ``follows_manifest``: also subscribe the sim's done manifest, which ends the node."""
        self.lockstep = Lockstep(self.get_name(), self.guard, dt=self.dt, real_time=self.real_time, step=step,
                                 needs=needs, end=end, stride=stride, catch_up=catch_up,
                                 follows_manifest=follows_manifest, paced=self.polls_inputs, on_start=on_start,
                                 step_timeout_s=self.step_timeout_s, startup_timeout_s=self.startup_timeout_s)
        if follows_manifest:
            self._subscribe(SIM_STEP, DiagnosticArray, self.lockstep.on_manifest)
        return self.lockstep

    def _subscribe(self, topic: Topic, message_type: type, on_payload: Callable[[bytes], None]) -> None:
        def on_message(payload: bytes) -> None:  # real time, woken by the executor: take the whole backlog
            on_payload(payload)
            if self._taking:
                return
            self._taking = True
            try:
                self.poll()
            finally:
                self._taking = False
            self.lockstep.advance_if_requested()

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

    # ------------------------------------------------------------------ serving (ea_ros.lockstep.Wire)

    def matched_subscribers(self, topic: str) -> int:
        """A lower bound on the subscriptions of the flight's own nodes (same namespace) matched to ``topic``.

        Observers (the Foxglove bridge, ``ros2 topic echo``) must never make a node start before the
        graph's own subscribers matched: the publisher's matched count minus every foreign subscription
        discovered, and at most the graph's own subscriptions discovered.
        """
        return graph_subscriptions(self, self.pubs[topic], self.resolve_topic_name(topic))

    def wait_for_subscribers(self) -> None:
        """Spin until every publisher has its expected number of matched subscriptions of the graph's nodes
        (RuntimeError naming the topics still short at the timeout)."""
        timeout_s = self.startup_timeout_s
        deadline = time.monotonic() + timeout_s
        gc.collect()  # the node is built: collect its start-up garbage while discovery runs, not after the gate
        while True:
            missing = {}
            for topic, n in self.expected_subscribers.items():
                if topic in self.pubs:
                    have = self.matched_subscribers(topic)
                    if have < n:
                        missing[topic] = (have, n)
            if not missing:
                # Everything alive now lives for the whole flight: keep it out of the cyclic collector,
                # whose full passes over it would otherwise pause a real-time step by milliseconds.
                gc.freeze()
                return
            if time.monotonic() > deadline:
                text = ", ".join(f"{t} ({have}/{n} subscribers)" for t, (have, n) in sorted(missing.items()))
                absent = self._absent_subscribers(missing)
                hint = (f"; not in the graph: {', '.join(absent)} (not started, hung or crashed: see its log)"
                        if absent else "")
                raise RuntimeError(f"{self.get_name()}: start-up timeout after {timeout_s:g} s waiting for {text}"
                                   f"{hint}")
            self.spin(0.01)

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

    def spin(self, timeout_s: float) -> None:
        """Serve the node's executor once (see :func:`spin`)."""
        assert self._executor is not None, "serve() first"
        spin(self._executor, timeout_s)

    def serve(self, executor: Executor) -> None:
        """Run the protocol on ``executor``: match the subscribers, then every step of the flight
        (ea_ros.lockstep.Lockstep.serve; RuntimeError naming what a step waited for at its timeout)."""
        self._executor = executor
        self.lockstep.serve(self)

    def destroy_node(self) -> None:
        """Destroy the real-time inputs node with this one."""
        if self.inputs_node is not None:
            self.inputs_node.destroy_node()
            self.inputs_node = None
        super().destroy_node()

    def finish(self, executor: Executor, message: str, linger_s: float = 0.3) -> None:
        """End of a run: wait for every acknowledgement, log the final line, and linger briefly (so the
        recorder takes the final /rosout line before this process goes away)."""
        for topic, publisher in self.pubs.items():
            if not publisher.wait_for_all_acked(Duration(seconds=5.0)):
                self.get_logger().warning(f"not all subscribers acknowledged {topic}")
        self.get_logger().info(message)
        end = time.monotonic() + linger_s
        while time.monotonic() < end:
            spin(executor, 0.02)


class GraphNode(Protocol):
    """What :func:`spin_node` runs: a node with ``run(executor)`` (an exit code or None) and, optionally,
    ``close()`` (the recorder closes its bag there)."""

    def run(self, executor: Executor) -> int | None: ...

    def destroy_node(self) -> None: ...


def _request_stop(signum: int, _frame: FrameType | None) -> None:
    _STOP_REQUESTS.append(signum)


def spin_node(factory: Callable[[], GraphNode], label: str, args: list[str] | None = None) -> int:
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
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _request_stop)
    signal.signal(signal.SIGTERM, _request_stop)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # a pending SIGINT is delivered now
    code = 0
    node: GraphNode | None = None
    try:
        if _STOP_REQUESTS:
            raise KeyboardInterrupt(f"signal {_STOP_REQUESTS[0]}")
        node = factory()
        assert isinstance(node, Node)
        executor = EventsExecutor() if os.environ.get("EA_EXECUTOR", "events") == "events" else SingleThreadedExecutor()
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
