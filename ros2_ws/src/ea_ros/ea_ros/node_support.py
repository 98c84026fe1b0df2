"""Shared rclpy plumbing of the lockstep node graph: QoS, parameter declaration, start-up matching.

Only the nodes import this module (it imports rclpy); conversions live in ea_ros.ros_messages.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from typing import Any

from ea_model.config import allowed_text, field_specs
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Every protocol topic: nothing may be dropped (lockstep by stamp, bursts at the end of a run).
PROTOCOL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)

GRAPH_PARAMETERS = {
    "expected_subscribers": (
        [""], "per published topic 'topic:count': start only when that many subscriptions matched"
    ),
    "startup_timeout_s": (30.0, "give up when the expected subscribers have not matched by then [s]"),
    "step_timeout_s": (10.0, "give up when a step's inputs have not arrived by then [s]"),
    "future_slack_steps": (
        1, "accept stamps up to this many steps ahead of this node's own step (lockstep: 1; real time, where "
           "the sim may run ahead of a slow graph: the whole flight)"
    ),
}

#: Environment variable (set by ea_bringup.graph for every child): how many /parameter_events
#: subscriptions (the recorder's) must match before a node declares its parameters, so that their
#: events are recorded. rcl's /parameter_events publishers are VOLATILE: events published before the
#: match are lost (the two rclpy declares itself inside Node.__init__, use_sim_time and
#: start_type_description_service, always are).
PARAMETER_EVENT_SUBSCRIBERS_ENV = "EA_PARAMETER_EVENT_SUBSCRIBERS"


def wait_for_parameter_event_subscribers(node: Node, timeout_s: float = 30.0) -> bool:
    """Block (once per node) until $EA_PARAMETER_EVENT_SUBSCRIBERS subscriptions matched /parameter_events.

    No spinning needed (matching happens in the middleware). On timeout: a warning, then go on.
    """
    if getattr(node, "_ea_parameter_events_matched", False):
        return True
    node._ea_parameter_events_matched = True
    wanted = int(os.environ.get(PARAMETER_EVENT_SUBSCRIBERS_ENV, "0") or 0)
    publisher = getattr(node, "_parameter_event_publisher", None)
    if wanted <= 0 or publisher is None:
        return True
    deadline = time.monotonic() + timeout_s
    while publisher.get_subscription_count() < wanted:
        if time.monotonic() > deadline:
            node.get_logger().warning(f"/parameter_events: {publisher.get_subscription_count()}/{wanted} "
                                      f"subscribers after {timeout_s:g} s; declaring anyway")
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


def declare_config(node: Node, specs: Mapping[str, tuple[Any, Mapping[str, Any]]]) -> dict[str, Any]:
    """Declare every ``{name: (default, metadata)}`` parameter; return the flat values it got."""
    wait_for_parameter_event_subscribers(node)
    flat: dict[str, Any] = {}
    for name, (default, meta) in specs.items():
        value = node.declare_parameter(name, default, descriptor(name, default, meta)).value
        flat[name] = list(value) if isinstance(value, list | tuple) or hasattr(value, "tolist") else value
    return flat


ParameterSpecs = Mapping[str, tuple[Any, Mapping[str, Any]]]


def parameter_specs(*sections: tuple[type, str] | ParameterSpecs) -> dict[str, tuple[Any, Mapping[str, Any]]]:
    """The ``{dotted name: (default, metadata)}`` a node declares: each section is a config dataclass
    with its prefix (e.g. ``(VehicleParams, "vehicle.")``) or a ready-made spec mapping, in order."""
    specs: dict[str, tuple[Any, Mapping[str, Any]]] = {}
    for section in sections:
        specs.update(field_specs(*section) if isinstance(section, tuple) else section)
    return specs


def declare_graph_parameters(node: Node) -> dict[str, Any]:
    wait_for_parameter_event_subscribers(node)
    out = {}
    for name, (default, text) in GRAPH_PARAMETERS.items():
        desc = ParameterDescriptor(name=name, description=text, read_only=True)
        out[name] = node.declare_parameter(name, default, desc).value
    out["expected_subscribers"] = parse_expected(out["expected_subscribers"])
    return out


def parse_expected(items: list[str]) -> dict[str, int]:
    """['/odom:3', ...] → {'/odom': 3}."""
    out = {}
    for item in items:
        if not item:
            continue
        topic, _, count = item.rpartition(":")
        out[topic] = int(count)
    return out


def wait_for_subscribers(node: Node, executor, publishers: Mapping[str, Any], expected: Mapping[str, int],
                         timeout_s: float) -> None:
    """Spin until every publisher has its expected number of matched subscriptions.

    Raises RuntimeError naming the topics still missing subscribers at the timeout.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        missing = {topic: (publishers[topic].get_subscription_count(), n) for topic, n in expected.items()
                   if topic in publishers and publishers[topic].get_subscription_count() < n}
        if not missing:
            return
        if time.monotonic() > deadline:
            text = ", ".join(f"{t} ({have}/{n} subscribers)" for t, (have, n) in sorted(missing.items()))
            raise RuntimeError(f"{node.get_name()}: start-up timeout after {timeout_s:g} s waiting for {text}")
        executor.spin_once(timeout_sec=0.01)


