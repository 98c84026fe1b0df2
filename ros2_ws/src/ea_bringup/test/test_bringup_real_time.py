"""Real time and hung nodes, forced on purpose: lateness that is counted, a graph that recovers, timeouts that name
the node, and a supervisor that stops what does not stop.

Real processes (scripts/run.py or run_graph), LOCALHOST discovery, ROS_DOMAIN_IDs 222 (real time), 223 (a hung
estimator), 224 (a node that never starts). Lateness is *forced* — the controller is SIGSTOPped for a known wall
time — and read back from the sim's per-instant latency trace (``command_latency.csv``), the done manifest, the
score and run.py's exit code. The real-time flight runs at a light setting (dt = 2 ms, control every 20 steps =
40 ms, IMU and attitude at 50 Hz: a sample at every control instant) so that the loaded CI machine keeps up
outside the forced stop.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ea_analysis.recording import read_recording
from ea_analysis.scoring import score_recording
from ea_bag import topic_message_counts
from ea_bringup.graph import GraphError, read_progress, run_graph, stop_processes
from ea_flight.flight_config import flight_config, with_duration
from ea_ros.topics import Role
from processes import alive  # this folder

SCRIPTS = Path(__file__).resolve().parents[4] / "scripts"
PERIOD_STEPS = 20
DT = 0.002
PERIOD_S = PERIOD_STEPS * DT
STOP_S = 0.6  # the controller is stopped this long: about STOP_S / PERIOD_S = 15 control instants
# The flight may not stop at the 10 m divergence bound: under load, a frozen controller's burst of fresh commands
# is applied by the sim a latency after its stamp while the estimator predicts with it from its stamp, and the
# EKF can lose the gate (seen once in a loaded suite run: gyro 123 of 238 samples rejected, stopped at 4.7 s).
# That is the real-time estimator's problem (noted for the paradigms issue), not what this accounting test checks.
LIGHT = ("-p", f"dt:={DT}", "--control-period-steps", str(PERIOD_STEPS), "--reference", "hover",
         "-p", "sim.divergence_bound_m:=1000",
         *(item for rate in ("imu:=50", "attitude:=50", "position:=10", "velocity:=50")
           for item in ("-p", "sensors." + rate.replace(":=", ".rate_hz:="))))


def _env(domain_id: int) -> dict[str, str]:
    assert domain_id in (222, 223, 224)
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")



def _wait_for_step(out: Path, step: int, run: subprocess.Popen[str] | None, deadline: float) -> None:
    while ((read_progress(out / "progress") or (0,))[0]) < step:
        assert run is None or run.poll() is None, run.communicate() if run else None
        assert time.monotonic() < deadline, f"the flight did not reach step {step}"
        time.sleep(0.02)


def _trace(path: Path) -> list[dict[str, float]]:
    with path.open() as handle:
        return [{key: float(value) for key, value in row.items()} for row in csv.DictReader(handle)]


@pytest.fixture(scope="module")
def stopped_controller_flight(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """run.py --real-time for 5 s simulated; the controller SIGSTOPped for STOP_S once 1.5 s were flown."""
    out = tmp_path_factory.mktemp("real_time") / "run"
    command = [sys.executable, str(SCRIPTS / "run.py"), "--real-time", "--duration", "5", *LIGHT, "--out", str(out),
               "--domain-id", "222", "--json"]
    run = subprocess.Popen(command, env=_env(222), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "pids.json").is_file():
            assert run.poll() is None, run.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.02)
        pids = json.loads((out / "pids.json").read_text())
        _wait_for_step(out, round(1.5 / DT), run, deadline)
        os.kill(pids["controller"], signal.SIGSTOP)
        stopped = time.monotonic()
        time.sleep(STOP_S)
        os.kill(pids["controller"], signal.SIGCONT)
        resumed = time.monotonic()
        stdout, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    return {"returncode": run.returncode, "stdout": stdout, "stderr": stderr, "out": out, "pids": pids,
            "stopped": stopped, "resumed": resumed}


def test_forced_lateness_is_counted_and_fails_the_run(stopped_controller_flight: dict) -> None:
    flight = stopped_controller_flight
    trace = _trace(flight["out"] / "command_latency.csv")
    stopped, resumed = flight["stopped"], flight["resumed"]
    # instants due while the controller was stopped, at least one period before it resumed: their command can
    # only come after the resume, i.e. more than one control period after they were due -> late, by construction
    forced = [row for row in trace if stopped <= row["due_s"] <= resumed - PERIOD_S]
    assert len(forced) >= round(STOP_S / PERIOD_S) - 2
    assert all(row["lag_s"] > PERIOD_S for row in forced)
    # the oldest of them waited about the whole stop
    assert resumed - forced[0]["due_s"] - PERIOD_S <= forced[0]["lag_s"] <= resumed - forced[0]["due_s"] + 0.5
    late_rows = [row for row in trace if row["lag_s"] > PERIOD_S]
    score = json.loads(flight["stdout"])
    assert score["late_steps"] == len(late_rows)  # the manifest counts what the trace shows
    # around the stop, exactly the forced instants are late, within one step at each edge (the instant due just
    # before the stop may have lost its command to it; the one due in the last period before the resume may
    # still have been answered within its period); lateness elsewhere is the machine's own (its load)
    window = [row for row in late_rows if stopped - PERIOD_S <= row["due_s"] <= resumed]
    assert len(forced) <= len(window) <= len(forced) + 2
    assert score["stopped"] is None, score["stopped"]
    assert score["control_steps"] == len(trace) == round(5.0 / PERIOD_S), (score["duration_s"], len(trace))
    assert score["max_lag_s"] == pytest.approx(max(row["lag_s"] for row in trace))
    assert score["max_lag_s"] >= STOP_S - 2 * PERIOD_S
    assert score["p99_lag_s"] > PERIOD_S  # about 15 of 125 instants late: the 99th percentile is among them
    # the controller computed only its newest estimate after the resume: the stopped instants were skipped
    assert score["skipped_control_steps"] >= len(forced) - 2
    assert any("late" in warning for warning in score["warnings"])
    # run.py: exit 1 above --max-late-fraction (default 1 %), with the figures and what to do
    assert flight["returncode"] == 1, flight["stderr"][-2000:]
    assert "real time not kept" in flight["stderr"] and f"of {score['control_steps']} control steps" in \
        flight["stderr"]


def test_the_graph_recovers_within_a_few_periods_after_the_stop(stopped_controller_flight: dict) -> None:
    trace = _trace(stopped_controller_flight["out"] / "command_latency.csv")
    resumed = stopped_controller_flight["resumed"]
    after = [row for row in trace if row["due_s"] >= resumed]
    assert len(after) >= 30
    # catch-up, not a backlog: within 5 control instants of the resume the lag is back under two periods and
    # stays there (a queue worked through one stale step at a time would keep the stop's lag for good)
    recovered = next(i for i, row in enumerate(after) if row["lag_s"] < 2 * PERIOD_S)
    assert recovered <= 5, [round(row["lag_s"], 3) for row in after[:10]]
    tail = sorted(row["lag_s"] for row in after[recovered:])
    assert tail[int(0.9 * (len(tail) - 1))] < 2 * PERIOD_S, tail[-10:]


def test_the_bag_holds_every_message_the_sim_published(stopped_controller_flight: dict) -> None:
    bag = stopped_controller_flight["out"] / "bag"
    _record, info = read_recording(bag)
    assert info.manifest is not None and info.manifest.real_time
    counts = topic_message_counts(bag)
    namespace_counts = {topic.lstrip("/"): n for topic, n in counts.items()}
    for topic, published in info.manifest.counts.items():
        assert namespace_counts.get(topic, 0) == published, (topic, namespace_counts.get(topic), published)
    assert info.manifest.late_steps == json.loads(stopped_controller_flight["stdout"])["late_steps"]
    for pid in stopped_controller_flight["pids"].values():
        assert not alive(pid)


# --- a hung node ------------------------------------------------------------------------------------------------


def test_a_hung_estimator_ends_the_run_within_the_step_timeout_naming_it(tmp_path: Path) -> None:
    """SIGSTOP (not kill) the estimator mid-flight in lockstep: the sim's step timeout (2 s) names ea_estimator,
    every process is gone (the stopped one by SIGKILL), and the bag scores up to the stop."""
    config = with_duration(flight_config("paper_text", {"reference.kind": "hover"}), 20.0)
    out = tmp_path / "run"
    state: dict = {}

    def on_started(procs: dict) -> None:
        state["procs"] = procs

    def stop_estimator_after_a_second() -> None:
        deadline = time.monotonic() + 120
        while "procs" not in state or not (out / "progress").is_file():
            time.sleep(0.02)
            assert time.monotonic() < deadline
        _wait_for_step(out, 1000, None, deadline)
        os.kill(state["procs"]["estimator"].pid, signal.SIGSTOP)
        state["stopped"] = time.monotonic()

    import threading

    stopper = threading.Thread(target=stop_estimator_after_a_second, daemon=True)
    stopper.start()
    with pytest.raises(GraphError) as failure:
        run_graph(config, out, 223, on_started=on_started, timeout_s=120,
                  node_parameters={Role.SIM: ["step_timeout_s:=2.0"]})
    ended = time.monotonic()
    stopper.join(timeout=5)
    assert "stopped" in state
    message = str(failure.value)
    assert "ea_estimator" in message and "timeout after 2 s" in message, message
    # the sim's 2 s timeout, then SIGINT/SIGTERM grace (3 s each: a stopped process handles neither) and SIGKILL
    assert ended - state["stopped"] < 2.0 + 2 * 3.0 + 5.0
    for proc in state["procs"].values():
        assert proc.poll() is not None and not alive(proc.pid)
    assert state["procs"]["estimator"].returncode == -signal.SIGKILL
    score = score_recording(out / "bag")
    assert 1.0 <= score["duration_s"] < 20.0 and score["samples"] > 900
    assert any("manifest" in warning for warning in score["warnings"])


def test_a_node_that_never_starts_is_named_by_the_startup_timeout(tmp_path: Path) -> None:
    """The controller is stopped before it could create a subscription: the first start-up timeout (3 s) names the
    topics whose subscriber is missing and the node that is not in the graph (ea_controller)."""
    config = with_duration(flight_config("paper_text", {"reference.kind": "hover"}), 2.0)

    def freeze_controller(procs: dict) -> None:
        os.kill(procs["controller"].pid, signal.SIGSTOP)

    timeouts = ["startup_timeout_s:=3.0"]
    started = time.monotonic()
    with pytest.raises(GraphError) as failure:
        run_graph(config, tmp_path / "run", 224, on_started=freeze_controller, timeout_s=120,
                  node_parameters={role: timeouts for role in (Role.SIM, Role.ESTIMATOR, Role.REFERENCE)})
    message = str(failure.value)
    assert "start-up timeout after 3 s" in message, message
    assert "subscribers)" in message and "not in the graph: ea_controller" in message, message
    assert time.monotonic() - started < 60


_STUBBORN = """
import signal, sys, time
for item in sys.argv[1:]:  # NAME=ign | NAME=dfl (explicit: a parent may have started us with SIGINT ignored)
    name, _, how = item.partition("=")
    signal.signal(getattr(signal, name), signal.SIG_IGN if how == "ign" else signal.SIG_DFL)
print("ready", flush=True)
time.sleep(60)
"""


def test_stop_processes_escalates_by_pid_to_sigterm_then_sigkill() -> None:
    procs = {name: subprocess.Popen([sys.executable, "-c", _STUBBORN, *ignored], stdout=subprocess.PIPE, text=True)
             for name, ignored in (("polite", ("SIGINT=dfl", "SIGTERM=dfl")),
                                   ("ignores_sigint", ("SIGINT=ign", "SIGTERM=dfl")),
                                   ("ignores_both", ("SIGINT=ign", "SIGTERM=ign")))}
    for proc in procs.values():
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    started = time.monotonic()
    stop_processes(procs, grace_s=0.5)
    elapsed = time.monotonic() - started
    assert procs["polite"].returncode == -signal.SIGINT
    assert procs["ignores_sigint"].returncode == -signal.SIGTERM
    assert procs["ignores_both"].returncode == -signal.SIGKILL
    assert 1.0 <= elapsed < 1.0 + 5.0  # two grace periods, then SIGKILL at once
    for proc in procs.values():
        assert proc.stdout is not None
        proc.stdout.close()
