"""Scoring a bag (ea_bringup.scoring, scripts/score.py) and the in-flight mode switch (scripts/set_mode.py).

Graph tests use their own ROS_DOMAIN_ID (160, 161) and LOCALHOST discovery; run_graph stops every
child by PID. The unit tests of the segment split run on a synthetic FlightRecord.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from ea_bringup.bag import read_bag
from ea_bringup.closed_loop import FlightRecord, run_closed_loop, summarize
from ea_bringup.graph import run_graph
from ea_bringup.graph_record import bag_arrays
from ea_bringup.loop_config import flight_config
from ea_bringup.scoring import ScoreError, max_load_factor, mode_segments, score_bag, segment_scores, slice_record

SCRIPTS = Path(__file__).resolve().parents[4] / "scripts"
REQUIRED = ("bag", "preset", "seed", "mode", "period_s", "mean_speed_mps", "max_speed_mps", "duration_s", "samples",
            "est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg", "perceived_trk_pos_rmse_m",
            "saturation_fraction", "max_load_factor", "segments", "message_counts", "stopped")
SEGMENT_KEYS = ("mode", "from_s", "to_s", "est_pos_rmse_m", "trk_pos_rmse_m", "trk_yaw_rmse_deg")
RMSE_KEYS = ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg", "perceived_trk_pos_rmse_m",
             "saturation_fraction")


def _env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               EA_BOOTSTRAPPED="1")
    return env


def _script(name: str, *args: str, domain_id: int = 160, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPTS / name), *args], env=_env(domain_id), capture_output=True,
                          text=True, timeout=timeout)


# --- unit: segments on a synthetic record -----------------------------------------------------------------------


def _synthetic(modes: str, dt: float = 0.01) -> FlightRecord:
    n = len(modes)
    rng = np.random.default_rng(1)
    x = np.zeros((n, 13))
    x[:, 6] = 1.0  # identity quaternion
    x_hat = x.copy()
    x_hat[:, 0:3] += rng.normal(0.0, 0.1, (n, 3))
    ref = np.zeros((n, 12))
    ref[:, 0:3] = rng.normal(0.0, 0.2, (n, 3))
    return FlightRecord(time=np.arange(n) * dt, x_true=x, x_hat=x_hat, covariance_diag=np.zeros((n, 12)),
                        reference12=ref, u_cmd=np.zeros((n, 4)), u_act=np.full((n, 4), np.nan),
                        det_correlation=np.zeros(n), awareness_norm=np.zeros(n),
                        ea_active=np.array([c == "E" for c in modes]),
                        saturated=np.array([i % 4 == 0 for i in range(n)]),
                        nees=np.full(n, np.nan))


def test_mode_segments_split_at_every_change():
    record = _synthetic("BBBEEEEBB")
    assert mode_segments(record) == [("baseline", 0, 3), ("ea", 3, 7), ("baseline", 7, 9)]
    segments = segment_scores(record)
    assert [(s["mode"], s["from_s"], s["to_s"]) for s in segments] == [
        ("baseline", 0.0, 0.03), ("ea", 0.03, pytest.approx(0.07)), ("baseline", pytest.approx(0.07), 0.09)]
    for (_mode, a, b), seg in zip(mode_segments(record), segments, strict=True):
        want = summarize(slice_record(record, slice(a, b)))
        for key in ("est_pos_rmse_m", "trk_pos_rmse_m", "trk_yaw_rmse_deg"):
            assert seg[key] == want[key]
    assert mode_segments(_synthetic("EEEE")) == [("ea", 0, 4)]


def test_segments_respect_skip_and_load_factor_needs_u_act():
    record = _synthetic("BBBBEEEE")
    segments = segment_scores(record, skip_s=0.05)
    assert segments[0]["samples"] == 0 and segments[0]["est_pos_rmse_m"] is None
    assert segments[1]["samples"] == 3
    config = flight_config("paper_text")
    assert max_load_factor(record, config) is None  # u_act NaN (not in the bag yet)
    record.u_act[:] = [config.vehicle.mass * config.vehicle.gravity, 0.0, 0.0, 0.0]
    assert max_load_factor(record, config) == pytest.approx(1.0, abs=1e-3)  # hover thrust at rest, no drag


def test_not_a_bag_is_named(tmp_path):
    with pytest.raises(ScoreError, match=str(tmp_path)):
        score_bag(tmp_path)
    result = _script("score.py", str(tmp_path / "missing"))
    assert result.returncode == 2 and str(tmp_path / "missing") in result.stderr


# --- graph: a short flight scores like the core ------------------------------------------------------------------


def test_score_short_flight_equals_core(tmp_path):
    duration, overrides = 0.5, {"controller.mode": "baseline"}
    run_graph("paper_text", overrides, duration, tmp_path / "run", 160)
    score = score_bag(tmp_path / "run")
    assert score == score_bag(tmp_path / "run" / "bag")
    core = summarize(run_closed_loop(flight_config("paper_text", {**overrides, "sim.duration_s": duration}), duration))
    for key in RMSE_KEYS:
        assert score[key] == pytest.approx(core[key], abs=1e-9), key
    for key in REQUIRED:
        assert key in score, key
    assert score["preset"] == "paper_text" and score["seed"] == 0 and score["mode"] == "baseline"
    assert score["period_s"] == pytest.approx(20.0) and score["samples"] == 500 and score["stopped"] is None
    assert score["max_load_factor"] is None or score["max_load_factor"] > 0.5
    assert [(s["mode"], s["from_s"], s["to_s"]) for s in score["segments"]] == [("baseline", 0.0, 0.5)]
    assert score["message_counts"]["/odom"] == 500
    # the bag names the code that flew it: this checkout's HEAD, as git itself reports it
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parents[4],
                          capture_output=True, text=True, check=True).stdout.strip()
    assert score["git_revision"].split()[0] == head
    json.dumps(score, allow_nan=False)


# --- graph: in-flight switch through set_mode.py -------------------------------------------------------------------


def test_mid_flight_switch_is_scored_as_mixed(tmp_path):
    duration, domain, config_dt = 2.0, 161, 0.001
    out = tmp_path / "run"
    calls: dict[str, subprocess.CompletedProcess] = {}

    def switch_when_flying(_procs):
        def later():
            deadline = time.monotonic() + 30.0
            log = out / "logs" / "sim.log"
            while time.monotonic() < deadline and "all subscribers matched" not in (
                    log.read_text(errors="replace") if log.exists() else ""):
                time.sleep(0.05)
            calls["turbo"] = _script("set_mode.py", "turbo", "--domain-id", str(domain), "--timeout", "10",
                                     domain_id=domain)
            calls["ea"] = _script("set_mode.py", "ea", "--domain-id", str(domain), "--timeout", "10",
                                  domain_id=domain)

        threading.Thread(target=later, daemon=True).start()

    run_graph("paper_text", {"controller.mode": "baseline"}, duration, out, domain, on_started=switch_when_flying)
    turbo, ea = calls["turbo"], calls["ea"]
    assert turbo.returncode != 0 and "baseline" in turbo.stderr and "ea" in turbo.stderr and "turbo" in turbo.stderr
    assert ea.returncode == 0, ea.stderr

    # the bag: per-step diagnostics change mode once; /parameter_events and /rosout show the switch
    diagnostics = bag_arrays(out / "bag", ("/controller/diagnostics",))["/controller/diagnostics"]
    stamps = sorted(diagnostics)
    modes = [diagnostics[s]["mode"] for s in stamps]
    first_ea = modes.index("ea")
    assert first_ea > 0 and set(modes[:first_ea]) == {"baseline"} and set(modes[first_ea:]) == {"ea"}
    switch_s = stamps[first_ea] * 1e-9
    logs = [m.msg for topic, _t, _l, m in read_bag(out / "bag") if topic == "/rosout" and "mode switch" in m.msg]
    assert len(logs) == 1 and f"effective from step {first_ea} " in logs[0]

    result = _script("score.py", str(out), "--json", domain_id=domain)
    assert result.returncode == 0, result.stderr
    (score,) = json.loads(result.stdout)
    assert score["mode"] == "mixed" and score["configured_mode"] == "baseline"
    segments = score["segments"]
    assert [s["mode"] for s in segments] == ["baseline", "ea"]
    for segment in segments:
        assert set(SEGMENT_KEYS) <= set(segment)
    assert segments[0]["from_s"] == 0.0 and segments[1]["to_s"] == pytest.approx(duration)
    assert segments[0]["to_s"] == pytest.approx(switch_s, abs=1e-9) == segments[1]["from_s"]
    assert [e["value"] for e in score["parameter_events"]] == ["ea"]
    # stamped by the node clock (/clock), which may still be one step behind the step it applies to
    assert score["parameter_events"][0]["stamp_s"] == pytest.approx(switch_s, abs=config_dt + 1e-9)

    # the same switch in the ROS-free loop gives the same scores
    config = flight_config("paper_text", {"controller.mode": "baseline", "sim.duration_s": duration})
    core = summarize(run_closed_loop(config, duration, mode_schedule=[(switch_s, "ea")]))
    for key in RMSE_KEYS:
        assert score[key] == pytest.approx(core[key], abs=1e-9), key

    table = _script("score.py", str(out), str(out / "bag"), domain_id=domain)
    assert table.returncode == 0 and "est pos [mm]" in table.stdout and "+0.0 %" in table.stdout


def test_set_mode_without_controller_says_so():
    result = _script("set_mode.py", "ea", "--domain-id", "162", "--timeout", "0.5", domain_id=162)
    assert result.returncode != 0 and "not found" in result.stderr
