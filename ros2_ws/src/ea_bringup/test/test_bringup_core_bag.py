"""A core flight's bag is the graph's bag of the same flight, and opens in outside tools (rosbags, evo).

Flights: one 0.5 s paper_text EA flight through the lockstep node graph (ROS_DOMAIN_ID 64, LOCALHOST) and the same
configuration and seed on the core backend, with what exercises every path of the core bag: odom every physics
step but control every second one (``estimator.period_steps`` 1, ``controller.period_steps`` 2: the estimator is
replayed too) and a delayed position fix (``sensor_delay``: samples with stamps older than the step that sends
them). Then core-only flights: a stopped one, a default one for evo.

Checked against the graph's recorder (the outside reference here: separate processes, rclpy, DDS): every flight
topic's payloads and log times bit for bit, the channels (schema text, type hash, QoS offer), metadata.yaml's
topics, the run configuration, and ``./scripts/score.py`` of both bags field by field; against rosbags (its
reader and Jazzy deserializer) and evo 1.38.1 (``evo_ape bag2``, the README's recipe: its RMSE is score.py's
``est_pos_rmse_m``; run when evo is installed or ``EA_EVO_PYTHON`` names a python with it, skipped otherwise).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from ea_analysis.recording import read_recording
from ea_analysis.scoring import RECORDING_SPECIFIC_FIELDS, score_recording
from ea_bag import read_bag_once
from ea_bringup.derived_topics import BY_NAME as DERIVED_BY_NAME
from ea_bringup.derived_topics import RECORDED
from ea_bringup.flight import CORE_BAG_SCHEMA_VERSION, REFERENCE_LOOKAHEAD, fly, record_to_bag
from ea_flight.flight_config import flight_config
from ea_flight.record import FlightRecord, RecordingError
from ea_ros.protocol import decode_manifest, layouts
from ea_ros.topics import PARAMETER_EVENTS, ROSOUT, TOPICS
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

ROOT = Path(__file__).resolve().parents[4]
DOMAIN = 64
DURATION_S = 0.5
OVERRIDES = {"controller.mode": "ea", "controller.period_steps": 2, "estimator.period_steps": 1,
             "sim.faults": "sensor_delay:0.1-0.3:0.02:position"}
#: The topics only a node graph has content for: the core bag declares them, empty.
GRAPH_ONLY = (ROSOUT.name, PARAMETER_EVENTS.name)
#: The flight's topics: the core bag holds the graph's payloads on each.
FLIGHT_TOPICS = ("/clock", "/sim/ground_truth", "/sim/applied_wrench", "/imu", "/position", "/velocity", "/odom",
                 "/reference", "/cmd", "/controller/diagnostics", "/sim/step")
#: The derived topics both bags hold after the graph's (ea_bringup.derived_topics: /tf, numeric diagnostics, ...).
DERIVED_TOPICS = tuple("/" + name for name in RECORDED)
DERIVED_TYPES = {"/" + name: DERIVED_BY_NAME[name].type_name for name in RECORDED}


def _bag_name(name: str) -> str:
    """A graph topic's name in a bag of the root namespace."""
    return name if name.startswith("/") else "/" + name
EVO_ENV = "EA_EVO_PYTHON"


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, FlightRecord]:
    """(graph bag, core bag, the core flight's record) of the same flight."""
    root = tmp_path_factory.mktemp("core_bag")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    config = flight_config("paper_text", OVERRIDES)
    core = fly(config, DURATION_S, "core", root / "core")
    graph = fly(config, DURATION_S, "graph", root / "graph", domain_id=DOMAIN)
    assert graph.recording is not None and core.recording is not None and core.record is not None
    return graph.recording, core.recording, core.record


def _summary(bag: Path) -> dict[str, tuple[int, str, bytes, dict[str, str]]]:
    """topic -> (channel id, schema name, schema text, channel metadata) from the MCAP summary."""
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return {c.topic: (c.id, summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].data, dict(c.metadata))
            for c in summary.channels.values()}


