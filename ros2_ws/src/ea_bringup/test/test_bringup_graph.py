"""The lockstep node graph through real processes: counts, graph ≡ ROS-free core, failure naming.

Each test uses its own ROS_DOMAIN_ID (120-129) and LOCALHOST discovery; every child is stopped by
PID (run_graph guarantees it even on failure).
"""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from ea_analysis.recording import load_recording
from ea_bag import read_bag_once, topic_message_counts
from ea_bringup.closed_loop import run_closed_loop
from ea_bringup.flight import fly, with_duration
from ea_bringup.graph import GraphError, run_graph
from ea_flight.flight_config import config_from_params_text, flight_config
from ea_ros.protocol import decode_manifest
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

DURATION = 0.3
PER_STEP = ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/odom", "/reference", "/cmd",
            "/controller/diagnostics")
ARRAYS = ("step", "x_true", "odometry", "setpoint", "u_cmd", "u_act", "diagnostics")


def _fly(tmp_path, preset, overrides, domain_id, duration=DURATION):
    config = flight_config(preset, overrides)
    start = time.monotonic()
    result = fly(config, duration, "graph", tmp_path / "run", domain_id=domain_id)
    return result.recording, with_duration(config, duration), time.monotonic() - start


def _check_against_core(bag, config) -> float:
    """Every array of the bag's flight record equals the ROS-free loop's, exactly."""
    core = run_closed_loop(config)
    graph = load_recording(bag)
    assert not core.stopped_reason and len(core) == -(-config.steps() // config.controller.period_steps)
    diff = 0.0
    for name in ARRAYS:
        a, b = getattr(core, name), getattr(graph, name)
        assert a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
        diff = max(diff, float(np.max(np.abs(a - b))) if a.size else 0.0)
    return diff


def _check_rosbags(bag, expected_counts):
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for topic, n in expected_counts.items():
            assert counts[topic] == n, topic
        for conn, _t, raw in reader.messages():
            if conn.topic == "/odom":
                msg = typestore.deserialize_cdr(raw, conn.msgtype)
                assert msg.header.frame_id == "world" and msg.child_frame_id == "base_link"
                break


def test_graph_paper_text_baseline(tmp_path):
    bag, config, wall = _fly(tmp_path, "paper_text", {"controller.mode": "baseline"}, 120)
    steps = config.steps()
    counts = topic_message_counts(bag)
    for topic in PER_STEP:
        assert counts[topic] == steps, topic
    assert counts["/imu"] == steps
    assert counts["/position"] == steps // 100  # 10 Hz
    assert counts["/velocity"] == 0
    assert counts["/sim/step"] == 1  # the done manifest only
    # nodes declare their parameters once the recorder listens; /rosout is read TRANSIENT_LOCAL
    assert counts["/parameter_events"] >= 100
    assert counts["/rosout"] >= 5  # every node's start and "done" lines
    diff = _check_against_core(bag, config)
    _check_rosbags(bag, {t: steps for t in PER_STEP})
    # the bag's timeline is the simulation clock: its duration is the simulated duration (log time = stamp)
    contents = read_bag_once(bag, ("/odom",))
    log_times = [log for log, _publish, _payload in contents.messages["/odom"]]
    assert log_times == [k * 1_000_000 for k in range(steps)]
    print(f"paper_text baseline: {steps} steps, graph-core max diff {diff:.3g}, {wall:.1f} s wall")


def test_graph_paper_code_ea(tmp_path):
    """EA mode with the full-state sensing of paper_code: /velocity every step, no accelerometer."""
    bag, config, _ = _fly(tmp_path, "paper_code", {"controller.mode": "ea"}, 121)
    steps = config.steps()
    counts = topic_message_counts(bag)
    for topic in (*PER_STEP, "/imu", "/position", "/velocity"):
        assert counts[topic] == steps, topic
    _check_against_core(bag, config)
    assert load_recording(bag).ea_active.all()


@pytest.mark.parametrize(("preset", "mode", "domain_id"), [("paper_text", "ea", 124), ("paper_code", "baseline", 125)])
def test_graph_other_preset_mode_pairs(tmp_path, preset, mode, domain_id):
    """The remaining preset x mode pairs fly through the real processes and equal the core."""
    bag, config, _ = _fly(tmp_path, preset, {"controller.mode": mode}, domain_id)
    counts = topic_message_counts(bag)
    for topic in PER_STEP:
        assert counts[topic] == config.steps(), topic
    _check_against_core(bag, config)


def test_control_period_graph_equals_core(tmp_path):
    """controller.period_steps = estimator.period_steps = 5: the graph exchanges one odom/cmd per 5 physics steps
    and still flies the ROS-free loop exactly; the sim's topics keep one message per physics step."""
    overrides = {"controller.period_steps": 5, "estimator.period_steps": 5, "controller.mode": "ea"}
    bag, config, _ = _fly(tmp_path, "paper_text", overrides, 126)
    counts = topic_message_counts(bag)
    steps = config.steps()
    for topic in ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/imu"):
        assert counts[topic] == steps, topic
    for topic in ("/odom", "/reference", "/cmd", "/controller/diagnostics"):
        assert counts[topic] == steps // 5, topic
    _check_against_core(bag, config)


def test_killed_child_is_named(tmp_path):
    """SIGKILL the controller mid-flight: run_graph raises naming it, and leaves no process behind."""
    started = {}

    def kill_controller(procs):
        started.update(procs)

        def later():
            time.sleep(3.0)
            os.kill(procs["controller"].pid, signal.SIGKILL)

        threading.Thread(target=later, daemon=True).start()

    config = with_duration(flight_config("paper_text"), 60.0)
    with pytest.raises(GraphError) as info:
        run_graph(config, tmp_path / "run", 122, on_started=kill_controller)
    assert info.value.node == "controller"
    assert info.value.returncode == -signal.SIGKILL
    assert "controller" in str(info.value)
    assert all(p.poll() is not None for p in started.values())


def test_params_file_round_trip(tmp_path):
    """The params file the nodes read resolves to the same configuration."""
    from ea_flight.flight_config import params_file_text
    from ea_model.config import load_params_file

    config = flight_config("paper_text", {"controller.mode": "ea", "reference.amplitude": [4, 2, 1]})
    text = params_file_text(config)
    again = config_from_params_text(text, "round trip")
    assert again.to_flat() == config.to_flat()
    path = tmp_path / "params.yaml"
    path.write_text(text)
    assert load_params_file(path)["reference.amplitude"] == [4.0, 2.0, 1.0]


def test_divergence_stops_like_the_core(tmp_path):
    """A tiny divergence bound stops the graph at the same step as the ROS-free loop, cleanly."""
    overrides = {"sim.divergence_bound_m": 0.084}
    config = with_duration(flight_config("paper_text", overrides), DURATION)
    core = run_closed_loop(config)
    assert core.stopped_reason
    bag, _config, _wall = _fly(tmp_path, "paper_text", overrides, 123)
    counts = topic_message_counts(bag)
    assert counts["/odom"] == counts["/cmd"] == len(core) < config.steps()
    contents = read_bag_once(bag, ("/sim/step",))
    manifest = decode_manifest(contents.messages["/sim/step"][-1][2])
    assert manifest is not None and manifest.reason == core.stopped_reason
    assert load_recording(bag).stopped_reason == core.stopped_reason


def test_floor_mode_flies_every_message(tmp_path):
    """bench.py's floor: the same processes, topics and waits with fixed (valid) payloads; nothing dropped."""
    config = flight_config("paper_text")
    result = fly(config, DURATION, "graph", tmp_path / "floor", domain_id=129, floor=True)
    counts = topic_message_counts(result.recording)
    steps = round(DURATION / config.settings.dt)
    assert {t: counts[t] for t in PER_STEP} == dict.fromkeys(PER_STEP, steps)
    assert counts["/imu"] == steps and counts["/position"] == steps // 100 and counts["/sim/step"] == 1
    for log in (tmp_path / "floor" / "logs").glob("*.log"):
        assert "[WARN]" not in log.read_text(), log.name  # every payload passes the receivers' validation
