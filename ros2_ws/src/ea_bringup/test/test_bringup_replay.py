"""Replay of a recorded graph flight (scripts/replay.py, ea_bringup.replay_node) and the delivered wrench.

One 0.3 s graph flight (ROS_DOMAIN_ID 183) is shared by the tests of this module; each replay runs
estimator, recorder and replay without the plant (ROS_DOMAIN_ID 184 and 187); a flight with late
samples (sensor_delay faults) and its replay use 188 and 189. LOCALHOST discovery throughout.
Payloads and stamps are read back with rclpy's deserializer and mcap-ros2-support, not with the
stack's own codec.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from ea_bag import read_bag, read_bag_once, topic_message_counts
from ea_bringup.closed_loop import run_closed_loop
from ea_bringup.flight import fly
from ea_bringup.replay import ReplayError, replay_config, replay_topics
from ea_flight.flight_config import FlightConfig, flight_config
from ea_model.config import ConfigError
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message

DURATION = 0.3
PRESET, OVERRIDES = "paper_text", {"controller.mode": "ea"}
ROOT = Path(__file__).resolve().parents[4]
FLIGHT_DOMAIN, REPLAY_DOMAIN, PARTIAL_DOMAIN, LATE_FLIGHT_DOMAIN, LATE_REPLAY_DOMAIN = 183, 184, 187, 188, 189
#: late samples of every kind: the gyro/accelerometer part and the attitude part of /imu with different
#: delays (then they travel as separate messages), and every position fix
LATE_FAULTS = ("sensor_delay:0.05-0.15:0.003:imu, sensor_delay:0.1-0.2:0.005:attitude, "
               "sensor_delay:0.0-0.25:0.02:position")


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FlightConfig]:
    out = tmp_path_factory.mktemp("recorded") / "run"
    result = fly(flight_config(PRESET, OVERRIDES), DURATION, "graph", out, domain_id=FLIGHT_DOMAIN)
    assert result.recording is not None
    return result.recording, result.config


def _replay(run_dir: Path, out: Path, domain_id: int, *topics: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain_id),
               EA_BOOTSTRAPPED="1")
    command = [sys.executable, str(ROOT / "scripts" / "replay.py"), str(run_dir), "--domain-id", str(domain_id),
               "--out", str(out)]
    if topics:
        command += ["--topics", *topics]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)


def _odom(bag: Path) -> dict[int, tuple[bytes, Odometry]]:
    """stamp [ns] -> (payload, rclpy message) of every /odom message."""
    out = {}
    for _log, _pub, payload in read_bag_once(bag, ("/odom",)).messages["/odom"]:
        msg = deserialize_message(payload, Odometry)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert stamp not in out, f"two /odom messages stamped {stamp}"
        out[stamp] = (payload, msg)
    return out


def _odom_array(msg: Odometry) -> np.ndarray:
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    return np.r_[p.x, p.y, p.z, q.x, q.y, q.z, q.w, msg.pose.covariance, v.x, v.y, v.z, w.x, w.y, w.z,
                 msg.twist.covariance]


def test_applied_wrench_equals_core_u_act(flight: tuple[Path, FlightConfig]) -> None:
    """/sim/applied_wrench (decoded by mcap-ros2-support) is the wrench the ROS-free loop's rotors deliver."""
    bag, config = flight
    steps = config.steps()
    assert topic_message_counts(bag)["/sim/applied_wrench"] == steps
    rows = {}
    for _topic, _type, _log, msg in read_bag(bag, topics=["/sim/applied_wrench"]):
        assert msg.header.frame_id == "base_link"
        assert (msg.wrench.force.x, msg.wrench.force.y) == (0.0, 0.0)
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        rows[stamp] = (msg.wrench.force.z, msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z)
    step_ns = round(config.settings.dt * 1e9)
    assert sorted(rows) == [k * step_ns for k in range(steps)]
    applied = np.array([rows[k * step_ns] for k in range(steps)])
    core = run_closed_loop(config, DURATION)
    assert core.u_act.shape == applied.shape == (steps, 4)
    assert np.all(np.isfinite(applied))
    np.testing.assert_array_equal(applied, core.u_act)  # the graph flies the ROS-free loop exactly


