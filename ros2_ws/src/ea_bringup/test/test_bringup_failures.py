"""Failures and bad inputs end to end: killed nodes, a killed recorder (repair.py), unwritable output,
divergence, invalid configuration, refused in-flight parameter changes and a burst of malformed messages.

Real processes through scripts/run.py (or run_graph) with LOCALHOST discovery and fixed ROS_DOMAIN_IDs
230 (killed estimator), 231 (killed recorder) and 232 (the other graph tests, one after another: each
leaves nothing running). Fast DDS refuses ids above 232 (port 7400 + 250 id overflows), so 233-249
cannot be used; run.py now says so (exit 2). No process is left behind (checked by PID via pids.json).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
import yaml
from ea_analysis.scoring import score_recording
from ea_bag import bag_is_complete, read_bag, topic_message_counts
from ea_bringup.flight import fly
from ea_bringup.graph import read_progress, run_graph
from ea_flight.flight_config import flight_config
from ea_reference.reference_node import LOOKAHEAD
from processes import alive  # this folder

SCRIPTS = Path(__file__).resolve().parents[4] / "scripts"
PER_STEP = ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/odom", "/reference", "/cmd",
            "/controller/diagnostics")


def _env(domain_id: int) -> dict[str, str]:
    assert 230 <= domain_id <= 232
    return dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1")


def _script(name: str, *args: str, domain_id: int, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPTS / name), *args], env=_env(domain_id), capture_output=True,
                          text=True, timeout=timeout)



def _fly_and_kill(out: Path, victim: str, after_steps: int, domain_id: int) -> tuple[subprocess.CompletedProcess,
                                                                                      dict[str, int]]:
    """run.py --duration 30; SIGKILL ``victim`` once the sim's progress file reports ``after_steps`` steps flown
    (a step count, not a wall delay: on a loaded machine the first steps wait for every node to load its kernels)."""
    run = subprocess.Popen([sys.executable, str(SCRIPTS / "run.py"), "--duration", "30", "--out", str(out),
                            "--domain-id", str(domain_id)], env=_env(domain_id), stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        sim_log, pids_file = out / "logs" / "sim.log", out / "pids.json"
        while not (pids_file.is_file() and sim_log.is_file() and "all subscribers matched" in sim_log.read_text()):
            assert run.poll() is None, run.communicate()
            assert time.monotonic() < deadline, "the flight did not start"
            time.sleep(0.05)
        pids = json.loads(pids_file.read_text())
        while ((read_progress(out / "progress") or (0,))[0]) < after_steps:
            assert run.poll() is None, run.communicate()
            assert time.monotonic() < deadline, f"the flight did not reach step {after_steps}"
            time.sleep(0.05)
        assert run.poll() is None
        os.kill(pids[victim], signal.SIGKILL)
        stdout, stderr = run.communicate(timeout=120)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    return subprocess.CompletedProcess(run.args, run.returncode, stdout, stderr), pids


def _check_truncated_counts(counts: dict[str, int], cut: bool = False) -> None:
    """Counts of a flight cut short: every per-step topic up to the failure step, nothing in between lost.

    ``cut``: a recovered bag ends at a chunk boundary, i.e. anywhere inside a step (±1 step per topic).
    """
    steps = counts["/clock"]
    assert 0 < steps < 30_000
    if cut:
        per_step = [counts[t] for t in (*PER_STEP, "/imu") if t != "/reference"]
        assert max(per_step) - min(per_step) <= 2, counts
        # the reference is a plan, published LOOKAHEAD control periods ahead of the clock
        assert 0 <= counts["/reference"] - steps <= LOOKAHEAD + 2, counts
        assert abs(counts["/position"] - (steps + 99) // 100) <= 1
        return
    assert counts["/sim/ground_truth"] == counts["/sim/applied_wrench"] == counts["/imu"] == steps
    assert steps - 2 <= counts["/cmd"] <= counts["/odom"] <= steps
    assert counts["/reference"] >= counts["/cmd"] and counts["/controller/diagnostics"] == counts["/cmd"]
    assert counts["/position"] == (steps + 99) // 100  # 10 Hz fixes of the steps flown
    assert counts["/sim/step"] == 0  # the done manifest never came


# --- 1. a node killed mid-run -----------------------------------------------------------------------------------


def test_killed_estimator_stops_run_py_and_leaves_a_scorable_bag(tmp_path):
    out = tmp_path / "run"
    result, pids = _fly_and_kill(out, "estimator", 1000, 230)
    assert result.returncode == 1, result.stderr
    assert "node estimator (ea_estimator.estimator_node) exited with code -9" in result.stderr
    assert not [n for n, pid in pids.items() if alive(pid)]
    # the recorder got SIGINT from stop_processes and closed its bag (summary + metadata.yaml)
    bag = out / "bag"
    assert bag_is_complete(bag) and (bag / "metadata.yaml").is_file()
    assert "stopped early; bag closed" in (out / "logs" / "recorder.log").read_text()
    assert "partial bag" in result.stderr and "closed" in result.stderr
    counts = topic_message_counts(bag)
    _check_truncated_counts(counts)
    score = score_recording(out)
    samples = sum(s["samples"] for s in score["segments"])
    assert samples == counts["/cmd"] > 0
    assert score["trk_pos_rmse_m"] is not None and score["stopped"] is None  # no final manifest: cut short
    print(f"estimator SIGKILL: rc {result.returncode}; counts {counts}; scored samples {samples}")


# --- 2. the recorder killed: repair.py ---------------------------------------------------------------------------


def test_killed_recorder_then_repair_and_score(tmp_path):
    out = tmp_path / "run"
    result, pids = _fly_and_kill(out, "recorder", 2000, 231)
    assert result.returncode == 1
    assert "node recorder (ea_bringup.recorder_node) exited with code -9" in result.stderr
    assert "INCOMPLETE" in result.stderr and "repair.py" in result.stderr
    assert not [n for n, pid in pids.items() if alive(pid)]
    bag = out / "bag"
    assert not bag_is_complete(bag) and not (bag / "metadata.yaml").exists()

    unrepaired = _script("score.py", str(out), domain_id=231)
    assert unrepaired.returncode == 2
    assert "incomplete" in unrepaired.stderr and f"./scripts/repair.py {out}" in unrepaired.stderr

    repaired = _script("repair.py", str(out), "--json", domain_id=231)
    assert repaired.returncode == 0, repaired.stderr
    recovered = json.loads(repaired.stdout)["message_counts"]
    assert bag_is_complete(bag) and (bag / "metadata.yaml").is_file()
    assert recovered == topic_message_counts(bag)
    _check_truncated_counts(recovered, cut=True)
    text = _script("repair.py", str(out), domain_id=231)  # the plain table; an intact bag is rewritten as is
    assert text.returncode == 0 and "was already complete" in text.stdout and "/odom" in text.stdout

    scored = _script("score.py", str(out), "--json", domain_id=231)
    assert scored.returncode == 0, scored.stderr
    score = json.loads(scored.stdout)[0]
    assert sum(s["samples"] for s in score["segments"]) > 0
    print(f"recorder SIGKILL: rc {result.returncode}; recovered {recovered}")


# --- 3. output directory refused before any node runs ------------------------------------------------------------


def _refused(out: Path, domain_id: int) -> subprocess.CompletedProcess:
    result = _script("run.py", "--duration", "0.1", "--out", str(out), "--domain-id", str(domain_id),
                     domain_id=domain_id, timeout=60)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert not (out / "logs").exists() and not (out / "pids.json").exists()  # no node was started
    return result


def test_unwritable_or_occupied_output_is_refused_at_start(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    result = _refused(blocker / "run", 232)
    assert f"output {blocker / 'run'}: {blocker} is not a directory" in result.stderr

    result = _refused(Path("/proc/ea_no_such_dir/run"), 232)  # read-only for root too
    assert "output /proc/ea_no_such_dir/run: not writable" in result.stderr

    occupied = tmp_path / "old"
    (occupied / "bag").mkdir(parents=True)
    (occupied / "bag" / "old_0.mcap").write_bytes(b"keep me")
    result = _refused(occupied, 232)
    assert f"output {occupied / 'bag'}: exists and is not empty" in result.stderr
    assert (occupied / "bag" / "old_0.mcap").read_bytes() == b"keep me"

    if os.geteuid() != 0:  # root ignores permission bits
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o555)
        result = _refused(locked / "run", 232)
        assert f"output {locked / 'run'}: not writable (Permission denied" in result.stderr


def test_disk_full_write_raises_and_what_was_written_is_recoverable(tmp_path):
    """Disk full, modelled by RLIMIT_FSIZE (EFBIG instead of ENOSPC: the same OSError path in BagWriter)."""
    code = textwrap.dedent(f"""
        import resource, signal, sys
        from ea_bag import BagWriter
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))
        w = BagWriter({str(tmp_path / 'bag')!r}, chunk_size=16_384)
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        from rosgraph_msgs.msg import Clock
        from rclpy.serialization import serialize_message
        n = 0
        try:
            while True:
                m = Clock(); m.clock.sec = n // 1000; m.clock.nanosec = (n % 1000) * 1_000_000
                w.write("/clock", serialize_message(m), n * 1_000_000)
                n += 1
        except OSError as err:
            print(n, type(err).__name__, err.errno, flush=True)
            sys.exit(1)
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 1, result.stderr
    written, kind, errno_ = result.stdout.split()
    assert kind == "OSError" and int(errno_) == 27  # EFBIG (ENOSPC=28 on a full disk)
    repaired = _script("repair.py", str(tmp_path / "bag"), "--json", domain_id=232)
    assert repaired.returncode == 0, repaired.stderr
    recovered = json.loads(repaired.stdout)["message_counts"]["/clock"]
    assert 0 < recovered <= int(written)  # up to the last complete chunk
    print(f"disk full: {written} writes before EFBIG, {recovered} recovered")


