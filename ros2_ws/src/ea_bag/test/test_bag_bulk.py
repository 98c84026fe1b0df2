"""The bulk writing paths of ea_bag, against outside implementations: mcap-python's own Writer (the same file, byte
for byte), rclpy's serializer and deserializer (the payloads), rosbags (the field definitions and reading back).

* ``McapWriter`` (ea_bag.mcap_writer) writes what ``mcap.writer.Writer`` writes for the same calls, per message
  and in bulk (``add_records``), across chunk boundaries, mid-stream schemas/channels, metadata and flushes.
* ``BagWriter.write_batch`` gives the file of ``BagWriter.write`` per message in log-time order.
* ``FixedLayout.encode_many`` rows are what rclpy serializes for the same values (canonical CDR).
* ``encode_diagnostics_many`` payloads deserialize with rclpy to the strings given, and equal
  ``encode_diagnostics`` of each message.
* The CDR layouts parsed from the installed ``.msg`` files (``message_fields``) are rosbags' field definitions.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ea_bag import BagWriter, canonical_cdr, odometry_layout, read_bag_once, wrench_layout
from ea_bag.codec import encode_diagnostics, encode_diagnostics_many
from ea_bag.interfaces import KIND_MESSAGE, KIND_PRIMITIVE, KIND_STRING, SCALAR, SEQUENCE, message_fields
from ea_bag.mcap_writer import McapWriter, message_headers
from ea_bag.write import TopicBatch
from ea_ros.topics import TOPICS
from geometry_msgs.msg import WrenchStamped
from mcap.writer import CompressionType, Writer
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.base import Nodetype

NS = 1_000_000_000


def _messages(rng: np.random.Generator, n: int) -> list[tuple[int, int, bytes, int]]:
    """(channel, log time, payload, publish time) of n messages on channels 1-2, log times not sorted."""
    out = []
    for i in range(n):
        data = bytes(rng.integers(0, 6, size=int(rng.integers(8, 400)), dtype=np.uint8))
        out.append((1 if i % 3 else 2, 10_000 + 7 * i - 5 * (i % 4), data, 3 + i))
    return out


def _calls(writer: Writer | McapWriter, bulk: bool, chunk_size: int) -> None:
    """One sequence of writer calls: header, metadata, schema and channels, messages (the second half in bulk
    when asked), a late channel, a flush, more messages, metadata, the end."""
    rng = np.random.default_rng(7)
    writer.start(profile="ros2", library="test")
    writer.add_metadata("first", {"a": "b"})
    schema = writer.register_schema(name="pkg/msg/T", encoding="ros2msg", data=b"float64 x\n" * 20)
    writer.register_channel(topic="/a", message_encoding="cdr", schema_id=schema, metadata={"q": "1"})
    writer.register_channel(topic="/b", message_encoding="cdr", schema_id=schema, metadata={})
    messages = _messages(rng, 2500)
    split = 700 if bulk else len(messages)
    for channel, log_time, data, publish_time in messages[:split]:
        writer.add_message(channel_id=channel, log_time=log_time, data=data, publish_time=publish_time, sequence=0)
    if bulk:
        assert isinstance(writer, McapWriter)
        rest = messages[split:]
        records = [message_headers(c, np.array([t]), np.array([p]), len(d))[0].tobytes() + d for c, t, d, p in rest]
        writer.add_records(records, np.array([len(r) for r in records]), np.array([m[0] for m in rest]),
                           np.array([m[1] for m in rest]))
    late = writer.register_channel(topic="/late", message_encoding="cdr", schema_id=schema, metadata={})
    writer.flush()
    writer.add_message(channel_id=late, log_time=5, data=b"x" * min(chunk_size + 1, 5000), publish_time=5,
                       sequence=0)
    writer.add_message(channel_id=1, log_time=99_999, data=b"y", publish_time=1, sequence=0)
    writer.add_metadata("last", {"c": "d"})
    writer.finish()


@pytest.mark.parametrize("chunk_size", [1, 4096, 65536, 1 << 22])  # 1 << 22: everything in one chunk
def test_mcap_writer_is_mcap_pythons_byte_for_byte(chunk_size: int) -> None:
    files = []
    for kind in ("mcap-python", "per message", "bulk"):
        stream = io.BytesIO()
        if kind == "mcap-python":
            writer: Writer | McapWriter = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        else:
            writer = McapWriter(stream, chunk_size, compression_level=3)  # mcap-python compresses at level 3
        _calls(writer, kind == "bulk", chunk_size)
        files.append(stream.getvalue())
    assert files[1] == files[0]
    assert files[2] == files[0]


def _odometry(i: int) -> Odometry:
    msg = Odometry()
    msg.header.stamp = Time(sec=i // 1000, nanosec=(i % 1000) * 1_000_000)
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    msg.pose.pose.position.x = 0.1 * i
    msg.pose.pose.orientation.w = 1.0
    msg.pose.covariance = [float(k) * i for k in range(36)]
    msg.twist.twist.angular.z = -0.5 * i
    msg.twist.covariance = [-float(k) / (i + 1) for k in range(36)]
    return msg


def test_write_batch_is_write_per_message_in_log_time_order(tmp_path: Path) -> None:
    """Two batches, one topic's log times interleaved with the other's and unsorted: the file equals the one
    written message by message in stable log-time order, and rosbags reads every message back."""
    n = 400
    odom_times = np.arange(n, dtype=np.int64) * 2_000_000 + 7
    odom_times[10], odom_times[11] = odom_times[11], odom_times[10]
    wrench_times = np.arange(n, dtype=np.int64) * 2_000_000 + 7  # ties with the odometry: batch order first
    odom = [canonical_cdr("nav_msgs/msg/Odometry", serialize_message(_odometry(i))) for i in range(n)]
    layout = wrench_layout()
    values = np.random.default_rng(3).normal(size=(n, layout.size))
    wrench = layout.encode_many(wrench_times, values)
    batches = [TopicBatch("/odom", odom_times, odom), TopicBatch("/wrench", wrench_times, wrench)]
    order = sorted([(int(t), 0, i) for i, t in enumerate(odom_times)] + [(int(t), 1, i) for i, t in
                                                                          enumerate(wrench_times)])

    def open_bag(name: str) -> BagWriter:
        writer = BagWriter(tmp_path / name / "bag", metadata={"seed": "1"}, _mcap_name="run_0.mcap")
        writer.add_topic("/odom", "nav_msgs/msg/Odometry", canonical=True)
        writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped", canonical=True)
        return writer

    with open_bag("one") as writer:
        for log_time, which, i in order:
            writer.write("/odom" if which == 0 else "/wrench", odom[i] if which == 0 else wrench[i].tobytes(), log_time)
    with open_bag("batch") as writer:
        writer.write_batch(batches)
        assert writer.topic_message_counts() == {"/odom": n, "/wrench": n}
    one, batch = tmp_path / "one" / "bag", tmp_path / "batch" / "bag"
    assert (batch / "run_0.mcap").read_bytes() == (one / "run_0.mcap").read_bytes()
    assert (batch / "metadata.yaml").read_text() == (one / "metadata.yaml").read_text()
    store = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(batch) as reader:
        read = {"/odom": [], "/wrench": []}
        for connection, timestamp, raw in reader.messages():
            message = store.deserialize_cdr(raw, connection.msgtype)
            read[connection.topic].append((timestamp, message))
    assert [t for t, _ in read["/odom"]] == sorted(odom_times.tolist())
    assert [m.wrench.force.z for _, m in read["/wrench"]] == values[:, 2].tolist()
    assert [m.pose.pose.position.x for _, m in read["/odom"]][:3] == [0.0, 0.1, 0.2]
    with pytest.raises(Exception, match="unknown topic"), open_bag("bad") as writer:
        writer.write_batch([TopicBatch("/nope", odom_times, odom)])


def test_encode_many_rows_are_rclpys_serialization() -> None:
    """FixedLayout.encode_many rows deserialize with rclpy to the values given, and equal the canonical form of
    rclpy's own serialization of the same message (stamps across the second boundary, negative zero, NaN)."""
    layout = odometry_layout()
    rng = np.random.default_rng(11)
    n = 50
    stamps = np.array([0, 999_999_999, NS, *(rng.integers(0, 2**31 - 1, size=n - 3) * NS
                                          + rng.integers(0, NS, size=n - 3))], dtype=np.int64)
    values = rng.normal(size=(n, layout.size))
    values[1, 0], values[2, 1] = -0.0, np.nan
    rows = layout.encode_many(stamps, values)
    assert rows.shape == (n, layout.nbytes) and rows.dtype == np.uint8
    for i in range(n):
        msg = deserialize_message(rows[i].tobytes(), Odometry)
        assert msg.header.stamp.sec * NS + msg.header.stamp.nanosec == stamps[i]
        assert (msg.header.frame_id, msg.child_frame_id) == ("world", "base_link")
        assert np.array_equal(np.r_[msg.pose.pose.position.x, msg.pose.covariance[:3]],
                              values[i, [0, 7, 8, 9]], equal_nan=True)
        assert canonical_cdr("nav_msgs/msg/Odometry", serialize_message(msg)) == rows[i].tobytes()
    wrench = deserialize_message(wrench_layout().encode_many(stamps[:1], np.arange(6.0)[None])[0].tobytes(),
                                 WrenchStamped)
    assert (wrench.wrench.force.z, wrench.wrench.torque.z) == (2.0, 5.0)
    with pytest.raises(ValueError, match="shape"):
        layout.encode_many(stamps, values[:, :3])
    with pytest.raises(ValueError, match="int32"):
        layout.encode_many(np.array([2**31 * NS]), values[:1])


