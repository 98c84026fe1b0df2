"""Bad and old recordings through the command line: scripts/score.py, repair.py and replay.py as subprocesses.

* A complete but corrupt MCAP (a garbage chunk in the middle, a chunk index pointing at zeros, summary counts
  that disagree with the chunks, a topic recorded with the wrong schema, payloads that do not decode) is
  refused with exit 2 and a message naming the file and what is wrong; repair.py leaves such a bag as it is
  (recovery would drop everything after the damage) and replay.py refuses it before any node starts.
* The committed schema-1 bag (``fixtures/schema1_run``, written by ``fixtures/make_schema1_bag.py``: wall-clock
  log times, no schema_version, a manifest every step) still scores (against a position RMSE computed here
  from the bag read with rosbags, an outside reader), repairs (a truncated copy) and replays (bit-identical
  re-estimation).

The replay flight uses ROS_DOMAIN_ID 25 with LOCALHOST discovery (the ids 250-254 assigned to this file are
above Fast DDS's limit of 232, which run.py and replay.py refuse); every other command starts no ROS process.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import struct
import subprocess
import sys
import zlib
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pytest
import yaml
from ea_analysis.recording import RecordingError, read_recording
from ea_analysis.scoring import score_recording
from ea_bag import BagError, BagWriter, read_bag_once
from ea_bag.codec import decode_diagnostics
from ea_bag.constants import RUN_CONFIG_METADATA_NAME
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[4]
SCRIPTS = ROOT / "scripts"
FIXTURE = Path(__file__).resolve().parent / "fixtures" / "schema1_run"
REPLAY_DOMAIN = int(os.environ.get("EA_TEST_BAD_RECORDINGS_DOMAIN", "25"))  # the env var moves it
FIXTURE_STEPS, FIXTURE_CONTROL_PERIOD = 1000, 10  # 1 s at dt = 1 ms, control and estimation every 10 steps
REGENERATE = "regenerate with: python ros2_ws/src/ea_analysis/test/fixtures/make_schema1_bag.py"


def _script(name: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, ROS_DOMAIN_ID=str(REPLAY_DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               EA_BOOTSTRAPPED="1")
    return subprocess.run([sys.executable, str(SCRIPTS / name), *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def _refused(result: subprocess.CompletedProcess[str], *fragments: str) -> None:
    """Exit 2, no traceback, and every fragment in the one-line message."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    for fragment in fragments:
        assert fragment in result.stderr, (fragment, result.stderr)


def _fixture_copy(tmp_path: Path, name: str = "run") -> tuple[Path, Path]:
    """(run dir, its .mcap file) of a private copy of the schema-1 fixture."""
    run = tmp_path / name
    shutil.copytree(FIXTURE, run)
    return run, next((run / "bag").glob("*.mcap"))


def _chunks(mcap: Path) -> list:
    """The chunk indexes of a complete MCAP file, in file order."""
    with open(mcap, "rb") as stream:
        return sorted(make_reader(stream).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)


def _rewritten(tmp_path: Path, *, types: Mapping[str, str] | None = None,
               payloads: Mapping[str, Callable[[bytes], bytes]] | None = None) -> Path:
    """A complete copy of the fixture's bag with some topics declared as another type or some payloads changed."""
    contents = read_bag_once(FIXTURE / "bag")
    run = tmp_path / "rewritten"
    writer = BagWriter(run / "bag", metadata=contents.metadata[RUN_CONFIG_METADATA_NAME], canonicalize_payloads=False)
    for topic, type_name in contents.types.items():
        writer.add_topic(topic, (types or {}).get(topic, type_name))
    ordered = sorted((log, i, topic, payload) for topic, items in contents.messages.items()
                     for i, (log, _publish, payload) in enumerate(items))
    for log, _i, topic, payload in ordered:
        writer.write(topic, (payloads or {}).get(topic, bytes)(payload), log, log)
    writer.close()
    return run


