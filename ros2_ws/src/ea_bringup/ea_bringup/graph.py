"""Run the lockstep node graph as supervised subprocesses (ROS-free process management).

``run_graph`` resolves the flight configuration (preset + overrides + duration), writes it as one
standard params file (``/**: ros__parameters:``) that every node reads, starts every node as
``python -m <module> --ros-args --params-file FILE -p ...`` with the same ROS_DOMAIN_ID and
LOCALHOST discovery, and supervises them: the first child that exits non-zero stops the others and
``run_graph`` raises :class:`GraphError` naming it and its exit code (with the tail of its log);
Ctrl-C stops all. Children are always terminated, then killed, by PID: no orphans.
Output: ``out_dir/params.yaml``, ``out_dir/logs/<node>.log``, ``out_dir/pids.json`` (node → PID) and
the bag ``out_dir/bag``. The output directory is checked before any node starts (OutputDirError).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from ea_controller.config import controller_field_specs
from ea_estimator.config import EstimatorConfig
from ea_model.config import field_specs
from ea_model.params import VehicleParams
from ea_model.settings import RunSettings
from ea_reference.config import ReferenceConfig
from ea_sim.config import AttitudeSensorConfig, ImuConfig, PlantConfig, PositionSensorConfig, VelocitySensorConfig

from ea_bringup.loop_config import FlightConfig, flight_config

NODE_MODULES = {
    "recorder": "ea_bringup.recorder_node",
    "sim": "ea_sim.sim_node",
    "estimator": "ea_estimator.estimator_node",
    "reference": "ea_reference.reference_node",
    "controller": "ea_controller.controller_node",
    # replays recorded messages in place of the sim (scripts/replay.py); not part of a flight
    "replay": "ea_bringup.replay_node",
}
ALL_NODES = ("recorder", "sim", "estimator", "reference", "controller")
SIM_TIME_NODES = ("recorder", "estimator", "reference", "controller")
#: Topics each node publishes (the recorder waits for these, per the done manifest, before closing).
PUBLISHED = {
    "sim": ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/imu", "/position", "/velocity", "/sim/step"),
    "estimator": ("/odom",),
    "reference": ("/reference",),
    "controller": ("/cmd", "/controller/diagnostics"),
    "replay": ("/clock", "/sim/step", "/imu", "/position", "/velocity", "/cmd"),
    "recorder": (),
}
#: What an external replay (scripts/replay.py) publishes into a graph without the sim by default.
REPLAY_TOPICS = ("/imu", "/position", "/velocity", "/cmd")


class GraphError(RuntimeError):
    """A node of the graph failed (or the graph timed out); the message names it."""

    def __init__(self, message: str, node: str | None = None, returncode: int | None = None) -> None:
        super().__init__(message)
        self.node = node
        self.returncode = returncode


def all_specs() -> dict[str, tuple[Any, Mapping[str, Any]]]:
    specs: dict[str, tuple[Any, Mapping[str, Any]]] = {}
    for cls, prefix in ((RunSettings, ""), (VehicleParams, "vehicle."), (PlantConfig, "sim."),
                        (ImuConfig, "sensors.imu."), (AttitudeSensorConfig, "sensors.attitude."),
                        (PositionSensorConfig, "sensors.position."), (VelocitySensorConfig, "sensors.velocity."),
                        (EstimatorConfig, "estimator."), (ReferenceConfig, "reference.")):
        specs.update(field_specs(cls, prefix))
    specs.update(controller_field_specs())
    return specs


def typed_params(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Coerce values to the declared types (5 → 5.0 for a float parameter) so rclpy accepts them."""
    specs = all_specs()
    out = {}
    for name, value in flat.items():
        default = specs[name][0] if name in specs else None
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        elif isinstance(default, list) and default and isinstance(default[0], float):
            value = [float(v) for v in value]
        elif isinstance(value, tuple):
            value = list(value)
        out[name] = value
    return out


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for name, value in flat.items():
        node = tree
        *parents, leaf = name.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def write_params_file(path: Path, flat: Mapping[str, Any]) -> Path:
    """The resolved flat parameters as a standard ROS 2 params file (``/**: ros__parameters:``)."""
    document = {"/**": {"ros__parameters": nest(typed_params(flat))}}
    path.write_text("# resolved parameters of one graph run (written by ea_bringup.graph)\n"
                    + yaml.safe_dump(document, sort_keys=True, default_flow_style=None))
    return path


