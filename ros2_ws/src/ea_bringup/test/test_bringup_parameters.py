"""Every node of a running graph is inspectable through ROS 2's standard parameter services.

A lockstep flight (ea_sim, ea_estimator, ea_reference, ea_controller, ea_recorder, plus the Foxglove
bridge beside it) runs in real processes; from this process, rclpy's own
:class:`rclpy.parameter_client.AsyncParameterClient` (rcl_interfaces list_parameters / get_parameters /
describe_parameters / set_parameters) asks every node, while it flies, for its parameters. Checked
against the params file the graph wrote (read here with plain YAML, not the project's loader): every
node lists the parameters of its role, each value equals the file's, each descriptor names the
parameter, has a description and the declared type, every parameter is refused on set except
``controller.mode``, which switches in flight (the bag's per-step diagnostics show the new mode from
the step the controller logged, and /parameter_events holds the change, decoded with rosbags).
A replay node (``ea_replay``, of scripts/replay.py) is inspected the same way.

ROS_DOMAIN_IDs 150 (the flight) and 151 (the replay), LOCALHOST discovery; every child is stopped by PID.
"""

from __future__ import annotations

import re
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
import rclpy
import yaml
from ea_bringup.flight import fly
from ea_bringup.foxglove_launch import start_bridge
from ea_bringup.graph import GraphError, run_graph
from ea_bringup.replay import recorded_config, replay_config
from ea_flight.flight_config import flight_config, with_duration
from ea_ros.topics import Role
from rcl_interfaces.msg import ParameterType
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.signals import SignalHandlerOptions
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

FLIGHT_DOMAIN = 150
REPLAY_DOMAIN = 151
#: Long enough never to end by itself while the test asks (it is interrupted afterwards).
FLIGHT_S = 60.0
#: rclpy declares these on every node by itself (not the project's parameters).
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}
#: Graph parameters every flight node declares (set by the supervisor on the command line).
GRAPH = {"expected_subscribers", "startup_timeout_s", "step_timeout_s", "real_time", "floor"}
#: Per node: the params-file sections it must declare whole (name prefixes; '' alone = top-level names)
#: and single parameters of other sections it reads.
ROLE_SECTIONS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "ea_sim": (("", "vehicle.", "initial.", "sim.", "sensors."), ("controller.period_steps",
                                                                  "controller.state_source")),
    "ea_estimator": (("", "vehicle.", "initial.", "estimator.", "sim.", "sensors."), ("controller.period_steps",)),
    "ea_reference": (("", "vehicle.", "initial.", "reference."), ("controller.period_steps", "sim.duration_s")),
    "ea_controller": (("", "vehicle.", "initial.", "controller.", "sim.", "sensors."), ()),
}
#: Parameters some nodes declare besides their schema sections and the graph parameters.
OWN_PARAMETERS = {
    "ea_recorder": {"real_time", "bag_dir", "run_params_file", "drain_timeout_s"},
    "ea_foxglove": {"port", "host", "topics"},
    "ea_replay": {"source_bag", "topics", "lookahead"},
}
WRITABLE = {("ea_controller", "controller.mode")}
PYTHON_TYPES = {ParameterType.PARAMETER_BOOL: bool, ParameterType.PARAMETER_INTEGER: int,
                ParameterType.PARAMETER_DOUBLE: float, ParameterType.PARAMETER_STRING: str,
                ParameterType.PARAMETER_BOOL_ARRAY: list, ParameterType.PARAMETER_INTEGER_ARRAY: list,
                ParameterType.PARAMETER_DOUBLE_ARRAY: list, ParameterType.PARAMETER_STRING_ARRAY: list}


def flat_yaml(path: Path) -> dict[str, Any]:
    """The ``/**`` parameters of a ROS 2 params file as dotted names (plain YAML, independent of ea_model)."""
    document = yaml.safe_load(path.read_text())
    out: dict[str, Any] = {}

    def walk(prefix: str, body: Mapping[str, Any]) -> None:
        for key, value in body.items():
            if isinstance(value, Mapping):
                walk(f"{prefix}{key}.", value)
            else:
                out[f"{prefix}{key}"] = value

    walk("", document["/**"]["ros__parameters"])
    return out