def test_replay_of_all_topics_is_bit_identical(flight: tuple[Path, FlightConfig], tmp_path: Path) -> None:
    bag, config = flight
    steps = config.steps()
    result = _replay(bag.parent, tmp_path / "replay", REPLAY_DOMAIN)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"/odom steps compared {steps}  max |recorded - re-estimated| 0  bit-identical payloads {steps}/{steps}" \
        in result.stdout
    new_bag = tmp_path / "replay" / "bag"
    counts = topic_message_counts(new_bag)
    recorded_counts = topic_message_counts(bag)
    assert counts["/odom"] == counts["/cmd"] == counts["/clock"] == counts["/imu"] == steps
    assert counts["/position"] == recorded_counts["/position"] == steps // 100  # 10 Hz fixes
    assert counts["/sim/step"] == 1
    assert counts["/sim/ground_truth"] == counts["/reference"] == counts["/controller/diagnostics"] == 0  # no plant
    recorded, replayed = _odom(bag), _odom(new_bag)
    assert sorted(recorded) == sorted(replayed) and len(recorded) == steps
    assert all(recorded[s][0] == replayed[s][0] for s in recorded)  # every payload, byte for byte
    for topic in ("/imu", "/position", "/cmd", "/clock"):  # the replay republished the recorded bytes
        sent = [m[2] for m in read_bag_once(new_bag, (topic,)).messages[topic]]
        assert sorted(sent) == sorted(m[2] for m in read_bag_once(bag, (topic,)).messages[topic]), topic


def test_replay_without_position(flight: tuple[Path, FlightConfig], tmp_path: Path) -> None:
    """Without the position fixes the estimator dead-reckons on imu: another, finite estimate whose
    position uncertainty ends larger than with the fixes."""
    bag, config = flight
    steps = config.steps()
    result = _replay(bag.parent, tmp_path / "partial", PARTIAL_DOMAIN, "/imu", "velocity", "cmd")
    assert result.returncode == 0, result.stdout + result.stderr
    new_bag = tmp_path / "partial" / "bag"
    counts = topic_message_counts(new_bag)
    assert counts["/odom"] == steps and counts["/position"] == 0 and counts["/imu"] == steps
    params = yaml.safe_load((tmp_path / "partial" / "params.yaml").read_text())["/**"]["ros__parameters"]
    assert params["sensors"]["position"]["enabled"] is False and params["sensors"]["imu"]["gyro_enabled"] is True
    recorded, replayed = _odom(bag), _odom(new_bag)
    assert sorted(recorded) == sorted(replayed)
    with_fixes = np.array([_odom_array(recorded[s][1]) for s in sorted(recorded)])
    without = np.array([_odom_array(replayed[s][1]) for s in sorted(replayed)])
    assert np.all(np.isfinite(without))
    assert np.abs(without - with_fixes).max() > 0 and sum(recorded[s][0] == replayed[s][0] for s in recorded) < steps
    position_variance = slice(7, 43, 7)  # pose covariance diagonal: x, y, z, then attitude
    assert np.all(without[-1, position_variance][:3] > with_fixes[-1, position_variance][:3])
    assert f"/odom steps compared {steps}" in result.stdout