def expected_subscribers(nodes: Sequence[str]) -> dict[str, dict[str, int]]:
    """Per node, per published topic: how many subscriptions must match before it may start."""
    has = set(nodes).__contains__

    def n(*names: str) -> int:
        return sum(1 for name in names if has(name))

    # + the use_sim_time /clock subscription of every sim-time node
    clock = n("reference", "recorder") + n(*SIM_TIME_NODES)
    step = n("estimator", "controller", "reference", "recorder")
    return {
        "sim": {
            "/clock": clock,
            "/sim/ground_truth": n("recorder"),
            "/sim/applied_wrench": n("recorder"),
            "/imu": n("estimator", "recorder"),
            "/position": n("estimator", "recorder"),
            "/velocity": n("estimator", "recorder"),
            "/sim/step": step,
        },
        "replay": {
            "/clock": clock,
            "/sim/step": step,
            "/imu": n("estimator", "recorder"),
            "/position": n("estimator", "recorder"),
            "/velocity": n("estimator", "recorder"),
            "/cmd": n("sim", "estimator", "recorder"),
        },
        "estimator": {"/odom": n("controller", "recorder", "sim", "replay")},
        "reference": {"/reference": n("controller", "recorder", "sim")},
        "controller": {"/cmd": n("sim", "estimator", "recorder"), "/controller/diagnostics": n("recorder")},
        "recorder": {},
    }


def recorder_wait_topics(nodes: Sequence[str], external: Sequence[str] | None = None) -> list[str]:
    """The topics the recorder waits for after the done manifest: those the graph's nodes publish, plus
    ``external`` (published from outside the graph; default: a replay's /clock, /sim/step and
    REPLAY_TOPICS when the graph has no sim)."""
    topics = [t for node in nodes for t in PUBLISHED.get(node, ())]
    if external is None:
        external = () if "sim" in nodes or "replay" in nodes else ("/clock", "/sim/step", *REPLAY_TOPICS)
    topics += list(external)
    return list(dict.fromkeys(topics)) or [""]


def _ros_list(items: Sequence[str]) -> str:
    return "[" + ", ".join(f"'{i}'" for i in items) + "]"


def node_command(node: str, params_file: Path, expected: Mapping[str, int], extra: Sequence[str] = ()) -> list[str]:
    cmd = [sys.executable, "-m", NODE_MODULES[node], "--ros-args", "--params-file", str(params_file)]
    if node in SIM_TIME_NODES:
        cmd += ["-p", "use_sim_time:=true"]
    items = [f"{t}:{c}" for t, c in expected.items() if c > 0] or [""]
    cmd += ["-p", f"expected_subscribers:={_ros_list(items)}"]
    for item in extra:
        cmd += ["-p", item]
    return cmd


FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- Written by ea_bringup.graph: a short heartbeat period, so that wait_for_all_acked at the end of a
     run returns within ~20 ms instead of at the next default (3 s) heartbeat. Nothing else changes. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <data_writer profile_name="ea_default_writer" is_default_profile="true">
      <times><heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod></times>
    </data_writer>
    <publisher profile_name="ea_default_publisher" is_default_profile="true">
      <times><heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod></times>
    </publisher>
  </profiles>
</dds>
"""


def child_environment(domain_id: int, fastdds_profile: Path | None = None) -> dict[str, str]:
    env = dict(os.environ)
    if fastdds_profile is not None and not env.get("FASTRTPS_DEFAULT_PROFILES_FILE") \
            and not env.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(fastdds_profile)
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(fastdds_profile)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


class OutputDirError(GraphError):
    """The run's output directory cannot take a new run (not writable, or a bag already there)."""


