"""Replay of a recorded graph run (scripts/replay.py) and the delivered wrench /sim/applied_wrench.

One 0.3 s flight (ROS_DOMAIN_ID 190) is shared by the tests of this module; the replay runs the
estimator and the recorder without the plant on ROS_DOMAIN_ID 191. LOCALHOST discovery throughout.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ea_bringup.bag import read_bag, topic_message_counts
from ea_bringup.closed_loop import run_closed_loop
from ea_bringup.graph import run_graph
from ea_bringup.graph_record import odom_difference, record_from_bag
from ea_bringup.loop_config import flight_config

DURATION = 0.3
PRESET, OVERRIDES = "paper_text", {"controller.mode": "ea"}
ROOT = Path(__file__).resolve().parents[4]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("recorded") / "run"
    bag = run_graph(PRESET, OVERRIDES, DURATION, out, 190)
    config = flight_config(PRESET, {**OVERRIDES, "sim.duration_s": DURATION})
    return out, bag, config


def test_applied_wrench_equals_core_u_act(flight):
    _out, bag, config = flight
    steps = round(DURATION / config.settings.dt)
    assert topic_message_counts(bag)["/sim/applied_wrench"] == steps
    frames = {m.header.frame_id for topic, _t, _l, m in read_bag(bag) if topic == "/sim/applied_wrench"}
    assert frames == {"base_link"}
    record = record_from_bag(bag, config)
    core = run_closed_loop(config, DURATION)
    assert record.u_act.shape == core.u_act.shape == (steps, 4)
    assert np.all(np.isfinite(record.u_act))
    np.testing.assert_allclose(record.u_act, core.u_act, atol=1e-12, rtol=0)


def test_replay_reproduces_odom(flight, tmp_path):
    out, bag, config = flight
    steps = round(DURATION / config.settings.dt)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="191")
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay.py"), str(out), "--domain-id", "191",
                             "--out", str(tmp_path / "replay")], env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"bit-identical payloads {steps}/{steps}" in result.stdout
    new_bag = tmp_path / "replay" / "bag"
    counts = topic_message_counts(new_bag)
    assert counts["/odom"] == counts["/cmd"] == counts["/clock"] == counts["/imu"] == steps
    assert counts["/sim/step"] == steps + 1
    assert counts["/sim/ground_truth"] == counts["/reference"] == 0  # no plant, no reference in the replay
    diff = odom_difference(bag, new_bag)
    assert diff["steps"] == steps and not diff["only_recorded"] and not diff["only_replayed"]
    assert diff["max_abs_diff"] == 0.0
    assert diff["identical_payloads"] == steps