class LockstepNode(Node):
    """A graph node that serves one simulation step at a time once every subscriber has matched.

    Subclasses set ``self.pubs`` (topic -> publisher) and ``self.graph`` (declare_graph_parameters),
    implement ``_advance()`` (do every step whose inputs are complete, stamping ``last_progress``;
    a no-op until ``ready``) and call :meth:`serve` from ``run``.
    """

    ready: bool = False
    last_progress: float = 0.0
    pubs: dict[str, Any]
    graph: dict[str, Any]

    def _advance(self) -> None:
        raise NotImplementedError

    def serve(self, executor, done: Callable[[], bool], waiting_for: Callable[[], str]) -> None:
        """Match the subscribers, then spin until ``done()``; a step that makes no progress for
        ``step_timeout_s`` raises RuntimeError naming what the node is ``waiting_for()``."""
        wait_for_subscribers(self, executor, self.pubs, self.graph["expected_subscribers"],
                             self.graph["startup_timeout_s"])
        self.ready = True
        self._advance()
        self.last_progress = time.monotonic()
        timeout = self.graph["step_timeout_s"]
        while not done():
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() - self.last_progress > timeout:
                raise RuntimeError(f"{self.get_name()}: timeout after {timeout:g} s waiting for {waiting_for()}")


def wait_all_acked(node: Node, publishers: Mapping[str, Any], timeout_s: float = 5.0) -> bool:
    """Wait until every subscriber acknowledged everything published; log the topics that did not."""
    from rclpy.duration import Duration

    ok = True
    for topic, pub in publishers.items():
        if not pub.wait_for_all_acked(Duration(seconds=timeout_s)):
            node.get_logger().warning(f"not all subscribers acknowledged {topic}")
            ok = False
    return ok


def finish(node: Node, executor, publishers: Mapping[str, Any], message: str, linger_s: float = 0.3) -> None:
    """End of a run: wait for every acknowledgement, log the final line, and linger briefly.

    The linger lets the recorder take the final /rosout line before this process (and with it the
    writer's shared-memory segment) goes away; without it the last line was lost in ~1 run in 6.
    """
    wait_all_acked(node, publishers)
    node.get_logger().info(message)
    end = time.monotonic() + linger_s
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)


def spin_node(factory, label: str, args: list[str] | None = None) -> int:
    """The standard ``main()`` of a graph node: build it, run it, map failures to exit codes.

    ``factory()`` builds the node; its ``run(executor)`` sequences the flight and may return an exit
    code; an optional ``close()`` is always called (the recorder closes its bag there). Exit codes:
    0 done, 1 error (printed with ``label``), 130 interrupted. The executor is rclpy's EventsExecutor
    (about 1.7x faster per step here than the SingleThreadedExecutor, same results; only
    ``spin_once(timeout_sec=...)`` is used, since its bare ``spin()`` hangs in rclpy 7.1.6);
    ``EA_EXECUTOR=single`` selects the SingleThreadedExecutor.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init(args=args)
    code = 0
    node = None
    try:
        node = factory()
        if os.environ.get("EA_EXECUTOR", "events") == "events":
            from rclpy.experimental import EventsExecutor

            executor = EventsExecutor()
        else:
            executor = SingleThreadedExecutor()
        executor.add_node(node)
        code = node.run(executor) or 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 130
    except Exception as err:
        print(f"{label}: error: {err}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
