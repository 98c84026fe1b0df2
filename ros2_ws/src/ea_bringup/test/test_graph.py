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
from ea_bringup.bag import read_bag, topic_message_counts
from ea_bringup.closed_loop import run_closed_loop, summarize
from ea_bringup.graph import GraphError, run_graph, write_params_file
from ea_bringup.graph_record import bag_arrays, record_from_bag
from ea_bringup.loop_config import flight_config
from ea_model.config import load_params_file
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

DURATION = 0.3
PER_STEP = ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/odom", "/reference", "/cmd",
            "/controller/diagnostics")


def _fly(tmp_path, preset, overrides, domain_id):
    start = time.monotonic()
    bag = run_graph(preset, overrides, DURATION, tmp_path / "run", domain_id)
    wall = time.monotonic() - start
    config = flight_config(preset, {**overrides, "sim.duration_s": DURATION})
    return bag, config, wall


def _check_against_core(bag, config):
    steps = round(DURATION / config.settings.dt)
    core = run_closed_loop(config, DURATION)
    assert not core.stopped_reason and len(core.time) == steps
    data = bag_arrays(bag, ("/sim/ground_truth", "/odom", "/cmd"))
    stamps = sorted(data["/odom"])
    assert stamps == [k * round(config.settings.dt * 1e9) for k in range(steps)]
    x_true = np.array([data["/sim/ground_truth"][s][0] for s in stamps])
    x_hat = np.array([data["/odom"][s][0] for s in stamps])
    u_cmd = np.array([data["/cmd"][s] for s in stamps])
    diff = max(np.abs(x_true - core.x_true).max(), np.abs(x_hat - core.x_hat).max(), np.abs(u_cmd - core.u_cmd).max())
    assert diff <= 1e-9
    record = record_from_bag(bag, config)
    np.testing.assert_allclose(record.reference12, core.reference12, atol=1e-9, rtol=0)
    got, want = summarize(record), summarize(core)
    for key in ("est_pos_rmse_m", "trk_pos_rmse_m", "trk_yaw_rmse_deg", "saturation_fraction"):
        assert got[key] == pytest.approx(want[key], abs=1e-9), key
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
    steps = round(DURATION / config.settings.dt)
    counts = topic_message_counts(bag)
    for topic in PER_STEP:
        assert counts[topic] == steps, topic
    assert counts["/imu"] == steps
    assert counts["/position"] == steps // 100  # 10 Hz
    assert counts["/velocity"] == 0
    assert counts["/sim/step"] == steps + 1
    # nodes declare their parameters once the recorder listens; /rosout is read TRANSIENT_LOCAL
    assert counts["/parameter_events"] >= 100
    assert counts["/rosout"] >= 5  # every node's start and "done" lines
    diff = _check_against_core(bag, config)
    _check_rosbags(bag, {t: steps for t in PER_STEP})
    print(f"paper_text baseline: {steps} steps, graph-core max diff {diff:.3g}, {wall:.1f} s wall")


def test_graph_paper_code_ea(tmp_path):
    """EA mode with the full-state sensing of paper_code: /velocity every step, no accelerometer."""
    bag, config, _ = _fly(tmp_path, "paper_code", {"controller.mode": "ea"}, 121)
    steps = round(DURATION / config.settings.dt)
    counts = topic_message_counts(bag)
    for topic in (*PER_STEP, "/imu", "/position", "/velocity"):
        assert counts[topic] == steps, topic
    _check_against_core(bag, config)
    diagnostics = bag_arrays(bag, ("/controller/diagnostics",))["/controller/diagnostics"]
    assert {d["mode"] for d in diagnostics.values()} == {"ea"}


@pytest.mark.parametrize(("preset", "mode", "domain_id"), [("paper_text", "ea", 124), ("paper_code", "baseline", 125)])
def test_graph_other_preset_mode_pairs(tmp_path, preset, mode, domain_id):
    """The remaining preset x mode pairs fly through the real processes and equal the core."""
    bag, config, _ = _fly(tmp_path, preset, {"controller.mode": mode}, domain_id)
    steps = round(DURATION / config.settings.dt)
    counts = topic_message_counts(bag)
    for topic in PER_STEP:
        assert counts[topic] == steps, topic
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

    with pytest.raises(GraphError) as info:
        run_graph("paper_text", {}, 30.0, tmp_path / "run", 122, on_started=kill_controller)
    assert info.value.node == "controller"
    assert info.value.returncode == -signal.SIGKILL
    assert "controller" in str(info.value)
    assert all(p.poll() is not None for p in started.values())


def test_params_file_round_trip(tmp_path):
    """The params file the nodes read resolves to the same configuration as flight_config."""
    config = flight_config("paper_text", {"controller.mode": "ea", "reference.amplitude": [4, 2, 1]})
    path = write_params_file(tmp_path / "params.yaml", config.params)
    again = flight_config(str(path))
    assert again.vehicle == config.vehicle and again.controller == config.controller
    assert again.reference == config.reference and again.sensors == config.sensors
    assert load_params_file(path)["reference.amplitude"] == [4.0, 2.0, 1.0]


def test_divergence_stops_like_the_core(tmp_path):
    """A tiny divergence bound stops the graph at the same step as the ROS-free loop, cleanly."""
    overrides = {"sim.divergence_bound_m": 0.084}  # the core stops at step 93
    config = flight_config("paper_text", {**overrides, "sim.duration_s": DURATION})
    core = run_closed_loop(config, DURATION)
    assert core.stopped_reason
    bag = run_graph("paper_text", overrides, DURATION, tmp_path / "run", 123)
    counts = topic_message_counts(bag)
    assert counts["/odom"] == counts["/cmd"] == len(core.time) < round(DURATION / config.settings.dt)
    final = [m for topic, _t, _l, m in read_bag(bag) if topic == "/sim/step"][-1]
    values = {kv.key: kv.value for kv in final.status[0].values}
    assert values["done"] == "true" and values["reason"] == core.stopped_reason


def test_real_time_holds_late_commands_and_counts_them(tmp_path):
    """--real-time paces the sim to the wall clock; a command that misses its step is held (ZOH)."""
    bag = run_graph("paper_text", {}, DURATION, tmp_path / "run", 126, real_time=True)
    log = (tmp_path / "run" / "logs" / "sim.log").read_text()
    late = int(log.split("late steps ")[1].split(" of ")[0])
    steps = round(DURATION / 0.001)
    assert 0 <= late <= steps
    counts = topic_message_counts(bag)
    for topic in PER_STEP:  # nothing recorded is lost, even when the graph cannot keep up
        assert counts[topic] == steps, topic