def _metadata(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def test_core_bag_declares_what_the_graph_bag_declares(flights: tuple[Path, Path, FlightRecord]) -> None:
    """Same topics in the same order, same schemas (rosbags' definitions), RIHS01 hashes and QoS offers, same
    metadata.yaml topic entries, duration and start; the run configuration differs only in who wrote it."""
    graph, core, _ = flights
    assert _summary(core) == _summary(graph)
    assert list(_summary(core)) == [*(_bag_name(t.name) for t in TOPICS), *DERIVED_TOPICS]
    g, c = _metadata(graph), _metadata(core)
    assert [t["topic_metadata"] for t in c["topics_with_message_count"]] == [
        t["topic_metadata"] for t in g["topics_with_message_count"]]
    for key in ("version", "storage_identifier", "duration", "starting_time", "compression_format", "custom_data",
                "ros_distro"):
        assert c[key] == g[key], key
    assert c["duration"]["nanoseconds"] == round(DURATION_S * 1e9)  # t_0 to the done manifest, stamped t_N
    graph_config = read_bag_once(graph, ()).metadata["ea_run_config"]
    core_config = read_bag_once(core, ()).metadata["ea_run_config"]
    differing = {k for k in set(graph_config) | set(core_config) if graph_config.get(k) != core_config.get(k)}
    assert differing == {"node", "backend"}
    assert (graph_config["node"], core_config["node"], core_config["backend"]) == ("ea_recorder", "ea_core", "core")


def test_flight_topics_are_the_graphs_bit_for_bit(flights: tuple[Path, Path, FlightRecord]) -> None:
    """Every flight topic: the same payloads with the same (sim-clock) log times, in the same order."""
    graph, core, _ = flights
    g, c = read_bag_once(graph), read_bag_once(core)
    for topic in (*FLIGHT_TOPICS, *DERIVED_TOPICS):
        graph_messages = [(log_time, payload) for log_time, _publish, payload in g.messages[topic]]
        core_messages = [(log_time, payload) for log_time, _publish, payload in c.messages[topic]]
        assert core_messages == graph_messages, topic
    assert all(publish == log for messages in c.messages.values() for log, publish, _ in messages)
    counts = {t: c.counts[t] for t in FLIGHT_TOPICS}
    assert counts == {t: g.counts[t] for t in FLIGHT_TOPICS}
    # one transform per estimate, true state and reference; the static one once; one numeric row per control step
    assert c.counts["/tf"] == c.counts["/odom"] + c.counts["/sim/ground_truth"] + c.counts["/reference"]
    assert c.counts["/tf_static"] == 1 and c.counts["/controller/ea_diagnostics"] == c.counts["/cmd"]
    steps = round(DURATION_S / 0.001)
    assert (counts["/clock"], counts["/odom"], counts["/cmd"]) == (steps, steps, steps // 2)
    # the fixes at 10 Hz, those delayed by 20 ms (sent two physics steps later) under their own stamps
    assert [m[0] for m in c.messages["/position"]] == [k * 100_000_000 for k in range(5)]
    assert {t: c.counts[t] for t in GRAPH_ONLY} == {t: 0 for t in GRAPH_ONLY}
    assert all(g.counts[t] > 0 for t in GRAPH_ONLY)  # what only a graph has: its log lines, its parameters
    manifest = decode_manifest(c.messages["/sim/step"][0][2])
    assert manifest is not None and manifest.steps == steps and manifest.control_steps == steps // 2


def test_score_py_gives_the_graph_bags_score(flights: tuple[Path, Path, FlightRecord]) -> None:
    """``./scripts/score.py --json`` of both bags: every field equal but those naming the recording or backend,
    and the core bag reads back as the core flight's record."""
    graph, core, record = flights
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "score.py"), str(graph), str(core), "--json"],
                          capture_output=True, text=True, timeout=120, env=dict(os.environ, EA_BOOTSTRAPPED="1"))
    assert done.returncode == 0, done.stderr
    graph_score, core_score = json.loads(done.stdout)
    assert (graph_score["backend"], core_score["backend"]) == ("graph", "core")
    differing = [k for k in graph_score if k not in RECORDING_SPECIFIC_FIELDS and graph_score[k] != core_score[k]]
    assert differing == [], {k: (graph_score[k], core_score[k]) for k in differing}
    assert core_score["warnings"] == [] and core_score["control_steps"] == len(record)
    read, info = read_recording(core)
    assert info.backend.value == "core" and info.manifest is not None
    for name in ("step", "x_true", "odometry", "setpoint", "u_cmd", "u_act", "diagnostics"):
        assert np.array_equal(getattr(read, name), getattr(record, name), equal_nan=True), name


