"""The frame tree and the transform/path encoders of ea_ros.frames, checked against rosbags and rclpy.

Every payload is decoded by rosbags' Jazzy type store (``deserialize_cdr``, an outside CDR implementation that
knows tf2_msgs, which rclpy here does not) and must hold exactly the frames, stamps and floats put in; rosbags
re-serializing the decoded message must give the same bytes (canonical CDR).  The poses fed to the /tf
encoders come the way the graph carries them: an rclpy message, serialized by rclpy, decoded by the graph's
own layout (ea_ros.protocol) into the float vector, so a wrong ODOM_*/SETPOINT_* slice shows as a wrong
transform.  nav_msgs/Path is decoded by rclpy too.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from ea_ros.frames import (
    BASE_FRAME,
    FRAME_TREE,
    FRAMES,
    ODOM_FRAME,
    PATH_TYPE,
    REFERENCE_FRAME,
    TF_TYPE,
    TRUTH_FRAME,
    WORLD_FRAME,
    FrameLink,
    TransformLayout,
    chain_to_root,
    encode_path,
    link_of,
    tf_from_ground_truth,
    tf_from_odometry,
    tf_from_setpoint,
    tf_static_payload,
)
from ea_ros.protocol import layouts
from ea_ros.topics import BY_NAME
from geometry_msgs.msg import Transform, Twist
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

STORE = get_typestore(Stores.ROS2_JAZZY)
NS = 1_000_000_000


def _decode_tf(payload: bytes) -> list[tuple[str, str, int, list[float]]]:
    """(parent, child, stamp ns, [tx, ty, tz, qx, qy, qz, qw]) of each transform, by rosbags; and canonical."""
    msg = STORE.deserialize_cdr(payload, TF_TYPE)
    assert bytes(STORE.serialize_cdr(msg, TF_TYPE)) == payload, "not the canonical CDR rosbags writes"
    out = []
    for t in msg.transforms:
        tr, rot = t.transform.translation, t.transform.rotation
        out.append((t.header.frame_id, t.child_frame_id, t.header.stamp.sec * NS + t.header.stamp.nanosec,
                    [tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w]))
    return out


# ----------------------------------------------------------------------------------------------- the tree


def test_frame_tree_is_rep105_and_every_frame_resolves_to_world() -> None:
    assert {(lk.parent, lk.child) for lk in FRAME_TREE} == {
        (WORLD_FRAME, ODOM_FRAME), (ODOM_FRAME, BASE_FRAME), (WORLD_FRAME, TRUTH_FRAME), (WORLD_FRAME, REFERENCE_FRAME)}
    assert (WORLD_FRAME, BASE_FRAME, TRUTH_FRAME, REFERENCE_FRAME) == ("world", "base_link", "base_link_truth",
                                                                        "reference")
    assert [lk.child for lk in FRAME_TREE if lk.static] == [ODOM_FRAME]  # only world -> odom is fixed
    for frame in FRAMES:
        assert chain_to_root(frame)[-1] == WORLD_FRAME, frame
    assert chain_to_root(BASE_FRAME) == (BASE_FRAME, ODOM_FRAME, WORLD_FRAME)
    assert len(set(FRAMES)) == len(FRAMES)
    for link in FRAME_TREE:  # a dynamic link's pose comes from a graph topic carrying a pose
        assert link_of(link.child) is link
        if not link.static:
            assert BY_NAME[link.source].type_name in ("nav_msgs/msg/Odometry",
                                                      "trajectory_msgs/msg/MultiDOFJointTrajectory")
    with pytest.raises(ValueError, match=r"'map'.*not in the frame tree"):
        chain_to_root("map")
    with pytest.raises(ValueError, match="loops: a -> b -> a"):
        chain_to_root("a", [FrameLink("b", "a", False, "", ""), FrameLink("a", "b", False, "", "")])
    with pytest.raises(KeyError, match="'world' is not a child"):
        link_of(WORLD_FRAME)


# ------------------------------------------------------------------------------------------- /tf payloads


def _odometry_message(stamp_ns: int, position: tuple[float, float, float],
                      xyzw: tuple[float, float, float, float]) -> Odometry:
    msg = Odometry()
    msg.header.stamp = Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS)
    msg.header.frame_id, msg.child_frame_id = "world", "base_link"
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = position
    q.x, q.y, q.z, q.w = xyzw
    msg.twist.twist.linear.x = 9.0  # elsewhere in the vector: must not leak into the transform
    msg.pose.covariance[0] = 7.0
    return msg


def test_tf_of_odometry_and_ground_truth_is_the_message_pose() -> None:
    stamp = 12 * NS + 345_000_000
    msg = _odometry_message(stamp, (1.25, -2.5, 3.75), (0.1, -0.2, 0.3, 0.927))
    decoded_stamp, vector = layouts()["odom"].decode(serialize_message(msg))  # as the graph carries it
    assert decoded_stamp == stamp
    pose = [1.25, -2.5, 3.75, 0.1, -0.2, 0.3, 0.927]
    assert _decode_tf(tf_from_odometry(stamp, vector)) == [(ODOM_FRAME, BASE_FRAME, stamp, pose)]
    assert _decode_tf(tf_from_ground_truth(stamp, vector)) == [(WORLD_FRAME, TRUTH_FRAME, stamp, pose)]


def test_tf_of_a_setpoint_is_the_trajectory_point_transform() -> None:
    stamp = 3 * NS + 7
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = Time(sec=3, nanosec=7)
    msg.header.frame_id, msg.joint_names = "world", ["base_link"]
    point = MultiDOFJointTrajectoryPoint()
    transform = Transform()
    transform.translation.x, transform.translation.y, transform.translation.z = 4.0, 5.0, -6.0
    transform.rotation.x, transform.rotation.y, transform.rotation.z, transform.rotation.w = 0.0, 0.6, 0.0, 0.8
    velocity, acceleration = Twist(), Twist()
    velocity.linear.x, acceleration.angular.z = 11.0, 12.0
    point.transforms, point.velocities, point.accelerations = [transform], [velocity], [acceleration]
    msg.points = [point]
    _, setpoint = layouts()["reference"].decode(serialize_message(msg))
    assert _decode_tf(tf_from_setpoint(stamp, setpoint)) == [
        (WORLD_FRAME, REFERENCE_FRAME, stamp, [4.0, 5.0, -6.0, 0.0, 0.6, 0.0, 0.8])]


def test_tf_static_is_world_to_odom_identity() -> None:
    assert _decode_tf(tf_static_payload()) == [(WORLD_FRAME, ODOM_FRAME, 0, [0, 0, 0, 0, 0, 0, 1.0])]


_names = st.text(st.characters(codec="utf-8", exclude_characters="\x00", exclude_categories=("Cs",)), max_size=12)
_floats = st.floats(allow_nan=False, width=64)


@settings(max_examples=25, deadline=None)
@given(links=st.lists(st.tuples(_names, _names), min_size=1, max_size=4),
       stamp=st.integers(-(2**31) * NS, 2**31 * NS - 1), data=st.data())
def test_transform_layout_of_any_links_round_trips_through_rosbags(links: list[tuple[str, str]], stamp: int,
                                                                   data: st.DataObject) -> None:
    poses = np.array(data.draw(st.lists(st.lists(_floats, min_size=7, max_size=7), min_size=len(links),
                                        max_size=len(links))))
    layout = TransformLayout(links)
    payload = layout.encode(stamp, poses)
    assert len(payload) == layout.nbytes
    decoded = _decode_tf(payload)
    assert [(p, c) for p, c, _, _ in decoded] == links
    assert all(s == stamp for _, _, s, _ in decoded)
    np.testing.assert_array_equal(np.array([v for _, _, _, v in decoded]), poses)


def test_transform_errors_name_the_problem() -> None:
    layout = TransformLayout([("world", "a"), ("world", "b")])
    with pytest.raises(ValueError, match=r"world->a, world->b.*\(2, 7\).*got \(7,\)"):
        layout.encode(0, np.zeros(7))
    with pytest.raises(ValueError, match=r"stamp_ns=.*int32"):
        layout.encode(2**31 * NS, np.zeros((2, 7)))
    with pytest.raises(ValueError, match="NUL"):
        TransformLayout([("world", "a\x00b")])
    with pytest.raises(ValueError, match="at least one"):
        TransformLayout([])


# ------------------------------------------------------------------------------------------------- Path


@pytest.mark.parametrize("frame_id", ["world", "w", "map_1", "ab"])  # every string length mod 4 (alignment)
@pytest.mark.parametrize("n", [0, 1, 2, 5])
def test_path_round_trips_through_rosbags_and_rclpy(frame_id: str, n: int) -> None:
    rng = np.random.default_rng(n)
    stamps = np.arange(n, dtype=np.int64) * 50_000_000 + 1
    poses = rng.normal(size=(n, 7))
    payload = encode_path(9 * NS + 1, stamps, poses, frame_id)
    msg = STORE.deserialize_cdr(payload, PATH_TYPE)
    assert bytes(STORE.serialize_cdr(msg, PATH_TYPE)) == payload
    assert (msg.header.frame_id, msg.header.stamp.sec, msg.header.stamp.nanosec) == (frame_id, 9, 1)
    ros = deserialize_message(payload, Path)
    assert len(msg.poses) == len(ros.poses) == n
    for i, (a, b) in enumerate(zip(msg.poses, ros.poses, strict=True)):
        assert a.header.frame_id == b.header.frame_id == frame_id
        assert a.header.stamp.sec * NS + a.header.stamp.nanosec == stamps[i]
        assert b.header.stamp.sec * NS + b.header.stamp.nanosec == stamps[i]
        p, q = b.pose.position, b.pose.orientation
        assert [p.x, p.y, p.z, q.x, q.y, q.z, q.w] == poses[i].tolist()
        p, q = a.pose.position, a.pose.orientation
        assert [p.x, p.y, p.z, q.x, q.y, q.z, q.w] == poses[i].tolist()


def test_path_errors_name_the_problem() -> None:
    with pytest.raises(ValueError, match=r"3 stamps need poses of shape \(3, 7\)"):
        encode_path(0, np.zeros(3), np.zeros((2, 7)))
    with pytest.raises(ValueError, match="does not fit"):
        encode_path(0, np.array([2**31 * NS]), np.zeros((1, 7)))


def test_frames_module_is_ros_free() -> None:
    probe = ("import sys, ea_ros.frames\n"
             "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'builtin_interfaces') "
             "or m.split('.')[0].endswith('_msgs')))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
