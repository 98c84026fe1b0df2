"""Scoring a recording (ea_analysis.scoring, scripts/score.py): segments, fault windows, Σ̄ statistics, warnings,
the bulk decoders against rclpy's serializer, and the same score for the same flight from a bag and a record.

The graph flight uses ROS_DOMAIN_ID 172 (CLI subprocesses 173; pytest-xdist worker k adds 2 k;
``EA_TEST_SCORING_DOMAIN=<id>`` moves the base to <id>) with LOCALHOST discovery; run_graph stops every child
by PID. The unit tests run on synthetic FlightRecords with known errors. Scoring must import neither numba,
scipy nor rclpy (checked in a fresh interpreter).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ea_analysis.recording import (
    ENCODED_KEYS,
    RecordingError,
    decode_controller_diagnostics,
    parameter_changes,
    read_recording,
)
from ea_analysis.scoring import (
    RECORDING_FIELDS,
    RECORDING_SPECIFIC_FIELDS,
    DiagnosticsScores,
    ScoreError,
    ScoreRow,
    diagnostics_scores,
    mode_segments,
    score_record,
    score_recording,
)
from ea_bag.codec import encode_diagnostics
from ea_bringup.flight import fly
from ea_controller.diagnostics import (
    D_DET_CORRELATION,
    D_EA,
    D_EA_CHANGE,
    D_RHO_VV_MAX,
    D_RHO_VV_MEAN,
    D_RHO_VW_MAX,
    D_RHO_VW_MEAN,
    D_RHO_WW_MAX,
    D_RHO_WW_MEAN,
    D_SATURATED,
    D_THRUST_CAPPED,
    DIAGNOSTICS_SIZE,
    encode_controller_diagnostics,
)
from ea_flight.flight_config import flight_config, params_file_text
from ea_flight.record import FlightRecord
from ea_model.state import state_to_odometry_into

ROOT = Path(__file__).resolve().parents[4]
SCRIPTS = ROOT / "scripts"
# one pair of ids per pytest-xdist worker: each worker that runs a graph test flies the module's fixture itself
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or "0")
GRAPH_DOMAIN = int(os.environ.get("EA_TEST_SCORING_DOMAIN", "172")) + 2 * _WORKER
CLI_DOMAIN = GRAPH_DOMAIN + 1
REQUIRED = ("bag", "preset", "overrides", "seed", "mode", "configured_mode", "reference", "period_s",
            "mean_speed_mps", "max_speed_mps", "skip_s", "duration_s", "samples", "est_pos_rmse_m",
            "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg", "perceived_trk_pos_rmse_m",
            "saturation_fraction", "mean_nees", "max_load_factor", "segments", "mode_switches", "parameter_events",
            "faults", "outside_faults", "message_counts", "stopped", "git_revision",
            # new
            "trk_horizontal_rmse_m", "trk_vertical_rmse_m", "perceived_trk_horizontal_rmse_m",
            "perceived_trk_vertical_rmse_m", "nees_pose_nees_mean", "nees_twist_nees_mean", "nees_pose_in_band",
            "nees_twist_in_band", "sigma_rho_vv_mean", "sigma_rho_vv_max", "sigma_rho_vw_mean", "sigma_rho_vw_max",
            "sigma_rho_ww_mean", "sigma_rho_ww_max", "one_minus_det_sigma_mean", "one_minus_det_sigma_max",
            "ea_change_thrust_rms_n", "ea_change_thrust_max_n", "ea_change_tau_x_rms_nm", "ea_change_tau_z_max_nm",
            "thrust_capped_fraction", "recording", "backend", "schema_version", "late_steps", "max_lag_s",
            "skipped_control_steps", "p99_lag_s", "control_steps", "real_time", "warnings")
SEGMENT_KEYS = ("mode", "from_s", "to_s", "samples", "est_pos_rmse_m", "trk_pos_rmse_m", "trk_yaw_rmse_deg")


def _script(name: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(CLI_DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               EA_BOOTSTRAPPED="1")
    return subprocess.run([sys.executable, str(SCRIPTS / name), *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


# --- synthetic records ------------------------------------------------------------------------------------------


def _synthetic(modes: str, dt: float = 0.01, overrides: dict | None = None, seed: int = 1) -> FlightRecord:
    """Rows at rest with random estimate and reference offsets; per-row mode from ``modes`` (B/E)."""
    n = len(modes)
    rng = np.random.default_rng(seed)
    record = FlightRecord.allocate(n, dt)
    record.step[:] = np.arange(n)
    record.diagnostics[:] = 0.0
    record.diagnostics[:, D_EA] = [c == "E" for c in modes]
    record.diagnostics[::4, D_SATURATED] = 1.0
    x = np.zeros(13)
    x[6] = 1.0
    record.x_true[:] = x
    for i in range(n):
        x_hat = x.copy()
        x_hat[0:3] += rng.normal(0.0, 0.1, 3)
        state_to_odometry_into(x_hat, record.odometry[i])
    record.odometry[:, 7:43] = np.eye(6).ravel() * 0.01
    record.odometry[:, 49:85] = np.eye(6).ravel() * 0.01
    record.setpoint[:] = 0.0
    record.setpoint[:, 0:3] = rng.normal(0.0, 0.2, (n, 3))
    record.setpoint[:, 6] = 1.0  # identity orientation (x, y, z, w)
    record.params_text = params_file_text(flight_config("paper_text", overrides or {}))
    return record


def _position_rmse(a: np.ndarray, b: np.ndarray) -> float:
    return math.sqrt(float(np.mean(np.sum((a - b) ** 2, axis=1))))


def _yaw(quaternion_wxyz: np.ndarray) -> np.ndarray:
    w, x, y, z = quaternion_wxyz.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def test_mode_segments_split_at_every_change() -> None:
    record = _synthetic("BBBEEEEBB")
    assert mode_segments(record) == [("baseline", 0, 3), ("ea", 3, 7), ("baseline", 7, 9)]
    score = score_record(record)
    segments = score["segments"]
    assert score["mode"] == "mixed"
    assert [(s["mode"], s["from_s"], s["to_s"]) for s in segments] == [
        ("baseline", 0.0, 0.03), ("ea", 0.03, pytest.approx(0.07)), ("baseline", pytest.approx(0.07), 0.09)]
    for (_mode, a, b), segment in zip(mode_segments(record), segments, strict=True):
        assert set(SEGMENT_KEYS) <= set(segment)
        assert segment["est_pos_rmse_m"] == pytest.approx(
            _position_rmse(record.x_true[a:b, 0:3], record.odometry[a:b, 0:3]), rel=1e-12)
        assert segment["trk_pos_rmse_m"] == pytest.approx(
            _position_rmse(record.x_true[a:b, 0:3], record.setpoint[a:b, 0:3]), rel=1e-12)
    assert [(m["at_s"], m["from"], m["to"]) for m in score["mode_switches"]] == [
        (0.03, "baseline", "ea"), (pytest.approx(0.07), "ea", "baseline")]
    assert mode_segments(_synthetic("EEEE")) == [("ea", 0, 4)]
    assert score_record(_synthetic("EEEE"))["mode"] == "ea"


def test_segments_respect_skip() -> None:
    record = _synthetic("BBBBEEEE")
    score = score_record(record, skip_s=0.05)
    first, second = score["segments"]
    assert first["samples"] == 0 and first["est_pos_rmse_m"] is None
    assert second["samples"] == 3 and score["samples"] == 3 and score["skip_s"] == 0.05
    assert second["est_pos_rmse_m"] == pytest.approx(
        _position_rmse(record.x_true[5:8, 0:3], record.odometry[5:8, 0:3]), rel=1e-12)
    assert score["saturation_fraction"] == pytest.approx(0.0)  # rows 0 and 4 saturated: both skipped
    assert score_record(record)["saturation_fraction"] == pytest.approx(0.25)


def test_fault_windows_hold_the_errors_inside_them() -> None:
    n = 1000  # 1 s at 1 kHz; estimate 0.1 m off inside the outage [0.2, 0.4), 0.3 m off outside
    record = _synthetic("B" * n, dt=0.001, overrides={"sim.faults": "position_outage:0.2-0.4, noise_scale:0.9-2:2"})
    offsets = np.where((record.time >= 0.2 - 1e-12) & (record.time < 0.4 - 1e-12), 0.1, 0.3)
    record.odometry[:, 0:3] = record.x_true[:, 0:3] + offsets[:, None] * np.array([0.6, 0.0, 0.8])
    score = score_record(record, skip_s=0.1)
    outage, noise = score["faults"]
    assert (outage["kind"], outage["from_s"], outage["to_s"], outage["samples"]) == ("position_outage", 0.2, 0.4, 200)
    assert outage["est_pos_rmse_m"] == pytest.approx(0.1, rel=1e-12)
    assert (noise["kind"], noise["samples"]) == ("noise_scale", 100)  # [0.9, 1.0) of a 1 s flight
    assert noise["est_pos_rmse_m"] == pytest.approx(0.3, rel=1e-12)
    rest = score["outside_faults"]
    assert rest["samples"] == 900 - 200 - 100  # after the 0.1 s skip, outside both windows
    assert rest["est_pos_rmse_m"] == pytest.approx(0.3, rel=1e-12)
    assert score["est_pos_rmse_m"] == pytest.approx(math.sqrt((200 * 0.01 + 700 * 0.09) / 900), rel=1e-12)


def test_sigma_statistics_of_known_diagnostics() -> None:
    diagnostics = np.zeros((4, DIAGNOSTICS_SIZE))
    diagnostics[:, D_RHO_VV_MEAN] = [0.1, 0.3, 0.2, 0.2]
    diagnostics[:, D_RHO_VV_MAX] = [0.2, 0.5, 0.4, 0.3]
    diagnostics[:, D_RHO_VW_MEAN] = [0.0, 0.0, 0.04, 0.0]
    diagnostics[:, D_RHO_VW_MAX] = [0.0, 0.0, 0.09, 0.0]
    diagnostics[:, D_RHO_WW_MEAN] = 0.01
    diagnostics[:, D_RHO_WW_MAX] = 0.02
    diagnostics[:, D_DET_CORRELATION] = [1.0, 0.8, np.nan, 0.9]  # NaN: no valid Σ at that step
    diagnostics[:, D_EA_CHANGE] = [0.3, -0.4, 0.0, 0.0]
    diagnostics[:, D_EA_CHANGE + 3] = [0.0, 0.0, -2e-3, 1e-3]
    diagnostics[:, D_THRUST_CAPPED] = [0.0, 1.0, 0.0, 0.0]
    scores = diagnostics_scores(diagnostics)
    assert scores["sigma_rho_vv_mean"] == pytest.approx(0.2) and scores["sigma_rho_vv_max"] == pytest.approx(0.5)
    assert scores["sigma_rho_vw_mean"] == pytest.approx(0.01) and scores["sigma_rho_vw_max"] == pytest.approx(0.09)
    assert scores["sigma_rho_ww_mean"] == pytest.approx(0.01) and scores["sigma_rho_ww_max"] == pytest.approx(0.02)
    assert scores["one_minus_det_sigma_mean"] == pytest.approx(0.1)  # (0 + 0.2 + 0.1) / 3
    assert scores["one_minus_det_sigma_max"] == pytest.approx(0.2)
    assert scores["ea_change_thrust_rms_n"] == pytest.approx(math.sqrt((0.09 + 0.16) / 4))
    assert scores["ea_change_thrust_max_n"] == pytest.approx(0.4)
    assert scores["ea_change_tau_z_rms_nm"] == pytest.approx(math.sqrt(5e-6 / 4))
    assert scores["ea_change_tau_z_max_nm"] == pytest.approx(2e-3)
    assert scores["ea_change_tau_x_rms_nm"] == 0.0
    assert scores["thrust_capped_fraction"] == pytest.approx(0.25)
    assert diagnostics_scores(np.full((2, DIAGNOSTICS_SIZE), np.nan))["sigma_rho_vv_mean"] is None  # JSON null
    assert tuple(scores) == tuple(DiagnosticsScores.__annotations__)


def test_warnings_extras_and_json() -> None:
    record = _synthetic("EEEE")
    record.stopped_reason = "diverged at t = 0.030 s"
    score = score_record(record, extras={"late_steps": 12, "control_steps": 20000, "max_lag_s": 0.0034,
                                         "skipped_control_steps": 5, "p99_lag_s": 0.0011,
                                         "real_time": True, "backend": "graph"})
    assert score["warnings"] == ["flight stopped early: diverged at t = 0.030 s",
                                 "real time: 12 of 20000 control steps late (0.06 %), 5 skipped, command latency "
                                 "p99 1.1 ms, largest 3.4 ms",
                                 "no delivered wrench recorded (u_act unknown): max_load_factor is null"]
    assert score["stopped"] == "diverged at t = 0.030 s" and score["real_time"] is True
    plain = score_record(record)
    assert (plain["backend"], plain["late_steps"], plain["max_lag_s"], plain["control_steps"], plain["real_time"],
            plain["skipped_control_steps"], plain["p99_lag_s"]) == ("core", 0, 0.0, 4, False, 0, 0.0)
    assert plain["message_counts"] is None and plain["parameter_events"] == [] and plain["bag"] is None
    assert plain["mean_nees"] is None and plain["max_load_factor"] is None  # u_act NaN → null, not NaN
    json.dumps(plain, allow_nan=False)
    assert set(RECORDING_SPECIFIC_FIELDS) <= set(RECORDING_FIELDS) <= set(plain)
    assert tuple(plain) == tuple(ScoreRow.__annotations__)  # every field, in the typed row's order
    assert (*RECORDING_SPECIFIC_FIELDS, "control_steps", "real_time", "warnings") == RECORDING_FIELDS
    with pytest.raises(ValueError, match="bogus"):
        score_record(record, extras={"bogus": 1})
    with pytest.raises(ScoreError, match="no complete control step"):
        score_record(record.truncate(0))
    record.params_text = ""
    with pytest.raises(ScoreError, match="no run configuration"):
        score_record(record)


def test_scoring_imports_no_numba_scipy_or_rclpy(tmp_path: Path) -> None:
    """Scoring a bag and a record file in a fresh interpreter loads neither numba (the kernels), scipy nor rclpy."""
    record = _synthetic("EEEE")
    record.save(tmp_path)
    fixture = Path(__file__).resolve().parent / "fixtures" / "schema1_run"
    code = ("import sys\n"
            "from ea_analysis.scoring import score_recording\n"
            f"score_recording({str(tmp_path)!r}); score_recording({str(fixture)!r})\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'numba', 'scipy', 'rclpy', 'llvmlite'}))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, EA_BOOTSTRAPPED="1"))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


# --- bulk decoders against rclpy's own (de)serializer ---------------------------------------------------------------


def test_controller_diagnostics_bulk_decoder_matches_rclpy() -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    rng = np.random.default_rng(5)
    vectors = rng.normal(0.0, 1.0, (50, DIAGNOSTICS_SIZE)) * 10.0 ** rng.integers(-300, 300, (50, DIAGNOSTICS_SIZE))
    vectors[:, D_EA] = rng.integers(0, 2, 50)
    vectors[:, D_SATURATED] = rng.integers(0, 2, 50)
    vectors[:, D_THRUST_CAPPED] = rng.integers(0, 2, 50)
    vectors[3, D_DET_CORRELATION] = np.nan
    vectors[4, D_EA_CHANGE] = -0.0
    vectors[5, D_RHO_VV_MAX] = np.inf
    stamps = (np.arange(50) * 1_000_000 + 3 * 10**9).astype(np.int64)  # crosses whole seconds
    payloads = [encode_controller_diagnostics(int(s), v) for s, v in zip(stamps, vectors, strict=True)]
    got_stamps, got = decode_controller_diagnostics(payloads)
    assert np.array_equal(got_stamps, stamps)
    for i, payload in enumerate(payloads):
        message = deserialize_message(payload, DiagnosticArray)
        values = {kv.key: kv.value for kv in message.status[0].values}
        assert [kv.key for kv in message.status[0].values] == list(ENCODED_KEYS)
        assert message.header.stamp.sec * 10**9 + message.header.stamp.nanosec == stamps[i]
        for key, index in (("det_corr", D_DET_CORRELATION), ("rho_vv_max", D_RHO_VV_MAX),
                           ("ea_change_thrust", D_EA_CHANGE), ("ea_change_tau_z", D_EA_CHANGE + 3)):
            expected = float(values[key])
            assert (math.isnan(expected) and math.isnan(got[i, index])) or (
                got[i, index] == expected and math.copysign(1.0, got[i, index]) == math.copysign(1.0, expected))
        assert got[i, D_EA] == (values["mode"] == "ea")
        assert got[i, D_SATURATED] == (values["saturated"] == "true")
        assert got[i, D_THRUST_CAPPED] == (values["thrust_capped"] == "true")
    # a foreign layout (keys reordered, one missing): the per-message decoder takes over, missing keys NaN
    foreign = encode_diagnostics(7, "controller", "ea", "x", 0, [("mode", "ea"), ("det_corr", "0.5")])
    stamps_f, rows = decode_controller_diagnostics([foreign])
    assert stamps_f[0] == 7 and rows[0, D_DET_CORRELATION] == 0.5 and rows[0, D_EA] == 1.0
    assert math.isnan(rows[0, D_RHO_VV_MEAN])


def test_parameter_changes_match_rclpy_serialized_events() -> None:
    from builtin_interfaces.msg import Time
    from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
    from rclpy.serialization import serialize_message

    def event(node: str, sec: int, nanosec: int, new: list[Parameter], changed: list[Parameter]) -> bytes:
        return serialize_message(ParameterEvent(stamp=Time(sec=sec, nanosec=nanosec), node=node,
                                                new_parameters=new, changed_parameters=changed))

    mode = Parameter(name="controller.mode", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                                  string_value="ea"))
    other = Parameter(name="controller.period_steps", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                                                           integer_value=2))
    payloads = [event("/ea_controller", 0, 0, [mode, other], []),  # declaration: not a change
                event("/ea_controller", 1, 250_000_000, [], [other, mode]),
                event("/ea_estimator", 2, 0, [], [other])]
    (change,) = parameter_changes(payloads)
    assert (change.node, change.name, change.value) == ("/ea_controller", "controller.mode", "ea")
    assert change.stamp_s == pytest.approx(1.25)
    integer = parameter_changes(payloads, names=("controller.period_steps",))
    assert [(c.node, c.value) for c in integer] == [("/ea_controller", "2"), ("/ea_estimator", "2")]


# --- core flights: a mode switch, an early stop ----------------------------------------------------------------------


def test_core_mode_switch_is_scored_as_mixed(tmp_path: Path) -> None:
    config = flight_config("paper_text", {"controller.mode": "baseline"})
    result = fly(config, 0.4, "core", tmp_path / "run", mode_schedule=[(0.2, "ea")])
    score = score_recording(tmp_path / "run")
    assert score["mode"] == "mixed" and score["configured_mode"] == "baseline"
    baseline, ea = score["segments"]
    assert (baseline["mode"], ea["mode"]) == ("baseline", "ea")
    assert baseline["from_s"] == 0.0 and ea["to_s"] == pytest.approx(0.4)
    assert baseline["to_s"] == pytest.approx(0.2) == ea["from_s"]
    assert score["mode_switches"] == [{"at_s": ea["from_s"], "from": "baseline", "to": "ea"}]
    record = result.record
    assert record is not None
    rows = slice(200, 400)
    assert ea["est_pos_rmse_m"] == pytest.approx(
        _position_rmse(record.x_true[rows, 0:3], record.odometry[rows, 0:3]), rel=1e-12)
    yaw_error = np.angle(np.exp(1j * (_yaw(record.x_true[rows, 6:10]) - _yaw(
        record.setpoint[rows][:, [6, 3, 4, 5]]))))
    assert ea["trk_yaw_rmse_deg"] == pytest.approx(math.degrees(math.sqrt(np.mean(yaw_error**2))), rel=1e-9)
    # the split of the tracking error adds up
    assert score["trk_horizontal_rmse_m"] ** 2 + score["trk_vertical_rmse_m"] ** 2 == pytest.approx(
        score["trk_pos_rmse_m"] ** 2, rel=1e-12)
    assert score["sigma_rho_vv_mean"] > 0.0 and score["one_minus_det_sigma_max"] > 0.0
    assert score["ea_change_thrust_max_n"] > 0.0  # EA acted in its segment
    in_memory = score_record(record)  # an unsaved flight scores like its file, but for the file's own fields
    assert {k: v for k, v in in_memory.items() if k not in RECORDING_SPECIFIC_FIELDS} == {
        k: v for k, v in score.items() if k not in RECORDING_SPECIFIC_FIELDS}


def test_stopped_flight_is_reported(tmp_path: Path) -> None:
    config = flight_config("paper_text", {"sim.divergence_bound_m": 0.02, "sim.initial_error_std": [0.05, 0.0, 0.0,
                                                                                                    0.0]})
    fly(config, 0.3, "core", tmp_path / "run")
    score = score_recording(tmp_path / "run")
    assert score["stopped"] and score["stopped"].startswith("diverged at t = ")
    assert f"flight stopped early: {score['stopped']}" in score["warnings"]
    assert score["samples"] < 300
    table = _script("score.py", str(tmp_path / "run"))
    assert table.returncode == 0, table.stderr
    assert "STOPPED: diverged" in table.stdout and "WARNING: flight stopped early" not in table.stdout


# --- graph and core: the same flight, the same score ------------------------------------------------------------------


@pytest.fixture(scope="module")
def both_flights(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(graph run dir, core run dir) of one 0.3 s EA flight with a fault window, flown both ways."""
    root = tmp_path_factory.mktemp("both")
    config = flight_config("paper_text", {"controller.mode": "ea", "sim.faults": "noise_scale:0.1-0.2:3"})
    fly(config, 0.3, "core", root / "core")
    fly(config, 0.3, "graph", root / "graph", domain_id=GRAPH_DOMAIN)
    return root / "graph", root / "core"


