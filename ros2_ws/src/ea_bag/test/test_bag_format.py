"""Tests for ea_bag (ported from ea_bringup.bag's tests): rosbag2 Jazzy MCAP bags, read back by mcap-ros2 and
by rosbags.

No DDS and no ROS context: only rclpy.serialization and the generated message classes are used. Write and read
rates are a benchmark, not a test: ``bench_extra.bag_figures`` in scripts/bench_extra.py.
"""

from __future__ import annotations

import array
import contextlib
import dataclasses
import json
import os
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
import yaml
from builtin_interfaces.msg import Duration, Time
from ea_bag import (
    DEFAULT_QOS_PROFILE,
    LIBRARY,
    BagError,
    BagExistsError,
    BagNotWritableError,
    BagWriter,
    bag_is_complete,
    canonical_cdr,
    message_definition,
    read_bag,
    read_bag_metadata,
    read_bag_once,
    recover_bag,
    topic_message_counts,
    type_description_hash,
)
from ea_bag.interfaces import _interface_file
from ea_bag.write import _yaml_dump
from geometry_msgs.msg import Transform, Twist, WrenchStamped
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Log, Parameter, ParameterEvent, ParameterType, ParameterValue
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

T0 = 1_700_000_000_000_000_000  # ns since epoch
TOPICS = {
    "/odom": "nav_msgs/msg/Odometry",
    "/imu": "sensor_msgs/msg/Imu",
    "/wrench": "geometry_msgs/msg/WrenchStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
    "/rosout": "rcl_interfaces/msg/Log",
}
RUN_CONFIG = {
    "preset": "paper_code",
    "seed": "42",
    "git_revision": "6e1184c",
    "controller.kp": "[4.0, 4.0, 6.0]",
    "note": "quotes ' \" and colons: fine\nnewline too",
}


def _stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def make_messages(i: int, t_ns: int) -> dict[str, object]:
    """One message per topic, with values that depend on i."""
    odom = Odometry()
    odom.header.stamp = _stamp(t_ns)
    odom.header.frame_id = "world"
    odom.child_frame_id = "base_link"
    odom.pose.pose.position.x = 0.1 * i
    odom.pose.pose.position.y = -0.2 * i
    odom.pose.pose.position.z = 1.0 + 0.01 * i
    odom.pose.pose.orientation.w = float(np.cos(0.01 * i))
    odom.pose.pose.orientation.z = float(np.sin(0.01 * i))
    odom.pose.covariance = [float(k + i) for k in range(36)]
    odom.twist.twist.linear.x = 0.5 + i
    odom.twist.twist.angular.z = -0.25 * i
    odom.twist.covariance = [float(-k) for k in range(36)]

    imu = Imu()
    imu.header.stamp = _stamp(t_ns)
    imu.header.frame_id = "imu_link"
    imu.orientation.w = 1.0
    imu.angular_velocity.x = 0.001 * i
    imu.linear_acceleration.z = 9.80665 + 1e-3 * i
    imu.orientation_covariance = [1e-4 * (k + 1) for k in range(9)]
    imu.angular_velocity_covariance = [2e-4] * 9
    imu.linear_acceleration_covariance = [-1.0] + [0.0] * 8

    wrench = WrenchStamped()
    wrench.header.stamp = _stamp(t_ns)
    wrench.header.frame_id = "base_link"
    wrench.wrench.force.z = 14.715 + 0.1 * i
    wrench.wrench.torque.x = 1e-3 * i
    wrench.wrench.torque.y = -2e-3 * i

    clock = Clock()
    clock.clock = _stamp(t_ns)

    traj = MultiDOFJointTrajectory()
    traj.header.stamp = _stamp(t_ns)
    traj.header.frame_id = "world"
    traj.joint_names = ["base_link"]
    for k in range(3):
        point = MultiDOFJointTrajectoryPoint()
        tf = Transform()
        tf.translation.x = float(i + k)
        tf.rotation.w = 1.0
        point.transforms = [tf]
        vel = Twist()
        vel.linear.x = 0.5 * k
        acc = Twist()
        acc.angular.z = -0.1 * k
        point.velocities = [vel]
        point.accelerations = [acc]
        point.time_from_start = Duration(sec=k, nanosec=10_000_000 * i)
        traj.points.append(point)

    event = ParameterEvent()
    event.stamp = _stamp(t_ns)
    event.node = "/ea_controller"
    event.new_parameters = [
        Parameter(name="kp", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=4.0 + i)),
        Parameter(
            name="axes",
            value=ParameterValue(
                type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=["x", "y", "z"]
            ),
        ),
    ]
    event.changed_parameters = [
        Parameter(
            name="gains",
            value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[1.0, 2.0, 3.0 + i]
            ),
        ),
        Parameter(
            name="enabled", value=ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=bool(i % 2))
        ),
        Parameter(name="count", value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=-i)),
    ]

    log = Log()
    log.stamp = _stamp(t_ns)
    log.level = Log.INFO
    log.name = "ea_controller"
    log.msg = f"step {i}: ünïcödé ok"
    log.file = "controller.py"
    log.function = "step"
    log.line = 100 + i

    return {
        "/odom": odom,
        "/imu": imu,
        "/wrench": wrench,
        "/clock": clock,
        "/reference": traj,
        "/parameter_events": event,
        "/rosout": log,
    }