def test_replay_with_late_samples_is_bit_identical(tmp_path: Path) -> None:
    """Late samples are republished at the step the sim delivered them (stamp + delay), so the estimator
    counts the same ones stale and gives the same estimate."""
    config = flight_config(PRESET, {**OVERRIDES, "sim.faults": LATE_FAULTS})
    result = fly(config, DURATION, "graph", tmp_path / "late", domain_id=LATE_FLIGHT_DOMAIN)
    assert result.recording is not None
    steps = result.config.steps()
    replay = _replay(tmp_path / "late", tmp_path / "late_replay", LATE_REPLAY_DOMAIN)
    assert replay.returncode == 0, replay.stdout + replay.stderr
    assert f"bit-identical payloads {steps}/{steps}" in replay.stdout
    recorded_counts = topic_message_counts(result.recording)
    counts = topic_message_counts(tmp_path / "late_replay" / "bag")
    assert counts["/imu"] == recorded_counts["/imu"] > steps  # split imu messages while the delays differ
    assert counts["/position"] == recorded_counts["/position"]
    stale = [line for line in (tmp_path / "late" / "logs" / "estimator.log").read_text().splitlines() if "done" in line]
    stale_replayed = [line for line in (tmp_path / "late_replay" / "logs" / "estimator.log").read_text().splitlines()
                      if "done" in line]
    assert stale and stale[-1].split("]: ", 1)[1] == stale_replayed[-1].split("]: ", 1)[1]  # same gate counts


def test_topic_names_and_left_out_sensors(flight: tuple[Path, FlightConfig]) -> None:
    """ROS-free: topic names with or without the slash; leaving /imu out disables gyro, accelerometer and
    AHRS attitude; overrides that change the recorded samples are refused."""
    _bag, config = flight
    assert replay_topics(["/cmd", "imu", "/position"]) == ("imu", "position", "cmd")
    with pytest.raises(ReplayError, match="/cmd must be replayed"):
        replay_topics(["/imu"])
    with pytest.raises(ReplayError, match=r"cannot replay \['/odom'\]"):
        replay_topics(["/odom", "/cmd"])
    without_imu = replay_config(config, ("position", "cmd"))
    sensors = without_imu.sensors
    assert not (sensors.imu.gyro_enabled or sensors.imu.accel_enabled or sensors.attitude.enabled)
    assert sensors.position.enabled and without_imu.estimator == config.estimator
    tuned = replay_config(config, ("imu", "position", "cmd"), ["estimator.gating_enabled:=false"])
    assert tuned.estimator.gating_enabled is False and tuned.sensors == config.sensors
    with pytest.raises(ReplayError, match="change which position samples"):
        replay_config(config, ("imu", "position", "cmd"), ["sensors.position.rate_hz:=20.0"])
    with pytest.raises(ReplayError, match="cannot change dt"):
        replay_config(config, ("imu", "cmd"), ["dt:=0.002"])


def test_replay_config_refuses_unknown_and_node_prefixed_names() -> None:
    """ROS-free: an unknown override names the nearest schema names; a node prefix is refused with the reason."""
    config = flight_config(PRESET, OVERRIDES)
    with pytest.raises(ConfigError, match=r"unknown parameter 'estimator\.gate_probabilty'.*did you mean "
                                          r"'estimator\.gate_probability'"):
        replay_config(config, ("imu", "cmd"), ["estimator.gate_probabilty:=0.99"])
    with pytest.raises(ConfigError, match=r"node prefix \('ea_estimator\.'\) is not allowed.*shared by every node"
                                          r".*set 'estimator\.gating_enabled'"):
        replay_config(config, ("imu", "cmd"), ["ea_estimator.estimator.gating_enabled:=false"])


@pytest.mark.parametrize("flag", ["-p", "--set"])
def test_replay_py_refuses_an_unknown_parameter_with_exit_2(flight: tuple[Path, FlightConfig], tmp_path: Path,
                                                            flag: str) -> None:
    """scripts/replay.py -p (like run.py; --set is its alias): an unknown name is refused before any node
    starts, exit 2, naming the key and the nearest valid names; nothing is written."""
    bag, _ = flight
    out = tmp_path / "refused"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(REPLAY_DOMAIN),
               EA_BOOTSTRAPPED="1")
    result = subprocess.run([sys.executable, str(ROOT / "scripts" / "replay.py"), str(bag.parent), "--domain-id",
                             str(REPLAY_DOMAIN), "--out", str(out), flag, "estimator.gate_probabilty:=0.99"],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "Traceback" not in result.stderr
    assert "unknown parameter 'estimator.gate_probabilty'" in result.stderr
    assert "did you mean 'estimator.gate_probability'" in result.stderr
    assert not out.exists()