def test_encode_diagnostics_many_is_rclpys_diagnostic_array() -> None:
    rng = np.random.default_rng(5)
    alphabet = list("abz09.-_é€ ")
    n, keys = 40, ["det_corr", "mode", "", "ü"]

    def text() -> str:
        return "".join(rng.choice(alphabet, size=int(rng.integers(0, 12))))

    columns = [[text() for _ in range(n)] for _ in keys]
    messages = [text() for _ in range(n)]
    stamps = rng.integers(0, 2**31 - 1, size=n) * NS + rng.integers(0, NS, size=n)
    payloads = encode_diagnostics_many(stamps, "controller", messages, "ea_controller", 2, keys, columns,
                                       frame_id="base")
    for i, payload in enumerate(payloads):
        msg = deserialize_message(payload, DiagnosticArray)
        status = msg.status[0]
        assert msg.header.stamp.sec * NS + msg.header.stamp.nanosec == stamps[i] and msg.header.frame_id == "base"
        assert (status.name, status.message, status.hardware_id, status.level) == ("controller", messages[i],
                                                                                     "ea_controller", b"\x02")
        assert [(kv.key, kv.value) for kv in status.values] == [(k, c[i]) for k, c in zip(keys, columns, strict=True)]
        assert canonical_cdr("diagnostic_msgs/msg/DiagnosticArray", serialize_message(msg)) == payload
        assert payload == encode_diagnostics(int(stamps[i]), "controller", messages[i], "ea_controller", 2,
                                             [(k, c[i]) for k, c in zip(keys, columns, strict=True)], frame_id="base")
    assert encode_diagnostics_many(stamps[:1], "n", ["m"], "h", 0, [], []) == [
        encode_diagnostics(int(stamps[0]), "n", "m", "h", 0, [])]
    assert encode_diagnostics_many(np.zeros(0, dtype=np.int64), "n", [], "h", 0, ["k"], [[]]) == []
    columns[1][3] = "bad\x00"
    with pytest.raises(ValueError, match=r"KeyValue 'mode' of message 3 .* NUL"):
        encode_diagnostics_many(stamps, "controller", messages, "ea_controller", 2, keys, columns)
    with pytest.raises(ValueError, match="one entry per stamp"):
        encode_diagnostics_many(stamps, "c", messages[:-1], "h", 0, keys, columns)