# topic -> how many of the first N steps publish on it (every k-th step)
EVERY = {
    "/odom": 1,
    "/imu": 1,
    "/wrench": 1,
    "/clock": 1,
    "/reference": 5,
    "/parameter_events": 10,
    "/rosout": 4,
}
QOS = {
    "/clock": {"reliability": "best_effort"},
    "/parameter_events": {"durability": "transient_local", "depth": 1},
}


def write_sample_bag(bag_dir: Path, steps: int = 40, **kwargs) -> dict[str, list[tuple[int, object]]]:
    """Write the sample bag; returns topic -> [(log_time, rclpy message)]."""
    written: dict[str, list[tuple[int, object]]] = {t: [] for t in TOPICS}
    with BagWriter(bag_dir, metadata=RUN_CONFIG, **kwargs) as writer:
        for topic, type_name in TOPICS.items():
            writer.add_topic(topic, type_name, QOS.get(topic))
        for i in range(steps):
            t_ns = T0 + i * 4_000_000  # 250 Hz
            msgs = make_messages(i, t_ns)
            for topic, msg in msgs.items():
                if i % EVERY[topic] == 0:
                    log_time = t_ns + 1000  # "received" 1 us later
                    if topic == "/imu":  # exercise the bytes path
                        writer.write(topic, serialize_message(msg), log_time, publish_time_ns=t_ns)
                    else:
                        writer.write(topic, msg, log_time, publish_time_ns=t_ns)
                    written[topic].append((log_time, msg))
    return written


# ---------------------------------------------------------------------------------------------------
# Comparison helpers: turn rclpy / mcap-ros2 dynamic / rosbags messages into plain Python values
# ---------------------------------------------------------------------------------------------------


def plain(value):
    if hasattr(value, "get_fields_and_field_types"):  # rclpy message
        return {name: plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):  # rosbags message
        return {
            f.name: plain(getattr(value, f.name))
            for f in dataclasses.fields(value)
            if not f.name.startswith("__") and not f.name.isupper()
        }  # skip __msgtype__, constants
    if hasattr(value, "__slots__") and hasattr(value, "_full_text"):  # mcap_ros2 dynamic message
        return {name: plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, bytes):
        return list(value)
    if isinstance(value, list | tuple | np.ndarray | array.array):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


@pytest.fixture(scope="module")
def sample_bag(tmp_path_factory):
    bag_dir = tmp_path_factory.mktemp("bags") / "sample_run"
    written = write_sample_bag(bag_dir)
    return bag_dir, written


# ---------------------------------------------------------------------------------------------------
# Round trips
# ---------------------------------------------------------------------------------------------------


def test_layout_and_counts(sample_bag):
    bag_dir, written = sample_bag
    assert sorted(p.name for p in bag_dir.iterdir()) == ["metadata.yaml", "sample_run_0.mcap"]
    expected = {t: len(v) for t, v in written.items()}
    assert topic_message_counts(bag_dir) == expected
    assert expected["/reference"] == 8 and expected["/parameter_events"] == 4 and expected["/odom"] == 40


def test_read_back_with_mcap_ros2(sample_bag):
    bag_dir, written = sample_bag
    got: dict[str, list[tuple[int, object]]] = {t: [] for t in TOPICS}
    last_time = -1
    for topic, type_name, log_time, msg in read_bag(bag_dir):
        assert type_name == TOPICS[topic]
        assert log_time >= last_time
        last_time = log_time
        got[topic].append((log_time, msg))
    for topic in TOPICS:
        assert len(got[topic]) == len(written[topic]), topic
        for (t_got, m_got), (t_exp, m_exp) in zip(got[topic], written[topic], strict=True):
            assert t_got == t_exp
            assert plain(m_got) == plain(m_exp), topic
    # a few spot checks on the dynamic objects themselves
    odom = got["/odom"][3][1]
    assert odom.child_frame_id == "base_link"
    assert odom.pose.pose.position.x == pytest.approx(0.3)
    assert list(odom.pose.covariance)[:3] == [3.0, 4.0, 5.0]
    assert got["/parameter_events"][1][1].new_parameters[0].value.double_value == 14.0
    assert got["/rosout"][0][1].msg == "step 0: ünïcödé ok"


def test_read_back_with_rosbags(sample_bag):
    """Independent reader: rosbags parses metadata.yaml and the MCAP, deserializes with its Jazzy store."""
    bag_dir, written = sample_bag
    typestore = get_typestore(Stores.ROS2_JAZZY)
    got: dict[str, list[tuple[int, object]]] = {t: [] for t in TOPICS}
    with RosbagsReader(bag_dir) as reader:
        assert reader.message_count == sum(len(v) for v in written.values())
        assert reader.ros_distro == "jazzy"
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == set(TOPICS)
        for topic, conn in conns.items():
            assert conn.msgtype == TOPICS[topic]
            assert conn.msgcount == len(written[topic])
            assert conn.digest == type_description_hash(TOPICS[topic])
            assert conn.ext.serialization_format == "cdr"
            assert conn.msgdef.data == message_definition(TOPICS[topic])
        qos_clock = conns["/clock"].ext.offered_qos_profiles[0]
        assert qos_clock.reliability.name == "BEST_EFFORT"
        assert qos_clock.durability.name == "VOLATILE"
        qos_events = conns["/parameter_events"].ext.offered_qos_profiles[0]
        assert qos_events.durability.name == "TRANSIENT_LOCAL" and qos_events.depth == 1
        for conn, timestamp, raw in reader.messages():
            got[conn.topic].append((timestamp, typestore.deserialize_cdr(raw, conn.msgtype)))
    for topic in TOPICS:
        assert [t for t, _ in got[topic]] == [t for t, _ in written[topic]]
        for (_, m_got), (_, m_exp) in zip(got[topic], written[topic], strict=True):
            assert plain(m_got) == plain(m_exp), topic