# --- 4. divergence ------------------------------------------------------------------------------------------------


def test_divergence_through_run_py(tmp_path):
    out = tmp_path / "run"
    result = _script("run.py", "--duration", "0.5", "--out", str(out), "--domain-id", "232",
                     "-p", "sim.divergence_bound_m:=0.01", domain_id=232)
    assert result.returncode == 1, result.stderr
    stopped = [line for line in result.stdout.splitlines() if line.startswith("STOPPED: ")]
    assert len(stopped) == 1 and "sim.divergence_bound_m = 0.01 m" in stopped[0]
    bag = out / "bag"
    assert bag_is_complete(bag)
    counts = topic_message_counts(bag)
    assert 0 < counts["/cmd"] == counts["/odom"] < 500
    assert score_recording(out)["stopped"] == stopped[0].removeprefix("STOPPED: ")
    sim_lines = [m.msg for topic, _ty, _t, m in read_bag(bag) if topic == "/rosout" and m.name == "ea_sim"]
    assert any("stopping:" in line and "divergence_bound_m" in line for line in sim_lines)
    print(f"divergence: {stopped[0]}; counts /odom {counts['/odom']}")


# --- 5. invalid configuration -------------------------------------------------------------------------------------

PRESET = "config/paper_text.yaml (with overrides)"
INVALID = [
    (["--preset", "nope"], ["unknown preset 'nope'", "known presets: ", "paper_code", "paper_text"]),
    (["-p", "nope.x:=1"], ["override nope.x:=1: unknown parameter 'nope.x'", "allowed names"]),
    (["-p", "vehicle.wings:=2"], ["unknown parameter 'vehicle.wings'", "allowed names in 'vehicle.'", "vehicle.mass"]),
    (["-p", "controller.mdoe:=ea"],
     ["override controller.mdoe:='ea': unknown parameter 'controller.mdoe'", "did you mean 'controller.mode'"]),
    (["-p", "ea_controller.controller.mode:=ea"],
     ["a node prefix ('ea_controller.') is not allowed", "shared by every node", "set 'controller.mode'"]),
    (["--speed", "100"], ["refused: ", "beyond twice what the vehicle can give", "--allow-infeasible"]),
    (["--real-time", "--max-late-fraction", "2"], ["--max-late-fraction 2.0: allowed [0, 1]"]),
    (["-p", "vehicle.mass:=heavy"], [PRESET, "'vehicle.mass' = 'heavy'", "expected a number"]),
    (["-p", "sensors.imu.gyro_noise_density:=-1"],
     [PRESET, "'sensors.imu.gyro_noise_density' = -1.0 is out of range; allowed [0.0, inf]"]),
    (["-p", "vehicle.mass:=0"], [PRESET, "'vehicle.mass' = 0.0 is out of range; allowed (0.0, inf]"]),
    (["-p", "dt:=0"], [PRESET, "'dt' = 0.0 is out of range; allowed (0.0, 0.1]"]),
    (["-p", "dt:=-0.001"], [PRESET, "'dt' = -0.001 is out of range"]),
    (["--period", "0"], [PRESET, "'reference.period_s' = 0.0 is out of range; allowed (0.0, inf]"]),
    (["-p", "sensors.position.rate_hz:=2000"],
     [PRESET, "'sensors.position.rate_hz' = 2000.0 Hz", "at most 1000 Hz"]),
]


