"""Two namespaced graphs in one ROS domain fly at once without cross-talk.

``scripts/run.py --namespace uav1`` and ``--namespace uav2`` (different seeds, modes and periods; 2 s each)
run side by side in ROS_DOMAIN_ID 152 (LOCALHOST discovery), each with its own clock (/uavN/clock), each
node waiting for its own graph's subscribers only (start-up, parameter events). While they fly,
``scripts/set_mode.py ea --namespace uav1`` switches uav1's controller only. Checked: each bag holds its
own namespace's topics (and rcl's global /rosout and /parameter_events), one message per step on the
per-step topics, and each flight equals the same configuration flown alone by the ROS-free core
(``fly(..., 'core')``, uav1 with the switch at the step its controller logged) exactly: max |Δ| 0.0 on
ground truth, odom, reference, cmd, actuator state and diagnostics. Any message of one graph reaching the
other (a clock, a sample, a command) would break that equality. The bags are read with rosbags (an
independent reader). /rosout and /parameter_events are rcl's global topics, so each recorder also records
the other vehicle's lines and events: scoring must keep only the bag's own nodes' controller.mode changes.
For uav2's bag to hold uav1's switch, uav2's recorder must still run when it happens: the order is forced,
not left to a race. uav2's nodes but its recorder are held (SIGSTOP, by PID, while their interpreters still
start: no timeout runs yet) from their start until set_mode.py has switched uav1, then released (SIGCONT),
so uav2 flies after the switch and its recorder, up all along, records it.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from ea_analysis.recording import load_recording
from ea_analysis.scoring import score_recording
from ea_bringup.derived_topics import RECORDED
from ea_bringup.flight import fly
from ea_flight.flight_config import flight_config
from ea_ros.topics import TOPICS
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

DOMAIN = 152
SCRIPTS = Path(__file__).resolve().parents[4] / "scripts"
GLOBAL_TOPICS = {"/rosout", "/parameter_events"}
PER_STEP = ("clock", "sim/ground_truth", "sim/applied_wrench", "imu", "odom", "reference", "cmd",
            "controller/diagnostics")
ARRAYS = ("step", "x_true", "odometry", "setpoint", "u_cmd", "u_act", "diagnostics")
#: namespace → (run.py flags, overrides of the same flight for the core, simulated seconds)
VEHICLES: dict[str, tuple[list[str], dict[str, object], float]] = {
    "uav1": (["--mode", "baseline", "--seed", "1"], {"controller.mode": "baseline", "seed": 1}, 2.0),
    "uav2": (["--mode", "ea", "--seed", "2", "--period", "15"], {"controller.mode": "ea", "seed": 2,
                                                                 "reference.period_s": 15.0,
                                                                 "reference.mean_speed_mps": 0.0}, 2.0),
}
NODES = ("ea_sim", "ea_estimator", "ea_reference", "ea_controller", "ea_recorder")
#: run_graph's pids.json names of the nodes held while uav1 is switched (all but the recorder).
HELD_ROLES = ("sim", "estimator", "reference", "controller")


def _env() -> dict[str, str]:
    """This test runs in the set-up venv (scripts/test.sh bootstraps first): the scripts skip their own
    bootstrap, so that two starting at once never run pip side by side."""
    return dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1", EA_BOOTSTRAPPED="1")


def _bag_contents(bag: Path) -> tuple[dict[str, int], set[str], set[str]]:
    """(message count per topic, nodes that published parameter events, logger names on /rosout) via rosbags."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        event_nodes, loggers = set(), set()
        wanted = [c for c in reader.connections if c.topic in GLOBAL_TOPICS]
        for connection, _t, raw in reader.messages(connections=wanted):
            msg = typestore.deserialize_cdr(raw, connection.msgtype)
            if connection.topic == "/parameter_events":
                event_nodes.add(msg.node)
            else:
                loggers.add(msg.name)
    return counts, event_nodes, loggers