def test_reading_needs_no_ros(sample_bag):
    """read_bag & co. work with rclpy and every message package unimportable."""
    import subprocess
    import sys

    bag_dir, written = sample_bag
    script = (
        "import sys\n"
        "for m in ('rclpy', 'rosidl_generator_py', *(t.split('/')[0] for t in sys.argv[2:])):\n"
        "    sys.modules[m] = None\n"
        "from ea_bag import read_bag, read_bag_metadata, topic_message_counts\n"
        "n = sum(1 for _ in read_bag(sys.argv[1]))\n"
        "assert read_bag_metadata(sys.argv[1])['ea_run_config']['seed'] == '42'\n"
        "print(n, sum(topic_message_counts(sys.argv[1]).values()))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(bag_dir), *TOPICS.values()],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    total = sum(len(v) for v in written.values())
    assert done.stdout.split() == [str(total), str(total)]


def test_rosbags_types_from_bag_schema(sample_bag):
    """The schema text alone is enough for rosbags to build the types (what a tool without the
    interface packages does) and they match the Jazzy store field for field."""
    bag_dir, _ = sample_bag
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(bag_dir) as reader:
        for conn in reader.connections:
            types = get_types_from_msg(conn.msgdef.data, conn.msgtype)
            assert conn.msgtype in types
            for name, (_consts, fields) in types.items():
                if name in jazzy.fielddefs:
                    assert [f[0] for f in fields] == [f[0] for f in jazzy.fielddefs[name][1]], name


def test_payloads_are_canonical_rclpy_cdr(sample_bag):
    bag_dir, written = sample_bag
    with open(bag_dir / "sample_run_0.mcap", "rb") as f:
        reader = make_reader(f)
        raw = [(c.topic, m.data, m.publish_time, m.sequence) for _, c, m in reader.iter_messages()]
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    for topic, type_name in TOPICS.items():
        payloads = [r[1] for r in raw if r[0] == topic]
        for payload, (_, msg) in zip(payloads, written[topic], strict=True):
            rclpy_bytes = serialize_message(msg)
            # the stored payload is rclpy's CDR with padding zeroed and the over-estimated tail cut:
            assert payload == canonical_cdr(type_name, rclpy_bytes)
            assert len(payload) <= len(rclpy_bytes)
            assert deserialize_message(payload, type(msg)) == msg
            # ... which is byte for byte what an independent serializer (rosbags) writes
            assert payload == jazzy.serialize_cdr(jazzy.deserialize_cdr(payload, type_name), type_name), topic
    first_odom = next(r for r in raw if r[0] == "/odom")
    assert first_odom[2] == T0  # publish time kept separately from log time
    assert {r[3] for r in raw} == {0}


def test_canonical_cdr_edge_cases():
    """Padding after odd-length strings before 8-byte sequences, empty and non-empty sequences,
    fixed arrays, bytes, nested sequences: the walk must agree with rclpy's layout exactly."""
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    values = [
        ParameterValue(type=ParameterType.PARAMETER_BYTE_ARRAY, byte_array_value=[b"\x01", b"\xff", b"\x00"]),
        ParameterValue(type=ParameterType.PARAMETER_BOOL_ARRAY, bool_array_value=[True, False, True]),
        ParameterValue(type=ParameterType.PARAMETER_INTEGER_ARRAY, integer_array_value=[-(2**62), 7]),
        ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.5, -1e300]),
        ParameterValue(string_value="odd", string_array_value=["a", "bb", "ccc", ""]),
        ParameterValue(),
    ]
    for k in range(len(values) + 1):
        event = ParameterEvent(
            node="/n" * k,
            new_parameters=[Parameter(name="p" * (j + 1), value=v) for j, v in enumerate(values[:k])],
        )
        event.deleted_parameters = [Parameter(name="x" * k)]
        rclpy_bytes = serialize_message(event)
        canonical = canonical_cdr("rcl_interfaces/msg/ParameterEvent", rclpy_bytes)
        assert deserialize_message(canonical, ParameterEvent) == event
        ref = jazzy.serialize_cdr(
            jazzy.deserialize_cdr(canonical, "rcl_interfaces/msg/ParameterEvent"),
            "rcl_interfaces/msg/ParameterEvent",
        )
        assert canonical == ref, k
    with pytest.raises(BagError, match="not a CDR-serialized"):
        canonical_cdr("nav_msgs/msg/Odometry", serialize_message(Clock()))


# ---------------------------------------------------------------------------------------------------
# MCAP structure: profile, schemas, channels, metadata records
# ---------------------------------------------------------------------------------------------------