@pytest.mark.parametrize(("args", "expected"), INVALID, ids=[" ".join(a) for a, _ in INVALID])
def test_invalid_configuration_exits_2_naming_source_key_value_range(args, expected):
    result = _script("run.py", "--duration", "0.01", *args, domain_id=232, timeout=60)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    for text in expected:
        assert text in result.stderr, (text, result.stderr)


@pytest.mark.parametrize("edit", ["node section", "unknown key"])
def test_bad_params_file_is_refused_by_run_py(tmp_path, edit):
    """--preset PATH: a node-named section (one configuration is shared by every node) or an unknown key is
    refused, exit 2, naming the file, the section or key, and what is allowed; nothing is started."""
    document = yaml.safe_load((SCRIPTS.parent / "config" / "paper_text.yaml").read_text())
    if edit == "node section":
        document["ea_controller"] = {"ros__parameters": {"controller": {"mode": "ea"}}}
        expected = ["section 'ea_controller' is not allowed, only '/**'", "shared by every node"]
    else:
        document["/**"]["ros__parameters"]["sim"]["divergence_bound"] = 5.0  # sic
        expected = ["unknown parameter 'sim.divergence_bound'", "did you mean 'sim.divergence_bound_m'"]
    preset = tmp_path / "edited.yaml"
    preset.write_text(yaml.safe_dump(document))
    out = tmp_path / "run"
    result = _script("run.py", "--duration", "0.01", "--preset", str(preset), "--out", str(out), domain_id=232,
                     timeout=60)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    for text in [str(preset), *expected]:
        assert text in result.stderr, (text, result.stderr)
    assert not out.exists()