def test_graph_and_core_scores_are_equal(both_flights: tuple[Path, Path]) -> None:
    graph_dir, core_dir = both_flights
    graph, core = score_recording(graph_dir), score_recording(core_dir)
    assert (graph["backend"], core["backend"]) == ("graph", "core")
    assert set(graph) == set(core)
    differing = [key for key in graph if key not in RECORDING_SPECIFIC_FIELDS and graph[key] != core[key]]
    assert differing == [], {key: (graph[key], core[key]) for key in differing}  # exact equality, floats included
    assert graph["faults"][0]["samples"] == 100 and graph["faults"][0]["est_pos_rmse_m"] is not None
    skipped = score_recording(graph_dir, 0.1), score_recording(core_dir, 0.1)
    assert all(skipped[0][k] == skipped[1][k] for k in skipped[0] if k not in RECORDING_SPECIFIC_FIELDS)


def test_graph_score_has_every_field(both_flights: tuple[Path, Path]) -> None:
    graph_dir, _core_dir = both_flights
    score = score_recording(graph_dir)
    assert score == score_recording(graph_dir / "bag")
    for key in REQUIRED:
        assert key in score, key
    assert score["preset"] == "paper_text" and score["seed"] == 0 and score["mode"] == "ea"
    assert score["overrides"]["controller.mode"] == "ea"
    assert score["period_s"] == pytest.approx(20.0) and score["samples"] == 300 and score["stopped"] is None
    assert score["duration_s"] == pytest.approx(0.3)
    assert score["max_load_factor"] is not None and score["max_load_factor"] > 0.5
    assert [(s["mode"], s["from_s"], s["to_s"]) for s in score["segments"]] == [("ea", 0.0, 0.3)]
    assert score["message_counts"]["/odom"] == 300 and score["message_counts"]["/sim/step"] == 1
    assert score["parameter_events"] == []  # declared at start-up, never changed
    assert (score["late_steps"], score["max_lag_s"], score["control_steps"], score["real_time"]) == (0, 0.0, 300,
                                                                                                     False)
    assert score["schema_version"] == "2" and score["warnings"] == []
    assert score["bag"] == score["recording"] == str(graph_dir / "bag")
    # the bag names the code that flew it: this checkout's HEAD, as git itself reports it
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()
    assert score["git_revision"].split()[0] == head
    json.dumps(score, allow_nan=False)


