"""Faults through the node graph (real processes, ROS_DOMAIN_ID 213): graph ≡ core under faults,
late samples keep their stamps, and score_bag lists the fault windows with their RMSEs."""

from __future__ import annotations

import numpy as np
import pytest
from ea_analysis.recording import load_recording
from ea_analysis.scoring import score_recording
from ea_bag import read_bag, topic_message_counts
from ea_bringup.closed_loop import run_closed_loop
from ea_bringup.flight import fly, with_duration
from ea_flight.flight_config import flight_config
from ea_model.faults import fault_windows

DURATION = 0.6
FAULTS = "position_outage:0.2-0.4, sensor_delay:0.4-0.5:0.05:position, position_outlier:0.5-0.6:30"


def test_graph_with_faults_matches_core_and_scores_windows(tmp_path):
    overrides = {"sim.faults": FAULTS, "controller.mode": "ea"}
    config = with_duration(flight_config("paper_text", overrides), DURATION)
    bag = fly(config, DURATION, "graph", tmp_path / "run", domain_id=213).recording
    steps = config.steps()
    core = run_closed_loop(config)
    assert core.counters["position"] == {"accepted": 2, "rejected": 1, "stale": 1}

    counts = topic_message_counts(bag)
    for topic in ("/clock", "/sim/ground_truth", "/odom", "/reference", "/cmd", "/imu"):
        assert counts[topic] == steps, topic
    assert counts["/position"] == 4  # fixes at 0, 0.1, 0.4 (delivered at 0.45), 0.5; 0.2 and 0.3 dropped
    stamps = [t.sec + t.nanosec * 1e-9 for topic, _ty, _t, m in read_bag(bag) if topic == "/position"
              for t in [m.header.stamp]]
    assert stamps == pytest.approx([0.0, 0.1, 0.4, 0.5])

    graph = load_recording(bag)
    for name in ("x_true", "odometry", "u_cmd", "diagnostics"):
        np.testing.assert_array_equal(getattr(graph, name), getattr(core, name), err_msg=name)

    score = score_recording(tmp_path / "run")
    assert [(f["kind"], f["from_s"], f["to_s"]) for f in score["faults"]] == fault_windows(config.plant.faults)
    assert [f["samples"] for f in score["faults"]] == [200, 100, 100]
    err = np.linalg.norm(core.x_true[:, 0:3] - core.x_hat[:, 0:3], axis=1)
    inside = (core.time >= 0.2 - 1e-9) & (core.time < 0.4 - 1e-9)
    assert score["faults"][0]["est_pos_rmse_m"] == pytest.approx(float(np.sqrt(np.mean(err[inside] ** 2))), abs=1e-9)
    assert score["outside_faults"]["samples"] == 200
    assert all(f["trk_pos_rmse_m"] is not None for f in score["faults"])