def test_domain_id_out_of_range_is_refused(tmp_path):
    result = _script("run.py", "--duration", "0.1", "--out", str(tmp_path / "run"), "--domain-id", "240",
                     domain_id=232, timeout=60)
    assert result.returncode == 2 and "--domain-id 240 is out of range; allowed [0, 232]" in result.stderr
    assert not (tmp_path / "run").exists()


def test_invalid_configuration_graph_refuses_before_starting(tmp_path):
    out = tmp_path / "run"
    result = _script("run.py", "--duration", "0.1", "--out", str(out), "-p", "sensors.position.rate_hz:=2000",
                     "--domain-id", "232", domain_id=232, timeout=60)
    assert result.returncode == 2 and "'sensors.position.rate_hz' = 2000.0 Hz" in result.stderr
    assert not out.exists()  # nothing was written, no node was started


SET_PARAMETERS = """
import sys, time
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
rclpy.init()
node = rclpy.create_node("ea_test_set_parameters", start_parameter_services=False)
client = node.create_client(SetParameters, "/ea_controller/set_parameters")
assert client.wait_for_service(timeout_sec=30), "no controller"
S, D = ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE
request = SetParameters.Request(parameters=[
    Parameter(name="controller.virtual_input", value=ParameterValue(type=S, string_value="lqr")),
    Parameter(name="vehicle.mass", value=ParameterValue(type=D, double_value=2.0))])
future = client.call_async(request)
executor = SingleThreadedExecutor()
executor.add_node(node)
deadline = time.monotonic() + 20
while not future.done() and time.monotonic() < deadline:
    executor.spin_once(timeout_sec=0.05)
for r in future.result().results:
    print(f"{int(r.successful)}|{r.reason}", flush=True)
"""


def test_read_only_controller_parameters_refused_in_flight(tmp_path):
    domain = 232
    answers = {}

    def set_when_started(_procs):
        def call():
            answers["result"] = subprocess.run([sys.executable, "-c", SET_PARAMETERS], env=_env(domain),
                                               capture_output=True, text=True, timeout=60)

        thread = threading.Thread(target=call, daemon=True)
        thread.start()
        answers["thread"] = thread

    out = tmp_path / "run"
    config = flight_config("paper_text", {"sim.duration_s": 3.0})
    bag = run_graph(config, out, domain, on_started=set_when_started)
    answers["thread"].join(60)
    result = answers["result"]
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("0|") for line in lines), lines
    assert "read-only" in lines[0].lower() and "read-only" in lines[1].lower()
    # the flight was unaffected: the configured values stay, every step recorded
    counts = topic_message_counts(bag)
    assert all(counts[t] == 3000 for t in PER_STEP)
    events = [p.name for topic, _ty, _t, m in read_bag(bag) if topic == "/parameter_events"
              and m.node == "/ea_controller" for p in m.changed_parameters]
    assert "controller.virtual_input" not in events and "vehicle.mass" not in events
    print(f"read-only refusals: {lines}")