def test_score_cli_on_both_recordings(both_flights: tuple[Path, Path]) -> None:
    graph_dir, core_dir = both_flights
    result = _script("score.py", str(graph_dir), str(core_dir), "--json")
    assert result.returncode == 0, result.stderr
    graph, core = json.loads(result.stdout)
    assert graph == score_recording(graph_dir) and core == score_recording(core_dir)
    table = _script("score.py", str(graph_dir / "bag"), str(core_dir))
    assert table.returncode == 0, table.stderr
    assert "est pos [mm]" in table.stdout and "+0.0 %" in table.stdout
    lines = table.stdout.splitlines()
    assert lines[2].split()[0] == "graph" and lines[3].split()[0] == "core"


def test_missing_and_incomplete_bags_are_refused(both_flights: tuple[Path, Path], tmp_path: Path) -> None:
    graph_dir, _core_dir = both_flights
    missing = _script("score.py", str(tmp_path / "missing"))
    assert missing.returncode == 2 and str(tmp_path / "missing") in missing.stderr
    with pytest.raises(RecordingError, match=str(tmp_path)):
        score_recording(tmp_path)
    # what a killed recorder leaves: the file cut short of its summary, no metadata.yaml
    broken = tmp_path / "broken"
    shutil.copytree(graph_dir / "bag", broken / "bag")
    (broken / "bag" / "metadata.yaml").unlink()
    mcap = next((broken / "bag").glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])
    refused = _script("score.py", str(broken))
    assert refused.returncode == 2 and "./scripts/repair.py" in refused.stderr and "incomplete" in refused.stderr
    record, info = read_recording(broken, tolerate_truncation=True)  # read up to the last complete chunk
    full, _info = read_recording(graph_dir)
    assert not info.complete and len(record) < len(full)
    assert np.array_equal(record.x_true, full.x_true[: len(record)])  # a prefix of the flight