def check_output_dir(out_dir: Path | str) -> Path:
    """Create ``out_dir`` and make sure a run can be written there, before any node is started.

    Raises :class:`OutputDirError` naming the path and the reason: ``out_dir/bag`` exists and is not
    empty (a bag is never overwritten), a parent is not a directory, or the directory cannot be
    created or written (checked by creating and removing a probe file, so it holds for root too).
    """
    out_dir = Path(out_dir)
    bag_dir = out_dir / "bag"
    if bag_dir.exists() and (not bag_dir.is_dir() or any(bag_dir.iterdir())):
        raise OutputDirError(f"output {bag_dir}: exists and is not empty (a bag is never overwritten); "
                             "choose another --out or remove it")
    existing = out_dir
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputDirError(f"output {out_dir}: {existing} is not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / f".write_probe_{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise OutputDirError(f"output {out_dir}: not writable ({err.strerror or err}"
                             f"{f': {err.filename}' if err.filename else ''})") from err
    return out_dir


def stop_processes(procs: Mapping[str, subprocess.Popen], grace_s: float = 3.0) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, each by PID, until every child is gone (and reaped)."""
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            return
        for p in alive:
            p.send_signal(sig)  # by PID; Popen never signals a child it has already reaped
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and any(p.poll() is None for p in alive):
            time.sleep(0.02)


def default_out_dir(mode: str, root: Path | None = None) -> Path:
    root = Path(__file__).resolve().parents[4] / "runs" if root is None else root
    return root / f"{_dt.datetime.now().strftime('%Y%m%d_%H%M%S')}_{mode}"


def run_graph(
    preset: str,
    overrides: Mapping[str, Any] | Sequence[str],
    duration_s: float | None,
    out_dir: Path | str,
    domain_id: int,
    real_time: bool = False,
    nodes: Sequence[str] = ALL_NODES,
    timeout_s: float | None = None,
    on_started: Callable[[Mapping[str, subprocess.Popen]], None] | None = None,
    node_parameters: Mapping[str, Sequence[str]] | None = None,
    recorder_wait: Sequence[str] | None = None,
) -> Path:
    """Fly ``preset`` (+ overrides) for ``duration_s`` through the node graph; return the bag dir.

    Raises GraphError naming the failing node. ``timeout_s`` (default 60 s + 20x the flight) bounds
    the whole run. ``on_started(procs)`` is called once all children are started (tests use it).
    ``nodes`` may be a sub-graph, e.g. ("estimator", "recorder") fed by a replay (scripts/replay.py,
    or the "replay" node with ``node_parameters={"replay": ["source_bag:=DIR", ...]}``); extra
    ``-p name:=value`` items per node go in ``node_parameters``; ``recorder_wait`` replaces the
    topics the recorder waits for before closing (default recorder_wait_topics(nodes)).
    """
    unknown = [n for n in nodes if n not in NODE_MODULES]
    if unknown:
        raise ValueError(f"unknown node(s) {unknown}; known: {', '.join(NODE_MODULES)}")
    items = dict(overrides) if isinstance(overrides, Mapping) else dict(_parse(o) for o in overrides)
    if duration_s is not None:
        items["sim.duration_s"] = float(duration_s)
    config: FlightConfig = flight_config(preset, items)
    out_dir = check_output_dir(out_dir)
    (out_dir / "logs").mkdir(exist_ok=True)
    bag_dir = out_dir / "bag"
    params_file = write_params_file(out_dir / "params.yaml", config.params)
    expected = expected_subscribers(nodes)
    profile = out_dir / "fastdds.xml"
    profile.write_text(FASTDDS_PROFILE)
    env = child_environment(domain_id, profile)
    # nodes declare their parameters once the recorder listens (their /parameter_events get recorded)
    env["EA_PARAMETER_EVENT_SUBSCRIBERS"] = "1" if "recorder" in nodes else "0"
    extra: dict[str, list[str]] = {
        "recorder": [f"bag_dir:={bag_dir}", f"run_params_file:={params_file}",
                     f"wait_topics:={_ros_list(recorder_wait or recorder_wait_topics(nodes))}"],
        "sim": [f"real_time:={'true' if real_time else 'false'}"],
    }
    if real_time:  # the sim may run ahead of the graph: later stamps are not "from the future"
        slack = round(config.plant.duration_s / config.settings.dt) + 1
        for node in ("estimator", "controller"):
            extra.setdefault(node, []).append(f"future_slack_steps:={slack}")
    for node, items_ in (node_parameters or {}).items():
        extra.setdefault(node, []).extend(items_)
    if timeout_s is None:
        timeout_s = 60.0 + 20.0 * config.plant.duration_s
    procs: dict[str, subprocess.Popen] = {}
    logs: dict[str, Path] = {}
    previous = _install_termination_handlers()
    try:
        for node in nodes:
            logs[node] = out_dir / "logs" / f"{node}.log"
            with open(logs[node], "wb") as log:
                procs[node] = subprocess.Popen(
                    node_command(node, params_file, expected[node], extra.get(node, ())), env=env,
                    stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        # the children's PIDs, so that a supervisor (or a test) can check that none is left
        (out_dir / "pids.json").write_text(json.dumps({n: p.pid for n, p in procs.items()}) + "\n")
        if on_started is not None:
            on_started(procs)
        deadline = time.monotonic() + timeout_s
        while True:
            running = [n for n, p in procs.items() if p.poll() is None]
            failed = [(n, p.returncode) for n, p in procs.items() if p.returncode not in (None, 0)]
            if failed:
                node, code = failed[0]
                stop_processes(procs)
                raise GraphError(f"node {node} ({NODE_MODULES[node]}) exited with code {code}; log {logs[node]}:\n"
                                 f"{_tail(logs[node])}", node, code)
            if not running:
                return bag_dir
            if time.monotonic() > deadline:
                stop_processes(procs)
                raise GraphError(f"graph timeout after {timeout_s:g} s; still running: {', '.join(running)}",
                                 running[0], None)
            time.sleep(0.02)
    finally:
        stop_processes(procs)
        _restore_handlers(previous)


def _raise_interrupt(signum, _frame):
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def _install_termination_handlers() -> dict:
    """SIGTERM / SIGHUP behave like Ctrl-C (stop every child) while run_graph runs (main thread only)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, _raise_interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}


def _restore_handlers(previous: dict) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)


def _parse(text: str) -> tuple[str, Any]:
    from ea_bringup.loop_config import parse_override

    return parse_override(text)