def _rosbags_fields(store: object, type_name: str) -> list[tuple]:
    """(name, kind, arity, element type or nested fields) of a type per rosbags' Jazzy field definitions."""
    out = []
    for name, (node, detail) in store.fielddefs[type_name][1]:  # type: ignore[attr-defined]
        arity = SCALAR
        if node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            arity = SEQUENCE if node == Nodetype.SEQUENCE else 1
            (node, detail), count = detail
            arity = (arity, count if arity == 1 else 0)
        else:
            arity = (arity, 0)
        if node == Nodetype.NAME:
            out.append((name, KIND_MESSAGE, arity, _rosbags_fields(store, detail)))
        else:
            base = detail[0]
            out.append((name, KIND_STRING if base == "string" else KIND_PRIMITIVE, arity,
                        "uint8" if base in ("byte", "char") else base))
    return out


def _our_fields(fields: tuple) -> list[tuple]:
    return [(f.name, f.kind, (f.arity, f.fixed_count), _our_fields(f.nested) if f.kind == KIND_MESSAGE
             else ("uint8" if f.base in ("byte", "char") else f.base)) for f in fields]


def test_msg_file_layouts_are_rosbags_field_definitions() -> None:
    """Every topic type of the graph: the fields the codecs walk (parsed from the installed .msg files) are rosbags'
    Jazzy definitions: names, order, kinds, arities, fixed counts and element types, nested types resolved."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for topic in TOPICS:
        assert _our_fields(message_fields(topic.type_name)) == _rosbags_fields(store, topic.type_name), topic.name


def test_reading_a_bag_keeps_each_topics_schema(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/odom", "nav_msgs/msg/Odometry")
        writer.add_topic("/empty", "geometry_msgs/msg/WrenchStamped")
        writer.write("/odom", _odometry(1), 5)
    contents = read_bag_once(tmp_path / "bag", ())
    store = get_typestore(Stores.ROS2_JAZZY)
    assert contents.schemas == {name: store.generate_msgdef(type_name, ros_version=2)[0].encode() for name, type_name
                                in (("/odom", "nav_msgs/msg/Odometry"), ("/empty", "geometry_msgs/msg/WrenchStamped"))}
