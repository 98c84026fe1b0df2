"""Clean shutdown: a finished run and a Ctrl-C leave no traceback in any log, and exit 0 and 130.

``scripts/run.py`` runs in its own session (process group) in ROS_DOMAIN_ID 153 with LOCALHOST discovery;
Ctrl-C is SIGINT to that group, by its PID (what a terminal sends). run.py stops the nodes by PID
(SIGINT, SIGTERM, SIGKILL). Checked after each: run.py's exit code (0 done, 130 interrupted), no
'Traceback', 'fatal' or 'context is invalid' in run.py's output or in any node's log (``RUN/logs``),
every node process gone (``RUN/pids.json``), and after an interrupt in flight a closed, readable bag.
Interrupts land in flight and while the nodes are still starting (importing, loading kernels).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ea_bag import bag_is_complete, topic_message_counts
from processes import alive  # this folder

DOMAIN = 153
SCRIPTS = Path(__file__).resolve().parents[4] / "scripts"
NODE_LOGS = ("sim", "estimator", "reference", "controller", "recorder")
BAD = re.compile(r"traceback|fatal|context is invalid", re.IGNORECASE)
EXIT_INTERRUPTED = 130


def _env() -> dict[str, str]:
    """The test runs in the set-up venv (scripts/test.sh bootstraps first): run.py skips its bootstrap."""
    return dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1", EA_BOOTSTRAPPED="1")


def _start(out: Path, duration: float) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, str(SCRIPTS / "run.py"), "--duration", str(duration), "--out", str(out),
                             "--quiet", "--no-score"], env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _wait_for(path: Path, run: subprocess.Popen[str], timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        assert run.poll() is None, f"run.py ended before {path.name} appeared: {run.communicate()}"
        assert time.monotonic() < deadline, f"no {path} after {timeout_s} s"
        time.sleep(0.02)


def _interrupt(run: subprocess.Popen[str]) -> tuple[str, str]:
    """Ctrl-C: SIGINT to run.py's process group (its own session), by PID; its output."""
    os.killpg(run.pid, signal.SIGINT)
    return run.communicate(timeout=60)



def _check_clean(out: Path, stdout: str, stderr: str) -> dict[str, str]:
    """No bad line in run.py's output or any node log; every node process gone. The logs by node."""
    for name, text in (("run.py stdout", stdout), ("run.py stderr", stderr)):
        assert not BAD.search(text), f"{name}:\n{text[-3000:]}"
    logs = {path.stem: path.read_text(errors="replace") for path in sorted((out / "logs").glob("*.log"))}
    assert set(logs) == set(NODE_LOGS), logs.keys()
    for node, text in logs.items():
        assert not BAD.search(text), f"{node}.log:\n{text[-3000:]}"
    pids = json.loads((out / "pids.json").read_text())
    assert set(pids) == set(NODE_LOGS)
    assert not [n for n, pid in pids.items() if alive(pid)], "node processes left running"
    return logs


def test_a_finished_run_exits_0_and_logs_no_traceback(tmp_path: Path) -> None:
    out = tmp_path / "done"
    run = _start(out, 0.3)
    stdout, stderr = run.communicate(timeout=240)
    assert run.returncode == 0, stderr
    logs = _check_clean(out, stdout, stderr)
    for node in ("sim", "estimator", "reference", "controller"):
        assert "done" in logs[node].splitlines()[-1], (node, logs[node])
    assert "stopped early" not in logs["recorder"]
    assert topic_message_counts(out / "bag")["/cmd"] == 300


def test_ctrl_c_in_flight_exits_130_and_logs_no_traceback(tmp_path: Path) -> None:
    out = tmp_path / "flight"
    run = _start(out, 30.0)
    _wait_for(out / "progress", run)  # the sim writes it once per wall second of flight
    stdout, stderr = _interrupt(run)
    assert run.returncode == EXIT_INTERRUPTED, stderr
    assert "interrupted; every node was stopped" in stderr
    logs = _check_clean(out, stdout, stderr)
    assert "bag closed" in logs["recorder"]
    assert bag_is_complete(out / "bag")  # the recorder closed it on SIGINT
    counts = topic_message_counts(out / "bag")
    assert 0 < counts["/cmd"] < 30000 and counts["/sim/step"] == 0


@pytest.mark.parametrize("after_s", [0.0, 2.0])
def test_ctrl_c_while_the_nodes_start_exits_130_and_logs_no_traceback(tmp_path: Path, after_s: float) -> None:
    """Ctrl-C ``after_s`` after the nodes were started (pids.json): they are still importing or loading."""
    out = tmp_path / "start"
    run = _start(out, 30.0)
    _wait_for(out / "pids.json", run)
    time.sleep(after_s)
    stdout, stderr = _interrupt(run)
    assert run.returncode == EXIT_INTERRUPTED, stderr
    _check_clean(out, stdout, stderr)


def test_ctrl_c_while_run_py_imports_exits_130_quietly(tmp_path: Path) -> None:
    run = _start(tmp_path / "early", 30.0)
    time.sleep(0.3)  # run.py imports numpy, the core and rclpy for well over a second
    stdout, stderr = _interrupt(run)
    assert not BAD.search(stdout + stderr), stderr[-2000:]
    assert run.returncode == EXIT_INTERRUPTED