def declared_by_schema(node: str, params_file: Mapping[str, Any]) -> set[str]:
    """The params-file names a flight node must declare (its sections whole, plus its single extras)."""
    prefixes, singles = ROLE_SECTIONS[node]
    names = {name for name in params_file if any(
        ("." not in name) if p == "" else name.startswith(p) for p in prefixes)}
    return names | set(singles)


class ParameterProbe:
    """An rclpy node of this process, on its own context and domain, asking other nodes through their
    standard parameter services (rclpy's AsyncParameterClient)."""

    def __init__(self, domain_id: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("ea_test_parameter_probe", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def client(self, node_name: str, timeout_s: float = 30.0) -> AsyncParameterClient:
        """A parameter client of ``node_name`` whose services are up."""
        client = AsyncParameterClient(self.node, node_name)
        assert client.wait_for_services(timeout_s), f"{node_name}: parameter services not found in {timeout_s} s"
        return client

    def wait(self, future: Any, timeout_s: float = 20.0) -> Any:
        """The future's result (spinning this node meanwhile)."""
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        assert future.done(), "no answer from the parameter service"
        return future.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@dataclass
class Inspection:
    """What one node answered."""

    names: list[str]
    values: dict[str, Any]
    descriptors: dict[str, Any]
    set_results: dict[str, Any] = field(default_factory=dict)


def inspect(probe: ParameterProbe, node_name: str) -> Inspection:
    """list → get → describe every parameter of ``node_name``, then try to set each to its own value."""
    client = probe.client(node_name)
    names = sorted(probe.wait(client.list_parameters()).result.names)
    values = probe.wait(client.get_parameters(names)).values
    descriptors = probe.wait(client.describe_parameters(names)).descriptors
    assert len(values) == len(descriptors) == len(names), node_name
    inspection = Inspection(names, {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)},
                            dict(zip(names, descriptors, strict=True)))
    own = [n for n in names if n not in RCLPY_OWN]
    request = [Parameter.from_parameter_msg(_parameter_msg(n, v)) for n, v in zip(names, values, strict=True)
               if n in own]
    results = probe.wait(client.set_parameters(request)).results
    inspection.set_results = dict(zip(own, results, strict=True))
    return inspection


def _parameter_msg(name: str, value: Any) -> Any:
    from rcl_interfaces.msg import Parameter as ParameterMsg

    return ParameterMsg(name=name, value=value)


def check_inspection(node_name: str, inspection: Inspection, expected_values: Mapping[str, Any],
                     required: set[str]) -> None:
    """Names, values, descriptors and set refusals of one node."""
    names = set(inspection.names)
    missing = required - names
    assert not missing, f"{node_name}: does not list {sorted(missing)}"
    unexpected = names - required - RCLPY_OWN
    assert not unexpected, f"{node_name}: lists parameters of no known section: {sorted(unexpected)}"
    for name, value in expected_values.items():
        if name in names:
            got = inspection.values[name]
            assert got == value, f"{node_name}: {name} = {got!r}, the params file says {value!r}"
    for name in names - RCLPY_OWN:
        desc = inspection.descriptors[name]
        assert desc.name == name, f"{node_name}: descriptor of {name} is named {desc.name!r}"
        assert desc.description.strip(), f"{node_name}: {name} has no description"
        python_type = PYTHON_TYPES.get(desc.type)
        assert python_type is not None, f"{node_name}: {name} has no declared type ({desc.type})"
        assert isinstance(inspection.values[name], python_type), (node_name, name, inspection.values[name])
        result = inspection.set_results[name]
        if (node_name, name) in WRITABLE:
            assert not desc.read_only and result.successful, f"{node_name}: {name} must be writable: {result.reason}"
        else:
            assert desc.read_only, f"{node_name}: {name} is not read-only"
            assert not result.successful and result.reason, f"{node_name}: setting {name} was not refused"


@pytest.fixture
def probe_factory() -> Iterator[Callable[[int], ParameterProbe]]:
    probes: list[ParameterProbe] = []

    def make(domain_id: int) -> ParameterProbe:
        probes.append(ParameterProbe(domain_id))
        return probes[-1]

    yield make
    for p in probes:
        p.close()


class GraphThread:
    """run_graph in a thread; its children (by name) once started; stop() interrupts them by PID."""

    def __init__(self, **kwargs: Any) -> None:
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.started = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, kwargs=kwargs, daemon=True)
        self.thread.start()

    def _run(self, **kwargs: Any) -> None:
        def started(procs: Mapping[str, subprocess.Popen[bytes]]) -> None:
            self.procs.update(procs)
            self.started.set()

        try:
            run_graph(**kwargs, on_started=started)
        except BaseException as err:  # reported by stop()
            self.error = err
        finally:
            self.started.set()

    def stop(self) -> BaseException | None:
        """SIGINT every child by PID; the error run_graph raised (a GraphError naming an interrupted node)."""
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        self.thread.join(60)
        assert not self.thread.is_alive(), "run_graph did not return after SIGINT"
        return self.error