def test_mcap_header_schema_and_channels(sample_bag):
    bag_dir, _ = sample_bag
    with open(bag_dir / "sample_run_0.mcap", "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == "ros2"
    assert header.library == LIBRARY and "mcap-python" in header.library
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == set(TOPICS.values())
    assert {s.encoding for s in schemas.values()} == {"ros2msg"}
    assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    odom_text = schemas["nav_msgs/msg/Odometry"].data.decode()
    sep = "=" * 80 + "\n"
    # the fields of the root type, then each type it uses (depth-first, each once), from rosbags' Jazzy store
    assert odom_text.startswith("std_msgs/Header header\nstring child_frame_id\n"
                                "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
                                + sep + "MSG: std_msgs/Header\n")
    names = [block.split("\n", 1)[0] for block in odom_text.split(sep)[1:]]
    assert names == [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: geometry_msgs/PoseWithCovariance",
        "MSG: geometry_msgs/Pose",
        "MSG: geometry_msgs/Point",
        "MSG: geometry_msgs/Quaternion",
        "MSG: geometry_msgs/TwistWithCovariance",
        "MSG: geometry_msgs/Twist",
        "MSG: geometry_msgs/Vector3",
    ]
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    for name, schema in schemas.items():
        assert schema.data.decode() == jazzy.generate_msgdef(name, ros_version=2)[0], name
    event_text = schemas["rcl_interfaces/msg/ParameterEvent"].data.decode()
    assert (
        "MSG: rcl_interfaces/Parameter\n" in event_text
        and "MSG: rcl_interfaces/ParameterValue\n" in event_text
    )
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
        qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert isinstance(qos, list) and len(qos) == 1
        assert set(qos[0]) == set(DEFAULT_QOS_PROFILE)
    clock = next(c for c in summary.channels.values() if c.topic == "/clock")
    assert clock.metadata["offered_qos_profiles"].startswith(
        "- history: unknown\n  depth: 0\n  reliability: best_effort"
    )


def _rosidl_hash(type_name: str) -> str:
    """The RIHS01 hash rosidl_generator_type_description wrote into the installed share/<pkg>/msg/<Type>.json (what
    rcl compiles into the type support and advertises on the graph)."""
    pkg, ns, name = type_name.split("/")
    data = json.loads(_interface_file(pkg, ns, name, ".json").read_text(encoding="utf-8"))
    return next(h["hash_string"] for h in data["type_hashes"] if h["type_name"] == type_name)


def test_type_hashes_are_rosbags_and_rosidls():
    """The recorded hash is rosbags' (the source) and equals the one rosidl generated for the installed packages."""
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    for type_name in TOPICS.values():
        assert type_description_hash(type_name) == jazzy.hash_rihs01(type_name) == _rosidl_hash(type_name), type_name
        assert type_description_hash(type_name).startswith("RIHS01_")
    with pytest.raises(BagError, match="not in rosbags' ROS 2 Jazzy type store"):
        type_description_hash("ea_nowhere/msg/Missing")
    with pytest.raises(BagError, match="not in rosbags' ROS 2 Jazzy type store"):
        message_definition("ea_nowhere/msg/Missing")


def test_metadata_records(sample_bag):
    bag_dir, written = sample_bag
    records = read_bag_metadata(bag_dir)
    assert records["ea_run_config"] == RUN_CONFIG
    serialized = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
    on_disk = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert serialized == on_disk
    assert serialized["message_count"] == sum(len(v) for v in written.values())


def test_add_metadata_and_validation(tmp_path):
    with BagWriter(tmp_path / "b") as writer:
        writer.add_metadata("ea_scores", {"rmse_pos_m": "0.0123"})
        with pytest.raises(TypeError):
            writer.add_metadata("bad", {"x": 1})
        with pytest.raises(BagError, match="reserved"):
            writer.add_metadata("rosbag2", {})
    assert read_bag_metadata(tmp_path / "b")["ea_scores"] == {"rmse_pos_m": "0.0123"}
    with pytest.raises(TypeError, match="str to str"):
        BagWriter(tmp_path / "c", metadata={"seed": 42})
    assert not (tmp_path / "c").exists()


# ---------------------------------------------------------------------------------------------------
# metadata.yaml
# ---------------------------------------------------------------------------------------------------


def test_metadata_yaml(sample_bag):
    bag_dir, written = sample_bag
    text = (bag_dir / "metadata.yaml").read_text()
    info = yaml.safe_load(text)["rosbag2_bagfile_information"]
    assert list(info) == [
        "version",
        "storage_identifier",
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "compression_format",
        "compression_mode",
        "relative_file_paths",
        "files",
        "custom_data",
        "ros_distro",
    ]
    total = sum(len(v) for v in written.values())
    first = min(t for v in written.values() for t, _ in v)
    last = max(t for v in written.values() for t, _ in v)
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == total
    assert info["starting_time"] == {"nanoseconds_since_epoch": first}
    assert info["duration"] == {"nanoseconds": last - first}
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["relative_file_paths"] == ["sample_run_0.mcap"]
    assert info["files"] == [
        {
            "path": "sample_run_0.mcap",
            "starting_time": {"nanoseconds_since_epoch": first},
            "duration": {"nanoseconds": last - first},
            "message_count": total,
        }
    ]
    assert info["custom_data"] is None and info["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    for name, entry in topics.items():
        meta = entry["topic_metadata"]
        assert list(meta) == [
            "name",
            "type",
            "serialization_format",
            "offered_qos_profiles",
            "type_description_hash",
        ]
        assert meta["type"] == TOPICS[name] and meta["serialization_format"] == "cdr"
        assert entry["message_count"] == len(written[name])
        assert meta["type_description_hash"] == type_description_hash(TOPICS[name])
        assert meta["offered_qos_profiles"][0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert (
        topics["/parameter_events"]["topic_metadata"]["offered_qos_profiles"][0]["durability"]
        == "transient_local"
    )
    # yaml-cpp block style, as rosbag2 writes it
    assert text.startswith("rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n")
    assert '\n  compression_format: ""\n' in text
    assert "\n  topics_with_message_count:\n    - topic_metadata:\n        name: /odom\n" in text
    assert "\n        offered_qos_profiles:\n          - history: unknown\n            depth: 0\n" in text
    assert text.endswith("\n  custom_data: ~\n  ros_distro: jazzy")


def test_yaml_scalars_round_trip():
    odd = [
        "",
        "true",
        "null",
        "~",
        "123",
        "1e3",
        "0x1F",
        "-",
        "- x",
        "a: b",
        "#x",
        "x #y",
        " lead",
        "trail ",
        "'q'",
        '"dq"',
        "ü",
        "line\nbreak",
        "yes",
        "on",
        ".inf",
        "/odom",
        "RIHS01_ab",
        "a b",
    ]
    text = _yaml_dump({"k": odd, "m": {s: s for s in odd if s}})
    loaded = yaml.safe_load(text)
    assert loaded["k"] == odd
    assert loaded["m"] == {s: s for s in odd if s}


def test_custom_data_and_empty_bag(tmp_path):
    with BagWriter(tmp_path / "empty", custom_data={"operator": "ci", "n": "1"}) as writer:
        writer.add_topic("/odom", "nav_msgs/msg/Odometry")
    info = yaml.safe_load((tmp_path / "empty" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == {"n": "1", "operator": "ci"}
    assert info["message_count"] == 0 and info["duration"] == {"nanoseconds": 0}
    assert info["starting_time"] == {"nanoseconds_since_epoch": 2**63 - 1}  # rosbag2's time_point::max()
    assert topic_message_counts(tmp_path / "empty") == {"/odom": 0}
    with RosbagsReader(tmp_path / "empty") as reader:
        assert reader.message_count == 0 and [c.topic for c in reader.connections] == ["/odom"]
    assert list(read_bag(tmp_path / "empty")) == []


# ---------------------------------------------------------------------------------------------------
# Refusals and API misuse
# ---------------------------------------------------------------------------------------------------


def test_refuses_non_empty_dir(tmp_path):
    target = tmp_path / "run"
    target.mkdir()
    (target / "old.mcap").write_bytes(b"precious")
    with pytest.raises(BagExistsError, match=r"run.*not empty"):
        BagWriter(target)
    assert sorted(p.name for p in target.iterdir()) == ["old.mcap"]
    assert (target / "old.mcap").read_bytes() == b"precious"


def test_existing_empty_dir_and_parents_are_fine(tmp_path):
    (tmp_path / "empty").mkdir()
    BagWriter(tmp_path / "empty").close()
    BagWriter(tmp_path / "a" / "b" / "c").close()
    assert (tmp_path / "a" / "b" / "c" / "c_0.mcap").is_file()


def test_refuses_unwritable_location(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(BagNotWritableError, match=r"file/run"):
        BagWriter(blocker / "run")
    with pytest.raises(BagExistsError, match="not a directory"):
        BagWriter(blocker)
    if os.geteuid() != 0:  # root ignores permission bits
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        try:
            with pytest.raises(BagNotWritableError, match="ro"):
                BagWriter(ro / "run")
        finally:
            ro.chmod(0o755)


def test_write_misuse(tmp_path):
    writer = BagWriter(tmp_path / "m")
    writer.add_topic("/odom", "nav_msgs/msg/Odometry")
    writer.add_topic("/odom", "nav_msgs/msg/Odometry")  # same type again: no-op
    with pytest.raises(BagError, match="already added"):
        writer.add_topic("/odom", "sensor_msgs/msg/Imu")
    with pytest.raises(BagError, match="unknown topic"):
        writer.write("/nope", Odometry(), T0)
    with pytest.raises(TypeError, match="Odometry"):
        writer.write("/odom", Imu(), T0)
    with pytest.raises(TypeError):
        writer.write("/odom", Odometry(), 1.5)
    with pytest.raises(BagError, match=r"not in rosbags. ROS 2 Jazzy type store"):
        writer.add_topic("/x", "no_such_msgs/msg/Thing")
    with pytest.raises(BagError, match="QoS reliability"):
        writer.add_topic("/y", "std_msgs/msg/String", {"reliability": "sometimes"})
    writer.write("/odom", Odometry(), T0)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(BagError, match="closed"):
        writer.write("/odom", Odometry(), T0)
    assert topic_message_counts(tmp_path / "m") == {"/odom": 1}


def test_close_on_exception_in_with_block(tmp_path):
    with pytest.raises(RuntimeError, match="boom"), BagWriter(tmp_path / "x") as writer:
        writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        writer.write("/clock", Clock(), T0)
        raise RuntimeError("boom")
    assert topic_message_counts(tmp_path / "x") == {"/clock": 1}
    assert (tmp_path / "x" / "metadata.yaml").is_file()


# ---------------------------------------------------------------------------------------------------
# Determinism
# ---------------------------------------------------------------------------------------------------


def test_identical_writes_give_identical_files(tmp_path):
    write_sample_bag(tmp_path / "a" / "run", steps=25)
    write_sample_bag(tmp_path / "b" / "run", steps=25)
    for name in ("run_0.mcap", "metadata.yaml"):
        assert (tmp_path / "a" / "run" / name).read_bytes() == (tmp_path / "b" / "run" / name).read_bytes()


_WRITER_SCRIPT = """
import sys
from rcl_interfaces.msg import Log, Parameter, ParameterEvent, ParameterValue
from ea_bag import BagWriter
junk = [bytes(range(256)) * (k + 1) for k in range(int(sys.argv[2]))]  # disturb the heap differently
with BagWriter(sys.argv[1], metadata={"seed": "7"}) as w:
    w.add_topic("/rosout", "rcl_interfaces/msg/Log")
    w.add_topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent")
    for i in range(50):
        w.write("/rosout", Log(name="n" * (i % 7), msg="m" * (i % 5), line=i), 1000 + i)
        p = Parameter(name="p" * (i % 3 + 1), value=ParameterValue(type=3, double_value=i * 0.5))
        w.write("/parameter_events", ParameterEvent(node="/x" * (i % 4), new_parameters=[p]), 1000 + i)
"""


def test_identical_files_across_processes(tmp_path):
    """rclpy leaves heap bytes in CDR padding; the stored payloads must not depend on them."""
    import subprocess
    import sys

    for k, junk in enumerate((0, 40)):
        out = tmp_path / str(k) / "run"
        subprocess.run([sys.executable, "-c", _WRITER_SCRIPT, str(out), str(junk)], check=True, timeout=120)
    for name in ("run_0.mcap", "metadata.yaml"):
        assert (tmp_path / "0" / "run" / name).read_bytes() == (tmp_path / "1" / "run" / name).read_bytes()


# ---------------------------------------------------------------------------------------------------
# Crashes: truncated files and recovery
# ---------------------------------------------------------------------------------------------------


def _crash_copy(tmp_path: Path, steps: int = 400) -> tuple[Path, int, dict[str, int]]:
    """Write with small chunks, copy the file mid-recording (what a killed writer leaves), cut the copy
    inside its last chunk. Returns (crashed bag dir, messages in complete chunks, their per-topic counts)."""
    live = tmp_path / "live"
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    writer = BagWriter(live, metadata=RUN_CONFIG, chunk_size=16 * 1024)
    for topic, type_name in TOPICS.items():
        writer.add_topic(topic, type_name, QOS.get(topic))
    for i in range(steps):
        t_ns = T0 + i * 4_000_000
        for topic, msg in make_messages(i, t_ns).items():
            if i % EVERY[topic] == 0:
                writer.write(topic, msg, t_ns)
    data = (live / "live_0.mcap").read_bytes()  # writer still open: no summary, no footer
    assert not (live / "metadata.yaml").exists()
    writer.close()
    with open(live / "live_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
        chunk_indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    complete = [c for c in chunk_indexes if c.chunk_start_offset + c.chunk_length <= len(data)]
    assert 3 <= len(complete) < len(chunk_indexes)
    # cut 100 bytes into the chunk after the last complete one (a torn write)
    last = complete[-1]
    cut = last.chunk_start_offset + last.chunk_length + 100
    cut = min(cut, len(data))
    (crashed / "crashed_0.mcap").write_bytes(data[:cut])
    expected: dict[str, int] = {t: 0 for t in TOPICS}
    topic_of = {cid: c.topic for cid, c in summary.channels.items()}
    with open(live / "live_0.mcap", "rb") as f:
        for index in complete:  # messages inside the complete chunks, by reading those chunks
            f.seek(index.chunk_start_offset + 1 + 8)
            for record in breakup_chunk(Chunk.read(ReadDataStream(f))):
                if isinstance(record, Message):
                    expected[topic_of[record.channel_id]] += 1
    return crashed, sum(expected.values()), expected


def test_truncated_file_readable_with_non_seeking_reader(tmp_path):
    crashed, n_expected, per_topic = _crash_copy(tmp_path)
    path = crashed / "crashed_0.mcap"
    # How: mcap's NonSeekingReader in file order yields every message of every complete chunk, then
    # raises at the torn record (EndOfFile, or struct.error when the cut falls inside a record header);
    # log_time_order=True would sort everything first and so raise before yielding anything.
    got = []
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
        with pytest.raises((EndOfFile, struct.error)):
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                got.append((channel.topic, message.log_time, decoded))
    assert len(got) == n_expected
    assert got[0][0] in TOPICS and got[0][2] is not None
    # the module's helpers do the same
    assert len(list(read_bag(crashed, tolerate_truncation=True))) == n_expected
    with pytest.raises(BagError, match="recover_bag"):
        list(read_bag(crashed))
    assert topic_message_counts(crashed) == per_topic
    assert read_bag_metadata(crashed)["ea_run_config"] == RUN_CONFIG


def test_recover_bag(tmp_path):
    crashed, n_expected, per_topic = _crash_copy(tmp_path)
    counts = recover_bag(crashed)
    assert counts == per_topic and sum(counts.values()) == n_expected
    assert sorted(p.name for p in crashed.iterdir()) == [
        "crashed_0.mcap",
        "crashed_0.mcap.orig",
        "metadata.yaml",
    ]
    # complete again: summary, statistics, metadata.yaml; readable by both readers
    assert topic_message_counts(crashed) == per_topic
    assert len(list(read_bag(crashed))) == n_expected
    records = read_bag_metadata(crashed)
    assert records["ea_run_config"] == RUN_CONFIG
    assert yaml.safe_load(records["rosbag2"]["serialized_metadata"])["message_count"] == n_expected
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with RosbagsReader(crashed) as reader:
        assert reader.message_count == n_expected
        assert {c.topic: c.msgcount for c in reader.connections} == per_topic
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert qos["/clock"].reliability.name == "BEST_EFFORT"
        for conn, _, raw in reader.messages():
            typestore.deserialize_cdr(raw, conn.msgtype)
        digests = {c.topic: c.digest for c in reader.connections}
    assert digests == {t: type_description_hash(ty) for t, ty in TOPICS.items()}
    info = yaml.safe_load((crashed / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == ["crashed_0.mcap"] and info["message_count"] == n_expected
    # idempotent on a now-complete bag; the first original stays the backup
    orig = (crashed / "crashed_0.mcap.orig").read_bytes()
    assert recover_bag(crashed) == per_topic
    assert (crashed / "crashed_0.mcap.orig").read_bytes() == orig


def test_recover_intact_bag_keeps_everything(tmp_path, sample_bag):
    bag_dir, written = sample_bag
    copy = tmp_path / "sample_run"
    shutil.copytree(bag_dir, copy)
    counts = recover_bag(copy, keep_original=False)
    assert counts == {t: len(v) for t, v in written.items()}
    assert sorted(p.name for p in copy.iterdir()) == ["metadata.yaml", "sample_run_0.mcap"]
    assert (copy / "metadata.yaml").read_text() == (bag_dir / "metadata.yaml").read_text()
    a = [(t, ty, lt, plain(m)) for t, ty, lt, m in read_bag(bag_dir)]
    b = [(t, ty, lt, plain(m)) for t, ty, lt, m in read_bag(copy)]
    assert a == b


# ---------------------------------------------------------------------------------------------------
# read_bag_once: one pass, checked against mcap-python's own readers
# ---------------------------------------------------------------------------------------------------


def _mcap_reference(path: Path) -> tuple[dict[str, list[tuple[int, int, bytes]]], dict[str, dict[str, str]]]:
    """Messages per topic in log-time order and metadata records, read by mcap-python's seeking reader."""
    messages: dict[str, list[tuple[int, int, bytes]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for channel in reader.get_summary().channels.values():
            messages.setdefault(channel.topic, [])
        for _, channel, message in reader.iter_messages(log_time_order=True):
            messages[channel.topic].append((message.log_time, message.publish_time, bytes(message.data)))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return messages, metadata


def test_read_bag_once_complete(sample_bag):
    bag_dir, written = sample_bag
    contents = read_bag_once(bag_dir)
    expected, metadata = _mcap_reference(bag_dir / "sample_run_0.mcap")
    assert contents.complete and bag_is_complete(bag_dir)
    assert contents.bag_dir == bag_dir
    assert contents.metadata == metadata and contents.metadata["ea_run_config"] == RUN_CONFIG
    assert contents.counts == {t: len(v) for t, v in written.items()}
    assert contents.types == TOPICS
    assert contents.messages == expected
    # the separate thin functions give the same
    assert topic_message_counts(bag_dir) == contents.counts
    assert read_bag_metadata(bag_dir) == contents.metadata
    # topic selection: only the wanted payloads; counts and types still cover every channel
    some = read_bag_once(bag_dir, ["/odom", "/rosout", "/not_recorded"])
    assert some.messages == {"/odom": expected["/odom"], "/rosout": expected["/rosout"], "/not_recorded": []}
    assert some.counts == contents.counts and some.types == contents.types and some.metadata == metadata
    assert read_bag_once(bag_dir, ()).messages == {}
    with pytest.raises(TypeError, match="string"):
        read_bag_once(bag_dir, "/odom")


def test_read_bag_once_many_chunks_and_unsorted_log_times(tmp_path):
    """Small chunks (most skipped for a one-topic read) and log times that go backwards within a topic."""
    bag_dir = tmp_path / "unsorted"
    rng = np.random.default_rng(3)
    with BagWriter(bag_dir, chunk_size=2048) as writer:
        writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped")
        writer.add_topic("/never", "geometry_msgs/msg/WrenchStamped")
        for i in range(600):
            t = T0 + int(rng.integers(0, 10**9))  # not monotonic; some ties
            if i % 50 == 0:
                t = T0
            writer.write("/clock", Clock(clock=_stamp(t)), t, publish_time_ns=t + i)
            if i % 7 == 0:
                writer.write("/wrench", WrenchStamped(), t + 1)
    expected, metadata = _mcap_reference(bag_dir / "unsorted_0.mcap")
    with open(bag_dir / "unsorted_0.mcap", "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) > 10
    contents = read_bag_once(bag_dir)
    assert contents.messages == expected and contents.metadata == metadata
    assert contents.counts == {"/clock": 600, "/wrench": 86, "/never": 0}
    only = read_bag_once(bag_dir, ["/wrench"])
    assert only.messages == {"/wrench": expected["/wrench"]}
    log_times = [m[0] for m in contents.messages["/clock"]]
    assert log_times == sorted(log_times) and log_times != [m[0] for m in _file_order(bag_dir, "/clock")]


def _file_order(bag_dir: Path, topic: str) -> list[tuple[int, int, bytes]]:
    with open(next(bag_dir.glob("*.mcap")), "rb") as f:
        return [
            (m.log_time, m.publish_time, bytes(m.data))
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
            if c.topic == topic
        ]


def test_read_bag_once_truncated(tmp_path):
    crashed, n_expected, per_topic = _crash_copy(tmp_path)
    with pytest.raises(BagError, match="recover_bag"):
        read_bag_once(crashed)
    contents = read_bag_once(crashed, tolerate_truncation=True)
    assert not contents.complete and not bag_is_complete(crashed)
    assert contents.counts == per_topic and sum(len(v) for v in contents.messages.values()) == n_expected
    assert contents.metadata["ea_run_config"] == RUN_CONFIG
    assert contents.types == TOPICS
    # reference: mcap's non-seeking reader in file order up to the torn record, then sorted by log time
    reference: dict[str, list[tuple[int, int, bytes]]] = {t: [] for t in TOPICS}
    with open(crashed / "crashed_0.mcap", "rb") as f, contextlib.suppress(EndOfFile, struct.error):
        for _, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
            reference[channel.topic].append((message.log_time, message.publish_time, bytes(message.data)))
    assert contents.messages == {t: sorted(v, key=lambda m: m[0]) for t, v in reference.items()}
    assert topic_message_counts(crashed) == contents.counts
    assert read_bag_metadata(crashed) == contents.metadata
    some = read_bag_once(crashed, ["/odom"], tolerate_truncation=True)
    assert some.messages == {"/odom": contents.messages["/odom"]} and some.counts == per_topic


def test_read_bag_once_cut_before_first_chunk(tmp_path):
    """A writer killed before its first chunk: header and metadata records only, channels unknown."""
    live = tmp_path / "live"
    writer = BagWriter(live, metadata=RUN_CONFIG)
    writer.add_topic("/odom", "nav_msgs/msg/Odometry")
    writer.write("/odom", Odometry(), T0)
    data = (live / "live_0.mcap").read_bytes()
    writer.close()
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "cut_0.mcap").write_bytes(data)
    contents = read_bag_once(tmp_path / "cut", tolerate_truncation=True)
    assert not contents.complete and contents.counts == {} and contents.messages == {}
    assert contents.metadata["ea_run_config"] == RUN_CONFIG


def test_read_bag_once_unchunked_and_corrupt_files(tmp_path):
    """Complete files without chunk indexes are read record by record; a corrupt chunk is refused."""
    from mcap.writer import Writer

    path = tmp_path / "plain" / "plain_0.mcap"
    path.parent.mkdir()
    with open(path, "wb") as f:
        writer = Writer(f, use_chunking=False)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("rosgraph_msgs/msg/Clock", "ros2msg", b"builtin_interfaces/Time clock")
        channel = writer.register_channel("/clock", "cdr", schema)
        writer.add_metadata("ea_run_config", {"seed": "1"})
        for i in range(5):
            writer.add_message(channel, log_time=100 - i, data=serialize_message(Clock()), publish_time=i)
        writer.finish()
    contents = read_bag_once(path.parent)
    assert contents.complete and contents.counts == {"/clock": 5}
    assert [m[0] for m in contents.messages["/clock"]] == [96, 97, 98, 99, 100]
    assert contents.metadata == {"ea_run_config": {"seed": "1"}}
    assert contents.types == {"/clock": "rosgraph_msgs/msg/Clock"}

    bag_dir = tmp_path / "corrupt"
    write_sample_bag(bag_dir, steps=10)
    mcap_path = bag_dir / "corrupt_0.mcap"
    with open(mcap_path, "rb") as f:
        first = min(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    raw = bytearray(mcap_path.read_bytes())
    raw[first.chunk_start_offset + first.chunk_length - 10] ^= 0xFF  # inside the compressed records
    mcap_path.write_bytes(bytes(raw))
    with pytest.raises(BagError, match=r"corrupt_0\.mcap"):
        read_bag_once(bag_dir)
    assert read_bag_once(bag_dir, ()).counts == {t: len(range(0, 10, EVERY[t])) for t in TOPICS}  # index only


def test_canonical_topics_store_bytes_as_given(tmp_path):
    """add_topic(canonical=True): bytes skip the canonicalization walk; message objects do not."""
    odom = make_messages(3, T0)["/odom"]
    rclpy_bytes = serialize_message(odom)
    marked = bytearray(canonical_cdr("nav_msgs/msg/Odometry", rclpy_bytes))
    marked[22] = 0xAB  # a padding byte (after "world\0"): canonicalization would zero it
    assert canonical_cdr("nav_msgs/msg/Odometry", bytes(marked)) != bytes(marked)
    with BagWriter(tmp_path / "c") as writer:
        writer.add_topic("/fast", "nav_msgs/msg/Odometry", canonical=True)
        writer.add_topic("/slow", "nav_msgs/msg/Odometry")
        writer.write("/fast", bytes(marked), T0)
        writer.write("/fast", odom, T0 + 1)
        writer.write("/slow", bytes(marked), T0)
    got = read_bag_once(tmp_path / "c").messages
    assert got["/fast"][0][2] == bytes(marked)
    assert got["/fast"][1][2] == canonical_cdr("nav_msgs/msg/Odometry", rclpy_bytes)
    assert got["/slow"][0][2] == canonical_cdr("nav_msgs/msg/Odometry", bytes(marked))


def test_import_is_ros_free(sample_bag):
    """Importing ea_bag (all modules) and reading + decoding a bag needs neither rclpy nor message packages."""
    import subprocess
    import sys

    bag_dir, written = sample_bag
    script = (
        "import sys\n"
        "for m in ('rclpy', 'rosidl_generator_py', *(t.split('/')[0] for t in sys.argv[2:])):\n"
        "    sys.modules[m] = None\n"
        "import ea_bag, ea_bag.arrays, ea_bag.codec, ea_bag.recover\n"
        "c = ea_bag.read_bag_once(sys.argv[1], ['/odom', '/wrench'])\n"
        "_, stamps, values = ea_bag.topic_arrays(c, '/odom', ea_bag.odometry_layout())\n"
        "print(len(stamps), values.shape[1], sum(c.counts.values()))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(bag_dir), *TOPICS.values()],
        check=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    total = sum(len(v) for v in written.values())
    assert done.stdout.split() == [str(len(written["/odom"])), "85", str(total)]