# --- 6. a burst of malformed messages ----------------------------------------------------------------------------

INJECT = """
import math, sys, time
import rclpy
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu
from ea_ros.node_support import LOCKSTEP_QOS as PROTOCOL_QOS
rclpy.init()
node = rclpy.create_node("ea_test_injector", start_parameter_services=False)
imu = node.create_publisher(Imu, "/imu", PROTOCOL_QOS)
odom = node.create_publisher(Odometry, "/odom", PROTOCOL_QOS)
print("ready", flush=True)
deadline = time.monotonic() + 60
# /imu: estimator + recorder; /odom: controller + recorder + sim
while imu.get_subscription_count() < 2 or odom.get_subscription_count() < 3:
    assert time.monotonic() < deadline, "graph not found"
    time.sleep(0.01)
for k in range(N):
    stamp = rclpy.time.Time(nanoseconds=(FIRST + k) * 1_000_000).to_msg()
    m = Imu()
    m.header.stamp, m.header.frame_id = stamp, "base_link"
    m.orientation.w = 1.0
    m.orientation_covariance[0] = -1.0  # not provided; gyro provided (valid covariance) but NaN
    m.angular_velocity_covariance[0] = m.angular_velocity_covariance[4] = m.angular_velocity_covariance[8] = 1e-6
    m.linear_acceleration_covariance[0] = -1.0
    m.angular_velocity.x = math.nan
    imu.publish(m)
    o = Odometry()
    o.header.stamp, o.header.frame_id, o.child_frame_id = stamp, "world", "base_link"
    o.pose.pose.orientation = Quaternion(w=0.9, x=0.1, y=0.0, z=0.0)
    odom.publish(o)
ok = imu.wait_for_all_acked(rclpy.duration.Duration(seconds=10)) and \
    odom.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
print("acked" if ok else "not acked", flush=True)
"""


def test_burst_of_malformed_messages_is_dropped_and_counted(tmp_path):
    """The injector is up (rclpy imported, publishers created) before the graph starts, so that its burst,
    sent as soon as the nodes' subscriptions match, lands while they run (not after a node's final line)."""
    domain, n, first, duration = 232, 50, 300, 1.0
    code = INJECT.replace("range(N)", f"range({n})").replace("FIRST + k", f"{first} + k")
    injector = subprocess.Popen([sys.executable, "-c", code], env=_env(domain), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        assert injector.stdout.readline().strip() == "ready"
        bag = fly(flight_config("paper_text"), duration, "graph", tmp_path / "run", domain_id=domain).recording
        stdout, stderr = injector.communicate(timeout=60)
    finally:
        if injector.poll() is None:
            injector.kill()
            injector.communicate()
    assert stdout.strip() == "acked", stderr
    steps = round(duration / 0.001)
    counts = topic_message_counts(bag)
    # the recorder records the injected messages too: steps + injected; every other topic exact
    assert counts["/imu"] == steps + n and counts["/odom"] == steps + n
    for topic in PER_STEP:
        if topic != "/odom":
            assert counts[topic] == steps, topic
    assert counts["/position"] == steps // 100 and counts["/sim/step"] == 1
    valid_imu = valid_odom = 0
    for topic, _ty, _t, m in read_bag(bag):
        if topic == "/imu" and math_finite(m.angular_velocity.x):
            valid_imu += 1
        elif topic == "/odom" and abs(sum(v * v for v in (m.pose.pose.orientation.w, m.pose.pose.orientation.x,
                                                              m.pose.pose.orientation.y,
                                                              m.pose.pose.orientation.z)) - 1.0) < 1e-6:
            valid_odom += 1
    assert valid_imu == steps and valid_odom == steps
    final = {}
    for topic, _ty, _t, m in read_bag(bag):
        if topic == "/rosout" and "messages:" in m.msg:
            final[m.name] = m.msg
    assert re.search(rf"imu ok={steps} dropped={n} \(angular_velocity\.x={n}\)", final["ea_estimator"]), final
    assert re.search(rf"odom ok={steps} dropped={n} \(pose\.pose\.orientation={n}\)", final["ea_controller"]), final
    print(f"malformed burst: counts {counts}; estimator: {final['ea_estimator']}; controller: {final['ea_controller']}")


def math_finite(x: float) -> bool:
    import math

    return math.isfinite(x)
