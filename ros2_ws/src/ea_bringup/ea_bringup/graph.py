"""Run the flight graph as supervised subprocesses (ROS-free process management).

:func:`run_graph` takes a resolved :class:`~ea_flight.flight_config.FlightConfig`, writes it as one
standard params file (``/**: ros__parameters:``) that every node reads, starts each node as
``python -m <module> --ros-args --params-file FILE -p ...`` with the same ROS_DOMAIN_ID and LOCALHOST
discovery (and, with a namespace, ``-r __ns:=/NS -r /clock:=/NS/clock``: each graph keeps its own
simulation time), and supervises them: the first child that exits non-zero stops the others and
:class:`GraphError` names it and its exit code (with the tail of its log); Ctrl-C stops all.
Children are always terminated, then killed, by PID: no orphans. The expected subscriber counts
each publisher waits for come from the topics table (``ea_ros.topics``).
Output: ``out_dir/params.yaml``, ``out_dir/logs/<node>.log``, ``out_dir/pids.json`` (node → PID),
``out_dir/progress`` (the sim's progress line), in real time ``out_dir/command_latency.csv`` (the latency
of every control instant) and the bag ``out_dir/bag``.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ea_controller.config import XdotSource
from ea_flight.flight_config import FlightConfig, params_file_text
from ea_model.timing import StateSource
from ea_ros.protocol import Progress, parse_progress
from ea_ros.topics import SIM_TIME_ROLES, Role, controller_inputs, expected_subscribers

from ea_bringup.warmup import ensure_warm

NODE_MODULES = {
    Role.RECORDER: "ea_bringup.recorder_node",
    Role.SIM: "ea_sim.sim_node",
    Role.ESTIMATOR: "ea_estimator.estimator_node",
    Role.REFERENCE: "ea_reference.reference_node",
    Role.CONTROLLER: "ea_controller.controller_node",
    # replays recorded messages in place of the sim (scripts/replay.py); not part of a flight
    Role.REPLAY: "ea_bringup.replay_node",
}
ALL_ROLES = (Role.RECORDER, Role.SIM, Role.ESTIMATOR, Role.REFERENCE, Role.CONTROLLER)
#: Largest ROS_DOMAIN_ID Fast DDS accepts with the default port base (7400 + 250 id + offsets ≤ 65535).
MAX_DOMAIN_ID = 232

ProgressCallback = Callable[[Progress], None]
"""progress(Progress), about once per wall second (the sim's progress file, ea_ros.protocol.Progress)."""


class GraphError(RuntimeError):
    """A node of the graph failed (or the graph timed out); the message names it."""

    def __init__(self, message: str, node: str | None = None, returncode: int | None = None) -> None:
        super().__init__(message)
        self.node = node
        self.returncode = returncode


class OutputDirError(GraphError):
    """The run's output directory cannot take a new run (not writable, or a recording already there)."""


def _ros_list(items: Sequence[str]) -> str:
    return "[" + ", ".join(f"'{i}'" for i in items) + "]"


def node_command(role: Role, params_file: Path, expected: Mapping[str, int], extra: Sequence[str] = (),
                 namespace: str = "") -> list[str]:
    """The command line of one node."""
    cmd = [sys.executable, "-m", NODE_MODULES[role], "--ros-args", "--params-file", str(params_file)]
    if role in SIM_TIME_ROLES:
        cmd += ["-p", "use_sim_time:=true"]
    items = [f"{t}:{c}" for t, c in expected.items() if c > 0] or [""]
    cmd += ["-p", f"expected_subscribers:={_ros_list(items)}"]
    for item in extra:
        cmd += ["-p", item]
    ns = namespace.strip("/")
    if ns:
        cmd += ["-r", f"__ns:=/{ns}", "-r", f"/clock:=/{ns}/clock"]
    return cmd


#: Start-up discovery: each participant of the graph announces itself every DISCOVERY_ANNOUNCEMENT_S for its
#: first DISCOVERY_ANNOUNCEMENTS announcements (Fast DDS default: 5 every 100 ms, then one every 3 s). A
#: participant already up does not answer a newcomer's announcements at once: a node created after the others'
#: first half second (one still importing or loading its kernels) learnt of them only at their next periodic
#: announcement, 0.9-1.1 s later in about every other trial with two processes and up to 3 s in a loaded graph
#: (its /parameter_events gate waited for the recorder that long); with these, within one period (≤ 0.1 s).
#: 10 s covers a start-up on a loaded machine; the cost is ~10 small packets per second per participant, on
#: loopback only, for those 10 s.
DISCOVERY_ANNOUNCEMENT_S = 0.1
DISCOVERY_ANNOUNCEMENTS = 100

FASTDDS_PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- Written by ea_bringup.graph.
     Participants: frequent discovery announcements during start-up only (the first
     {DISCOVERY_ANNOUNCEMENTS} every {DISCOVERY_ANNOUNCEMENT_S * 1e3:g} ms), so that a node that joins late is
     discovered within one period instead of at the others' next announcement (up to seconds later).
     Writers: a short heartbeat period, so that wait_for_all_acked at the end of a run returns within
     ~20 ms instead of at the next default (3 s) heartbeat.
     Nothing else changes: locators, transports and the LOCALHOST discovery range stay as rmw_fastrtps
     sets them. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="ea_default_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>{DISCOVERY_ANNOUNCEMENTS}</count>
              <period><sec>0</sec><nanosec>{round(DISCOVERY_ANNOUNCEMENT_S * 1e9)}</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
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
    """The environment of every node: the run's domain, LOCALHOST discovery, one BLAS thread per process."""
    env = dict(os.environ)
    if fastdds_profile is not None and not env.get("FASTRTPS_DEFAULT_PROFILES_FILE") \
            and not env.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(fastdds_profile)
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(fastdds_profile)
    env["ROS_DOMAIN_ID"] = str(int(domain_id))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")  # five processes on a small machine: no BLAS thread pools
    env.setdefault("OMP_NUM_THREADS", "1")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def check_output_dir(out_dir: Path | str) -> Path:
    """Create ``out_dir`` and make sure a run can be written there, before anything starts.

    Raises :class:`OutputDirError` naming the path and the reason: ``out_dir/bag`` or
    ``out_dir/record.zip`` exists (a recording is never overwritten), a parent is not a directory, or
    the directory cannot be created or written (checked with a probe file, so it holds for root too).
    """
    out_dir = Path(out_dir)
    bag_dir = out_dir / "bag"
    if bag_dir.exists() and (not bag_dir.is_dir() or any(bag_dir.iterdir())):
        raise OutputDirError(f"output {bag_dir}: exists and is not empty (a bag is never overwritten); "
                             "choose another --out or remove it")
    if (out_dir / "record.zip").exists():
        raise OutputDirError(f"output {out_dir / 'record.zip'}: exists (a record is never overwritten); "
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


def stop_processes(procs: Mapping[str, subprocess.Popen[bytes]], grace_s: float = 3.0) -> None:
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


#: Real time: the node whose lateness delays no command (the reference publishes LOOKAHEAD control periods
#: ahead) runs at a lower CPU priority, so that on a small machine the sim → estimator → controller → sim
#: chain gets the cores when it needs them. (Not the recorder: it takes 4 messages per physics step, and at
#: a lower priority more commands were late, 20 of 2000 against 6 in one 20 s trial each.)
OFF_CRITICAL_PATH = (Role.REFERENCE, Role.RECORDER)
OFF_CRITICAL_PATH_NICENESS = 10


def default_out_dir(label: str, root: Path | None = None) -> Path:
    """``./runs/<timestamp>_<label>`` (under the current working directory unless ``root`` is given)."""
    base = Path.cwd() / "runs" if root is None else root
    return base / f"{_dt.datetime.now().strftime('%Y%m%d_%H%M%S')}_{label}"


def read_progress(path: Path) -> Progress | None:
    """The sim's progress file (``EA_PROGRESS_FILE``); None before the first line."""
    try:
        return parse_progress(path.read_text())
    except OSError:
        return None


def run_graph(
    config: FlightConfig,
    out_dir: Path | str,
    domain_id: int,
    *,
    real_time: bool = False,
    floor: bool = False,
    roles: Sequence[Role] = ALL_ROLES,
    namespace: str = "",
    timeout_s: float | None = None,
    on_started: Callable[[Mapping[str, subprocess.Popen[bytes]]], None] | None = None,
    node_parameters: Mapping[Role, Sequence[str]] | None = None,
    progress: ProgressCallback | None = None,
) -> Path:
    """Fly ``config`` (its sim.duration_s) through the node graph; return the bag directory.

    Raises GraphError naming the failing node. ``timeout_s`` (default 60 s + 20x the flight) bounds
    the whole run. ``on_started(procs)`` is called once all children are started (tests use it).
    ``roles`` may be a sub-graph, e.g. (estimator, recorder, replay) for scripts/replay.py; extra
    ``-p name:=value`` items per node go in ``node_parameters``.
    """
    unknown = [r for r in roles if r not in NODE_MODULES]
    if unknown:
        raise ValueError(f"unknown node(s) {unknown}; known: {', '.join(NODE_MODULES)}")
    out_dir = check_output_dir(out_dir)
    ensure_warm()  # every node loads the compiled kernels instead of compiling them at once
    (out_dir / "logs").mkdir(exist_ok=True)
    bag_dir = out_dir / "bag"
    params_file = out_dir / "params.yaml"
    params_file.write_text(params_file_text(config))
    controller = config.controller
    expected = expected_subscribers(tuple(roles), {Role.CONTROLLER: controller_inputs(
        controller.xdot_source == XdotSource.SENSOR, controller.state_source == StateSource.TRUTH)})
    profile = out_dir / "fastdds.xml"
    profile.write_text(FASTDDS_PROFILE)
    env = child_environment(domain_id, profile)
    # nodes declare their parameters once the recorder listens (their /parameter_events get recorded)
    env["EA_PARAMETER_EVENT_SUBSCRIBERS"] = "1" if Role.RECORDER in roles else "0"
    progress_file = out_dir / "progress"
    env["EA_PROGRESS_FILE"] = str(progress_file)
    if real_time:  # the command latency of every control instant (ea_sim.command_latency), for plots and tests
        env["EA_LATENCY_FILE"] = str(out_dir / "command_latency.csv")
    flags = [f"real_time:={'true' if real_time else 'false'}", f"floor:={'true' if floor else 'false'}"]
    extra: dict[Role, list[str]] = {role: list(flags) for role in roles}
    extra.setdefault(Role.RECORDER, []).extend([f"bag_dir:={bag_dir}", f"run_params_file:={params_file}"])
    for role, items in (node_parameters or {}).items():
        extra.setdefault(role, []).extend(items)
    if timeout_s is None:
        timeout_s = 60.0 + 20.0 * config.plant.duration_s
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Path] = {}
    previous = _install_termination_handlers()
    try:
        # Children inherit a blocked SIGINT: one sent while a child's interpreter still imports waits until
        # the node's quiet handler is in place (ea_ros.node_support.spin_node unblocks it), instead of
        # printing a KeyboardInterrupt traceback. Here a Ctrl-C waits until every child started (and is in
        # ``procs``, so it gets stopped).
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            for role in roles:
                logs[role.value] = out_dir / "logs" / f"{role.value}.log"
                command = node_command(role, params_file, expected[role], extra.get(role, ()), namespace)
                if real_time and role in OFF_CRITICAL_PATH:
                    command = ["nice", "-n", str(OFF_CRITICAL_PATH_NICENESS), *command]
                with open(logs[role.value], "wb") as log:
                    procs[role.value] = subprocess.Popen(command, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                                         stderr=subprocess.STDOUT, start_new_session=True)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        (out_dir / "pids.json").write_text(json.dumps({n: p.pid for n, p in procs.items()}) + "\n")
        if on_started is not None:
            on_started(procs)
        deadline = time.monotonic() + timeout_s
        next_report = time.monotonic() + 1.0
        while True:
            running = [n for n, p in procs.items() if p.poll() is None]
            failed = [(n, p.returncode) for n, p in procs.items() if p.returncode not in (None, 0)]
            if failed:
                node, code = failed[0]
                stop_processes(procs)
                module = NODE_MODULES[Role(node)]
                raise GraphError(f"node {node} ({module}) exited with code {code}; log {logs[node]}:\n"
                                 f"{_tail(logs[node])}", node, code)
            if not running:
                return bag_dir
            now = time.monotonic()
            if now > deadline:
                stop_processes(procs)
                raise GraphError(f"graph timeout after {timeout_s:g} s; still running: {', '.join(running)}",
                                 running[0], None)
            if progress is not None and now >= next_report:
                next_report = now + 1.0
                state = read_progress(progress_file)
                if state is not None:
                    progress(state)
            time.sleep(0.02)
    finally:
        stop_processes(procs)
        _restore_handlers(previous)


def _raise_interrupt(signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


def _install_termination_handlers() -> dict[int, Any]:
    """SIGINT, SIGTERM and SIGHUP raise KeyboardInterrupt (stop every child) while run_graph runs (main thread
    only), whatever handler the caller had (a script's quiet early exit, or SIGINT ignored by a parent)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {sig: signal.signal(sig, _raise_interrupt) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}


def _restore_handlers(previous: Mapping[int, Any]) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)