# --- the fixture is what schema 1 recorded -----------------------------------------------------------------------


def test_schema1_fixture_has_the_schema_1_conventions() -> None:
    """Wall-clock log times, no schema_version / namespace / custom_data, absolute topics, a manifest every step."""
    bag = FIXTURE / "bag"
    contents = read_bag_once(bag)
    run_config = contents.metadata[RUN_CONFIG_METADATA_NAME]
    assert "schema_version" not in run_config and "namespace" not in run_config and run_config["params_file_text"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert not info.get("custom_data")
    assert all(topic.startswith("/") for topic in contents.types)
    clock = contents.messages["/clock"]
    assert len(clock) == FIXTURE_STEPS
    # log times on the wall clock (ns since 1970, after 2020), the stamps on the sim clock (0 .. 1 s)
    assert min(log for log, _publish, _payload in clock) > 1_577_836_800 * 10**9
    assert all(log == publish for log, publish, _payload in clock)
    steps = [decode_diagnostics(payload)[1] for _log, _publish, payload in contents.messages["/sim/step"]]
    assert [s["step"] for s in steps if s["done"] == "false"] == [str(k) for k in range(FIXTURE_STEPS)]
    (done,) = [s for s in steps if s["done"] == "true"]
    assert done["steps"] == str(FIXTURE_STEPS) and "control_steps" not in done and done["count:/clock"] == "1000"


# --- schema 1 still scores, repairs and replays ------------------------------------------------------------------


def _positions_read_by_rosbags(bag: Path) -> dict[str, dict[int, tuple[float, float, float]]]:
    """{topic: {header stamp: position}} of ground truth, /odom and /reference, decoded by rosbags."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, dict[int, tuple[float, float, float]]] = {}
    with Reader(bag) as reader:
        wanted = [c for c in reader.connections if c.topic in ("/sim/ground_truth", "/odom", "/reference")]
        for connection, _log_time, raw in reader.messages(connections=wanted):
            message = typestore.deserialize_cdr(raw, connection.msgtype)
            stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
            p = (message.points[0].transforms[0].translation if connection.topic == "/reference"
                 else message.pose.pose.position)
            out.setdefault(connection.topic, {})[stamp] = (p.x, p.y, p.z)
    return out


def test_schema1_bag_scores() -> None:
    result = _script("score.py", str(FIXTURE), "--json")
    assert result.returncode == 0, result.stderr
    (score,) = json.loads(result.stdout)
    assert score["schema_version"] == "1" and score["backend"] == "graph" and score["stopped"] is None
    assert score["warnings"] == [], score["warnings"]
    control_steps = FIXTURE_STEPS // FIXTURE_CONTROL_PERIOD
    assert score["samples"] == score["control_steps"] == control_steps
    assert score["duration_s"] == pytest.approx(1.0)
    # the rows are matched by header stamp, whatever the (wall-clock) log times: the RMSEs of an outside reader
    positions = _positions_read_by_rosbags(FIXTURE / "bag")
    stamps = sorted(set.intersection(*(set(track) for track in positions.values())))
    assert len(stamps) == control_steps
    truth, estimate, reference = (np.array([positions[t][s] for s in stamps])
                                  for t in ("/sim/ground_truth", "/odom", "/reference"))
    rms = lambda error: float(np.sqrt(np.mean(np.sum(error**2, axis=1))))  # noqa: E731
    assert score["est_pos_rmse_m"] == pytest.approx(rms(truth - estimate), rel=1e-12)
    assert score["trk_pos_rmse_m"] == pytest.approx(rms(truth - reference), rel=1e-12)


def test_schema1_bag_repairs(tmp_path: Path) -> None:
    """A truncated copy (what a killed schema-1 recorder left) is refused, repaired, then scores as a prefix."""
    run, mcap = _fixture_copy(tmp_path)
    (run / "bag" / "metadata.yaml").unlink()
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(RecordingError, match="incomplete"):  # what score.py prints (exit 2)
        score_recording(run)
    repaired = _script("repair.py", str(run), "--json")
    assert repaired.returncode == 0, repaired.stderr
    report = json.loads(repaired.stdout)
    full_counts = read_bag_once(FIXTURE / "bag", ()).counts
    assert report["was_complete"] is False
    assert 0 < report["message_counts"]["/odom"] < full_counts["/odom"]
    assert all(n <= full_counts[topic] for topic, n in report["message_counts"].items())
    score = score_recording(run)
    assert score["schema_version"] == "1" and any("no done manifest" in w for w in score["warnings"])
    prefix, _info = read_recording(run)
    full, _info = read_recording(FIXTURE)
    assert 0 < len(prefix) < len(full) and score["samples"] == len(prefix)
    assert np.array_equal(prefix.x_true, full.x_true[: len(prefix)])
    assert np.array_equal(prefix.odometry, full.odometry[: len(prefix)])


def test_schema1_bag_replays(tmp_path: Path) -> None:
    """The recorded samples and commands, republished by stamp, give the recorded /odom bit for bit."""
    result = _script("replay.py", str(FIXTURE), "--domain-id", str(REPLAY_DOMAIN), "--out", str(tmp_path / "replay"),
                     timeout=300.0)
    assert result.returncode == 0, result.stderr
    control_steps = FIXTURE_STEPS // FIXTURE_CONTROL_PERIOD
    assert f"/odom steps compared {control_steps} " in result.stdout, result.stdout
    assert f"bit-identical payloads {control_steps}/{control_steps}" in result.stdout, (
        f"{result.stdout}\nthe estimator no longer re-estimates the fixture's flight; if that change is "
        f"intended, {REGENERATE}")


# --- complete but corrupt MCAP files ---------------------------------------------------------------------------


def test_garbage_chunk_in_the_middle_is_refused_by_every_script(tmp_path: Path) -> None:
    run, mcap = _fixture_copy(tmp_path)
    chunks = _chunks(mcap)
    assert len(chunks) >= 3, "the fixture must have a chunk in the middle"
    middle = chunks[len(chunks) // 2]
    data = bytearray(mcap.read_bytes())
    garbage = random.Random(23).randbytes(200)
    start = middle.chunk_start_offset + middle.chunk_length // 2  # inside the compressed records
    data[start: start + len(garbage)] = garbage
    mcap.write_bytes(bytes(data))
    where = f"chunk at offset {middle.chunk_start_offset}"
    _refused(_script("score.py", str(run)), str(mcap), where, "does not decompress")
    _refused(_script("repair.py", str(run)), str(mcap), where, "complete", "damaged", "nothing was changed")
    assert mcap.read_bytes() == bytes(data) and sorted(p.name for p in (run / "bag").iterdir()) == [
        "bag_0.mcap", "metadata.yaml"]  # left as it was: no rewrite, no .orig
    _refused(_script("replay.py", str(run), "--out", str(tmp_path / "replay")), str(mcap), where)
    assert not (tmp_path / "replay").exists()  # refused before any node started


def test_chunk_index_pointing_at_zeros_is_not_read_as_an_empty_chunk(tmp_path: Path) -> None:
    """Zeros parse as a chunk record holding nothing: the middle third of the flight would vanish silently."""
    run, mcap = _fixture_copy(tmp_path)
    middle = _chunks(mcap)[1]
    data = bytearray(mcap.read_bytes())
    data[middle.chunk_start_offset: middle.chunk_start_offset + middle.chunk_length] = bytes(middle.chunk_length)
    mcap.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=f"{mcap}: chunk at offset {middle.chunk_start_offset}: .*opcode 0x00"):
        read_recording(run)  # what score.py prints (exit 2)


def test_summary_counts_that_disagree_with_the_chunks_are_refused(tmp_path: Path) -> None:
    """The statistics say /odom has one message more than the chunks hold (summary CRC kept valid)."""
    run, mcap = _fixture_copy(tmp_path)
    data = bytearray(mcap.read_bytes())
    footer = len(data) - 8 - 29  # footer record (opcode, length, summary_start, summary_offset_start, crc), magic
    assert data[footer] == 0x02
    summary_start = struct.unpack_from("<Q", data, footer + 9)[0]
    position = summary_start
    while data[position] != 0x0B:  # the statistics record
        position += 9 + struct.unpack_from("<Q", data, position + 1)[0]
    counts_at = position + 9 + 42  # message, schema, channel, attachment, metadata, chunk counts; start, end time
    with open(mcap, "rb") as stream:
        odom_id = next(c.id for c in make_reader(stream).get_summary().channels.values() if c.topic == "/odom")
    entry = counts_at + 4
    while struct.unpack_from("<H", data, entry)[0] != odom_id:
        entry += 10
    struct.pack_into("<Q", data, entry + 2, struct.unpack_from("<Q", data, entry + 2)[0] + 1)
    struct.pack_into("<I", data, footer + 25, zlib.crc32(data[summary_start: footer + 25]))
    mcap.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match=f"{mcap}: topic '/odom': its chunks hold 100 messages, .* count 101"):
        read_recording(run)  # what score.py prints (exit 2)


def test_topic_recorded_with_the_wrong_schema_is_refused(tmp_path: Path) -> None:
    run = _rewritten(tmp_path, types={"/odom": "geometry_msgs/msg/WrenchStamped"})
    _refused(_script("score.py", str(run)), str(run / "bag"), "'/odom'", "geometry_msgs/msg/WrenchStamped",
             "nav_msgs/msg/Odometry")


@pytest.mark.parametrize("topic", ["/sim/step", "/controller/diagnostics", "/parameter_events", "/reference"])
def test_every_topic_scoring_reads_has_its_type_checked(tmp_path: Path, topic: str) -> None:
    """Declared as a type the stack never records on it (/sim/step was read whatever its type)."""
    run = _rewritten(tmp_path, types={topic: "geometry_msgs/msg/WrenchStamped"})
    with pytest.raises((RecordingError, BagError), match=f"{topic}.*geometry_msgs/msg/WrenchStamped") as raised:
        read_recording(run)  # what score.py prints (exit 2)
    assert str(run / "bag") in str(raised.value)


def test_undecodable_parameter_events_are_refused_through_the_cli(tmp_path: Path) -> None:
    run = _rewritten(tmp_path, payloads={"/parameter_events": lambda payload: payload[: len(payload) // 2]})
    _refused(_script("score.py", str(run)), str(run / "bag"), "'/parameter_events'", "message 0 of",
             "not a rcl_interfaces/msg/ParameterEvent")


def _garbled(payload: bytes) -> bytes:
    """The payload with its first string (the frame id or node name after the stamp) and its middle inverted."""
    data = bytearray(payload)
    for i in (*range(12, 20), *range(len(data) // 2, len(data) // 2 + 8)):
        data[i] ^= 0xFF
    return bytes(data)


@pytest.mark.parametrize("topic", ["/sim/step", "/parameter_events", "/controller/diagnostics", "/odom", "/cmd"])
@pytest.mark.parametrize("damage", ["cut", "garbled"])
def test_undecodable_payloads_name_the_bag_and_the_topic(tmp_path: Path, topic: str, damage: str) -> None:
    """What score.py prints (RecordingError / BagError): the reader names the bag and the topic, never a traceback."""
    change = (lambda p: p[: len(p) // 2]) if damage == "cut" else _garbled
    run = _rewritten(tmp_path, payloads={topic: change})
    with pytest.raises((RecordingError, BagError)) as raised:
        read_recording(run)
    assert str(run / "bag") in str(raised.value) and repr(topic) in str(raised.value), str(raised.value)