def _hold_graph(out: Path, run: subprocess.Popen[str], timeout_s: float = 60.0) -> list[int]:
    """SIGSTOP the HELD_ROLES processes of the graph being started into ``out`` as soon as run_graph has written
    their PIDs (out/pids.json, right after spawning them); returns the PIDs held (for :func:`_release`)."""
    pids_file = out / "pids.json"
    deadline = time.monotonic() + timeout_s
    while True:
        assert run.poll() is None, run.communicate()
        assert time.monotonic() < deadline, f"no {pids_file} after {timeout_s:g} s"
        try:
            pids = json.loads(pids_file.read_text())
            break
        except (OSError, ValueError):  # not written yet (or half written)
            time.sleep(0.005)
    held = [int(pids[role]) for role in HELD_ROLES]
    for pid in held:
        os.kill(pid, signal.SIGSTOP)
    assert not (out / "progress").exists(), "the graph was flying before it was held"
    return held


def _release(held: list[int]) -> None:
    for pid in held:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)


@dataclass
class Flights:
    """The two flights: run directories, run.py's JSON answers, set_mode.py's result, uav1's switch step."""

    outs: dict[str, Path]
    answers: dict[str, dict[str, object]]
    set_mode: subprocess.CompletedProcess[str]
    switch_step: int
    wall_s: float


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> Flights:
    """Both graphs at once in one domain; uav1 switched to EA in flight by set_mode.py --namespace uav1."""
    tmp_path = tmp_path_factory.mktemp("namespaces")
    start = time.monotonic()
    runs: dict[str, subprocess.Popen[str]] = {}
    outs = {ns: tmp_path / ns for ns in VEHICLES}
    for ns, (flags, _overrides, duration) in VEHICLES.items():
        runs[ns] = subprocess.Popen(
            [sys.executable, str(SCRIPTS / "run.py"), *flags, "--duration", str(duration), "--namespace", ns,
             "--domain-id", str(DOMAIN), "--out", str(outs[ns]), "--no-score", "--quiet"],
            env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    held: list[int] = []
    try:
        held = _hold_graph(outs["uav2"], runs["uav2"])  # uav2 flies only after uav1's switch (see the docstring)
        # once uav1 flies (its progress file appears ≥ 1 s into the flight), switch its controller only
        deadline = time.monotonic() + 150
        while not (outs["uav1"] / "progress").exists():
            assert runs["uav1"].poll() is None, runs["uav1"].communicate()
            assert time.monotonic() < deadline, "uav1 did not start flying"
            time.sleep(0.05)
        set_mode = subprocess.run([sys.executable, str(SCRIPTS / "set_mode.py"), "ea", "--namespace", "uav1",
                                   "--domain-id", str(DOMAIN), "--timeout", "30"], env=_env(), capture_output=True,
                                  text=True, timeout=120)
        _release(held)
        results = {ns: run.communicate(timeout=240) for ns, run in runs.items()}
    finally:
        _release(held)  # a stopped process would not see the SIGINT below
        for run in runs.values():  # only after a failure above: interrupt a run still going (its group, by PID)
            if run.poll() is None:
                os.killpg(run.pid, signal.SIGINT)
                run.wait(30)
    for ns, run in runs.items():
        assert run.returncode == 0, (ns, results[ns][1])
        assert results[ns][0].lstrip().startswith("{"), (ns, results[ns])
    assert set_mode.returncode == 0, set_mode.stderr
    switch = re.search(r"mode switch baseline -> ea: .* effective from step (\d+)",
                       (outs["uav1"] / "logs" / "controller.log").read_text())
    assert switch is not None, "uav1's controller logged no switch"
    return Flights(outs, {ns: json.loads(results[ns][0]) for ns in VEHICLES}, set_mode, int(switch.group(1)),
                   time.monotonic() - start)


def test_set_mode_switches_only_the_addressed_vehicle(flights: Flights) -> None:
    assert "/uav1/ea_controller" in flights.set_mode.stdout
    assert "mode switch" not in (flights.outs["uav2"] / "logs" / "controller.log").read_text()
    print(f"\nset_mode.py --namespace uav1: effective from step {flights.switch_step} of uav1's "
          f"{round(VEHICLES['uav1'][2] / 0.001)}")


def _mode_changes(bag: Path, node: str) -> list[str]:
    """The controller.mode values ``node`` set, from the bag's /parameter_events (rosbags' deserializer)."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic == "/parameter_events"]
        return [p.value.string_value for connection, _t, raw in reader.messages(connections=wanted)
                for msg in (typestore.deserialize_cdr(raw, connection.msgtype),) if msg.node == node
                for p in msg.changed_parameters if p.name == "controller.mode"]


def test_two_namespaced_graphs_in_one_domain_fly_without_cross_talk(flights: Flights) -> None:
    report = []
    for ns, (_flags, overrides, duration) in VEHICLES.items():
        other = next(o for o in VEHICLES if o != ns)
        bag = Path(str(flights.answers[ns]["recording"]))
        counts, event_nodes, loggers = _bag_contents(bag)
        # only its own namespace's topics (besides rcl's global ones): each of the graph's topics and the
        # recorder's derived ones (/tf, EA diagnostics, errors), all under the vehicle's namespace
        expected = {f"/{ns}/{t.name}" for t in TOPICS if not t.name.startswith("/")} | {f"/{ns}/{d}" for d in RECORDED}
        assert set(counts) - GLOBAL_TOPICS == expected
        steps = round(duration / 0.001)
        for topic in PER_STEP:
            assert counts[f"/{ns}/{topic}"] == steps, (ns, topic)
        assert counts[f"/{ns}/sim/step"] == 1
        # its own nodes' parameter declarations (each node waits for its own recorder) and log lines are there
        assert {f"/{ns}/{n}" for n in NODES} <= event_nodes, (ns, event_nodes)
        assert {f"{ns}.{n}" for n in NODES if n != "ea_recorder"} <= loggers, (ns, loggers)

        schedule = [(flights.switch_step * 0.001, "ea")] if ns == "uav1" else []
        core = fly(flight_config("paper_text", overrides), duration, "core", mode_schedule=schedule).record
        graph = load_recording(bag)
        assert core is not None and not core.stopped_reason and len(core) == steps
        diff = 0.0
        for name in ARRAYS:
            a, b = getattr(core, name), getattr(graph, name)
            assert a.shape == b.shape, (ns, name)
            np.testing.assert_array_equal(a, b, err_msg=f"{ns} {name}")
            diff = max(diff, float(np.max(np.abs(a - b))))
        assert graph.params_text == core.params_text, ns
        expected_ea = np.arange(steps) >= flights.switch_step if ns == "uav1" else np.ones(steps, dtype=bool)
        np.testing.assert_array_equal(graph.ea_active, expected_ea, err_msg=ns)
        report.append(f"{ns}: {steps} steps, graph-core max |Δ| {diff:g}, foreign loggers on its /rosout "
                      f"{sorted(name for name in loggers if name.startswith(other))}")
    print(f"\nnamespaces: uav1 switched at step {flights.switch_step}; " + "; ".join(report)
          + f"; both flights {flights.wall_s:.1f} s wall")


def test_scoring_keeps_only_the_own_vehicles_parameter_events(flights: Flights) -> None:
    """/parameter_events is global (rcl): each recorder also records the other vehicle's events; scoring must
    filter them by node (the bag's namespace). uav2's recorder ran through uav1's switch (the fixture's order)."""
    uav2_bag = Path(str(flights.answers["uav2"]["recording"]))
    assert _mode_changes(uav2_bag, "/uav1/ea_controller") == ["ea"], "uav1's switch is not in uav2's bag"
    for ns in VEHICLES:
        score = score_recording(Path(str(flights.answers[ns]["recording"])))
        nodes = {event["node"] for event in score["parameter_events"]}
        assert nodes <= {f"/{ns}/ea_controller"}, (ns, score["parameter_events"])
    assert score_recording(Path(str(flights.answers["uav1"]["recording"])))["parameter_events"]