def test_rosbags_reads_the_core_bag(flights: tuple[Path, Path, FlightRecord]) -> None:
    """rosbags' reader and its Jazzy deserializer (not ours) give the record's estimate and command."""
    _, core, record = flights
    store = get_typestore(Stores.ROS2_JAZZY)
    odom, cmd = [], []
    with RosbagsReader(core) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            **{_bag_name(t.name): t.type_name for t in TOPICS}, **DERIVED_TYPES}
        wanted = [c for c in reader.connections if c.topic in ("/odom", "/cmd")]
        for connection, timestamp, raw in reader.messages(connections=wanted):
            message = store.deserialize_cdr(raw, connection.msgtype)
            stamp = message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
            assert stamp == timestamp
            if connection.topic == "/odom":
                p = message.pose.pose.position
                odom.append((stamp, p.x, p.y, p.z))
            else:
                cmd.append((stamp, message.wrench.force.z, message.wrench.torque.x))
    at_control = [row for row in odom if row[0] % 2_000_000 == 0]
    assert np.array_equal(np.array([r[1:] for r in at_control]), record.odometry[:, 0:3])
    assert np.array_equal(np.array([r[1:] for r in cmd]), record.u_cmd[:, 0:2])


def test_record_zip_converts_to_the_same_bag(flights: tuple[Path, Path, FlightRecord], tmp_path: Path) -> None:
    """A sweep's record.zip of the flight, through ./scripts/record_to_bag.py: the core bag's payloads, and the
    record's score."""
    graph, _core, _ = flights
    config = flight_config("paper_text", OVERRIDES)
    zipped = fly(config, DURATION_S, "core", tmp_path / "run", record_format="zip").recording
    assert zipped is not None and zipped.name == "record.zip"
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "record_to_bag.py"), str(zipped),
                           str(tmp_path / "converted")], capture_output=True, text=True, timeout=120,
                          env=dict(os.environ, EA_BOOTSTRAPPED="1"))
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["message_counts"]["/odom"] == round(DURATION_S / 0.001)
    converted, original = read_bag_once(tmp_path / "converted"), read_bag_once(graph)
    for topic in FLIGHT_TOPICS:
        assert [m[2] for m in converted.messages[topic]] == [m[2] for m in original.messages[topic]], topic
    from_record, from_bag = score_recording(zipped), score_recording(tmp_path / "converted")
    assert [k for k in from_record if k not in RECORDING_SPECIFIC_FIELDS and from_record[k] != from_bag[k]] == []
    again = subprocess.run([sys.executable, str(ROOT / "scripts" / "record_to_bag.py"), str(zipped),
                            str(tmp_path / "converted")], capture_output=True, text=True, timeout=120,
                           env=dict(os.environ, EA_BOOTSTRAPPED="1"))
    assert again.returncode == 2 and "not empty" in again.stderr