def wait_for(condition: Callable[[], bool], what: str, graph: GraphThread, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert graph.thread.is_alive(), f"the graph ended before {what}: {graph.error}"
        assert time.monotonic() < deadline, f"timeout waiting for {what}"
        time.sleep(0.05)


def deserialized(bag: Path, topic: str) -> Iterator[Any]:
    """Every message of ``topic`` in the bag, in bag order (rosbags' reader and deserializer)."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _t, raw in reader.messages(connections=connections):
            yield typestore.deserialize_cdr(raw, connection.msgtype)


def diagnostics_modes(bag: Path) -> list[tuple[int, str]]:
    """(stamp [ns], mode) of every /controller/diagnostics message."""
    out = []
    for msg in deserialized(bag, "/controller/diagnostics"):
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        values = {kv.key: kv.value for status in msg.status for kv in status.values}
        out.append((stamp, values["mode"]))
    return sorted(out)


def mode_events(bag: Path) -> list[tuple[str, str]]:
    """(node, value) of every controller.mode change in /parameter_events."""
    return [(msg.node, p.value.string_value) for msg in deserialized(bag, "/parameter_events")
            for p in msg.changed_parameters if p.name == "controller.mode"]


def test_every_node_of_a_running_flight_answers_the_parameter_services(tmp_path, probe_factory):
    out = tmp_path / "flight"
    config = with_duration(flight_config("paper_text", {"controller.mode": "baseline", "seed": 7,
                                                        "reference.period_s": 15.0}), FLIGHT_S)
    start = time.monotonic()
    graph = GraphThread(config=config, out_dir=out, domain_id=FLIGHT_DOMAIN)
    bridge = None
    try:
        graph.started.wait(120)
        bridge = start_bridge(0, "127.0.0.1", FLIGHT_DOMAIN, "", out)
        wait_for(lambda: (out / "progress").exists(), "the flight to start", graph)  # ≥ 1 s into the flight
        started = time.monotonic()
        probe = probe_factory(FLIGHT_DOMAIN)
        params_file = flat_yaml(out / "params.yaml")
        assert params_file["seed"] == 7 and params_file["controller.mode"] == "baseline"
        graph_values = {"real_time": False, "floor": False}
        inspections = {}
        for node in ("ea_sim", "ea_estimator", "ea_reference", "ea_controller", "ea_recorder", "ea_foxglove"):
            inspections[node] = inspect(probe, node)
        asked = time.monotonic()
        for node, inspection in inspections.items():
            if node in ROLE_SECTIONS:
                required = declared_by_schema(node, params_file) | GRAPH
                check_inspection(node, inspection, {**params_file, **graph_values}, required)
                expected = inspection.values["expected_subscribers"]  # 'topic:count' per published topic
                assert expected and all(re.fullmatch(r"[\w/]+:\d+", item) for item in expected), (node, expected)
            else:
                check_inspection(node, inspection, {}, OWN_PARAMETERS[node])
        assert inspections["ea_sim"].values["sim.duration_s"] == FLIGHT_S
        assert inspections["ea_recorder"].values["bag_dir"] == str(out / "bag")
        assert inspections["ea_recorder"].values["run_params_file"] == str(out / "params.yaml")
        assert inspections["ea_foxglove"].values["host"] == "127.0.0.1"

        # controller.mode switches in flight; a bad value is refused with the allowed ones
        controller = probe.client("ea_controller")
        bad = probe.wait(controller.set_parameters([Parameter("controller.mode", value="bogus")])).results[0]
        assert not bad.successful and "baseline" in bad.reason and "ea" in bad.reason
        switched = probe.wait(controller.set_parameters([Parameter("controller.mode", value="ea")])).results[0]
        assert switched.successful, switched.reason
        now = probe.wait(controller.get_parameters(["controller.mode"])).values[0]
        assert parameter_value_to_python(now) == "ea"
        log = out / "logs" / "controller.log"
        pattern = re.compile(r"mode switch baseline -> ea: .* effective from step (\d+)")
        wait_for(lambda: pattern.search(log.read_text()) is not None, "the controller's switch line", graph)
        switch_step = int(pattern.search(log.read_text()).group(1))  # type: ignore[union-attr]
        # let the flight pass the switch step, then interrupt it
        wait_for(lambda: int((out / "progress").read_text().split()[0]) > switch_step + 200, "steps after the switch",
                 graph)
    finally:
        if bridge is not None:
            bridge.stop()
        error = graph.stop()
    assert isinstance(error, GraphError), error  # interrupted on purpose: the nodes exit 130
    modes = diagnostics_modes(out / "bag")
    assert len(modes) > switch_step + 100
    dt_ns = round(config.settings.dt * 1e9)
    assert [s for s, _m in modes] == [k * dt_ns for k in range(len(modes))]
    assert {m for s, m in modes if s < switch_step * dt_ns} == {"baseline"}
    assert {m for s, m in modes if s >= switch_step * dt_ns} == {"ea"}
    # the set of every parameter to its own value changed controller.mode to what it was, then the switch
    assert mode_events(out / "bag") == [("/ea_controller", "baseline"), ("/ea_controller", "ea")]
    print(f"\nparameter services: {', '.join(f'{n} {len(i.names)}' for n, i in inspections.items())} parameters; "
          f"asked in {asked - started:.2f} s; switch effective at step {switch_step}; "
          f"{time.monotonic() - start:.1f} s in all")


def test_replay_node_answers_the_parameter_services(tmp_path, probe_factory):
    """ea_replay (standing in for the sim in a replay graph) lists, gets, describes and refuses like the others."""
    source = fly(flight_config("paper_text", {"seed": 3}), 0.05, "graph", tmp_path / "source",
                 domain_id=REPLAY_DOMAIN).recording
    assert source is not None
    recorded, namespace = recorded_config(source)
    config = replay_config(recorded, ["imu", "position", "cmd"], (), "test replay")
    out = tmp_path / "replay"
    # the replay alone: it sends step 0 and then waits for an estimator that is not there (serving meanwhile)
    graph = GraphThread(config=config, out_dir=out, domain_id=REPLAY_DOMAIN, roles=(Role.REPLAY,),
                        namespace=namespace, node_parameters={Role.REPLAY: [
                            f"source_bag:={source}", "topics:=['imu', 'position', 'cmd']", "lookahead:=2"]})
    try:
        graph.started.wait(120)
        probe = probe_factory(REPLAY_DOMAIN)
        inspection = inspect(probe, "ea_replay")
    finally:
        graph.stop()
    params_file = flat_yaml(out / "params.yaml")
    required = {n for n in params_file if "." not in n or n.startswith(("sim.", "sensors."))} | {
        "controller.period_steps", "estimator.period_steps"} | GRAPH | OWN_PARAMETERS["ea_replay"]
    check_inspection("ea_replay", inspection, {**params_file, "source_bag": str(source),
                                               "topics": ["imu", "position", "cmd"], "lookahead": 2}, required)
    print(f"\nea_replay: {len(inspection.names)} parameters")