def test_a_stopped_flight_records_what_the_graph_would(tmp_path: Path) -> None:
    """A flight stopped at control instant K: the sim's messages up to t_K, references LOOKAHEAD control periods
    ahead, the done manifest after K + 1 steps with the reason; it scores like its record. A record the replay
    does not reproduce is refused, naming the step."""
    config = flight_config("paper_text", {"sim.divergence_bound_m": 0.05, "sim.initial_error_std": [0.0] * 4,
                                          "sim.disturbance.force_n": [20.0, 0.0, 0.0], "sim.disturbance.start_s": 0.05,
                                          "sim.disturbance.end_s": 0.3})  # pushed off the reference: stops at 0.12 s
    result = fly(config, 0.3, "core", tmp_path / "bag_run")
    record = result.record
    assert record is not None and record.stopped_reason and result.recording is not None
    last = int(record.step[-1])
    assert 50 < last < 300 - REFERENCE_LOOKAHEAD
    contents = read_bag_once(result.recording)
    assert contents.counts["/clock"] == contents.counts["/sim/ground_truth"] == last + 1 < 300
    assert contents.counts["/reference"] == min(300, last + 1 + REFERENCE_LOOKAHEAD)
    manifest = decode_manifest(contents.messages["/sim/step"][0][2])
    assert manifest is not None and (manifest.steps, manifest.reason) == (last + 1, record.stopped_reason)
    reference = layouts()["reference"].decode_many([m[2] for m in contents.messages["/reference"]])[1]
    assert np.array_equal(reference[:len(record)], record.setpoint)
    zipped = fly(config, 0.3, "core", tmp_path / "zip_run", record_format="zip").recording
    assert zipped is not None
    bag_score, zip_score = score_recording(result.recording), score_recording(zipped)
    assert [k for k in bag_score if k not in RECORDING_SPECIFIC_FIELDS and bag_score[k] != zip_score[k]] == []
    assert bag_score["stopped"] == record.stopped_reason
    record.x_true[30, 0] += 1e-9
    with pytest.raises(RecordingError, match=r"true state at step 30 \(row 30 of"):
        record_to_bag(record, tmp_path / "refused")
    assert not (tmp_path / "refused").exists()  # no partial bag left behind


def test_constants_are_the_nodes() -> None:
    """What the core bag mirrors of two node modules (they import rclpy, so flight.py cannot)."""
    from ea_bringup.recorder_node import BAG_SCHEMA_VERSION
    from ea_reference.reference_node import LOOKAHEAD

    assert (CORE_BAG_SCHEMA_VERSION, REFERENCE_LOOKAHEAD) == (BAG_SCHEMA_VERSION, LOOKAHEAD)


def _evo_ape() -> Path:
    """evo_ape of EA_EVO_PYTHON's environment, else the one on PATH; skip without evo."""
    python = os.environ.get(EVO_ENV)
    if python:
        found = Path(python).parent / "evo_ape"
        if not found.is_file():
            pytest.fail(f"{EVO_ENV}={python}: no evo_ape beside it (pip install evo==1.38.1 there)")
        return found
    on_path = shutil.which("evo_ape")
    if on_path is None:
        pytest.skip(f"evo is not installed (requirements-test.txt pins evo==1.38.1); or set {EVO_ENV} to the python "
                    "of a venv that has it")
    return Path(on_path)


def test_readme_evo_recipe_gives_score_pys_position_rmse(tmp_path: Path) -> None:
    """The README's evo command, as written, on a default core flight's bag: its RMSE is est_pos_rmse_m (to the 6
    decimals evo prints) and its max the largest position error of the record (computed here)."""
    evo_ape = _evo_ape()
    recipe = [line.strip() for line in (ROOT / "README.md").read_text().splitlines()
              if line.strip().startswith("evo_ape bag2 ")]
    assert recipe == ["evo_ape bag2 runs/RUN/bag /sim/ground_truth /odom"], recipe
    result = fly(flight_config("paper_text", {"controller.mode": "ea"}), DURATION_S, "core", tmp_path / "run")
    assert result.record is not None
    command = recipe[0].replace("runs/RUN", str(tmp_path / "run")).split()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "AMENT"))}
    env.update(HOME=str(tmp_path), MPLBACKEND="Agg")  # evo writes its settings under ~/.evo
    done = subprocess.run([str(evo_ape), *command[1:]], capture_output=True, text=True, timeout=120, env=env,
                          cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    figures = dict(re.findall(r"^\s*(\w+)\s+([-+0-9.e]+)\s*$", done.stdout, flags=re.MULTILINE))
    score = score_recording(tmp_path / "run")
    assert float(figures["rmse"]) == pytest.approx(score["est_pos_rmse_m"], abs=5e-7)
    errors = np.linalg.norm(result.record.x_true[:, 0:3] - result.record.odometry[:, 0:3], axis=1)
    assert float(figures["max"]) == pytest.approx(float(errors.max()), abs=5e-7)
