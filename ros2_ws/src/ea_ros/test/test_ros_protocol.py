"""The lockstep protocol's wire formats (ea_ros.protocol), checked against rclpy's own serializer.

Done manifest and controller diagnostics: encoded payloads deserialize with rclpy into the documented
DiagnosticArray and decode back exactly (floats bit for bit, NaN included); messages rclpy serializes
decode the same. Stamps: t_k = k dt in integer nanoseconds, off-grid stamps refused. Layouts: one per
fixed-layout topic of the table, with the table's type and the REP-103/105 frames; the message
vectors of ea_model (ODOM_*, IMU_*, SETPOINT_*, WRENCH_* layouts) land in the documented ROS fields.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from ea_controller.diagnostics import (
    D_DELTA_NORM,
    D_DET_CORRELATION,
    D_EA,
    D_EA_CHANGE,
    D_SATURATED,
    D_THRUST_CAPPED,
    DIAGNOSTIC_KEYS,
    DIAGNOSTICS_SIZE,
    diagnostics_vector,
    encode_controller_diagnostics,
)
from ea_model.mixer import wrench_from_vector, wrench_vector
from ea_model.params import VehicleParams
from ea_model.reference_state import SETPOINT_SIZE, reference_from_setpoint
from ea_model.rotations import quat_from_euler_zyx
from ea_model.sensor_suite import IMU_SIZE, NOT_PROVIDED
from ea_model.state import ODOM_SIZE, make_state, state_to_odometry_into, states_from_odometry
from ea_ros.protocol import Manifest, decode_manifest, encode_manifest, layouts, stamp_of_step, step_ns, step_of_stamp
from ea_ros.topics import BY_NAME, SIM_STEP
from geometry_msgs.msg import WrenchStamped
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory

DT = 0.001
RNG = np.random.default_rng(3)
WIRE = layouts()
FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)


def _pairs(msg: DiagnosticArray) -> dict[str, str]:
    assert len(msg.status) == 1
    return {kv.key: kv.value for kv in msg.status[0].values}


def _ns(stamp: object) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]


# ------------------------------------------------------------------------------------ done manifest


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10**7), st.dictionaries(st.sampled_from(["clock", "imu", "position", "velocity", "cmd",
                                                               "sim/ground_truth"]), st.integers(0, 10**7)),
       # ROS strings are UTF-8 without NUL: no NUL, no lone surrogates (not encodable)
       st.text(alphabet=st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=40),
       st.integers(0, 10**6), st.integers(0, 10**6), st.floats(0, 1e3), st.booleans())
def test_done_manifest_round_trip(steps: int, counts: dict[str, int], reason: str, late: int, control: int,
                                  lag: float, real_time: bool) -> None:
    manifest = Manifest(steps=steps, counts=counts, reason=reason, late_steps=late, control_steps=control,
                        max_lag_s=lag, real_time=real_time)
    payload = encode_manifest(manifest, DT)
    msg = deserialize_message(payload, DiagnosticArray)  # what any ROS tool sees
    assert _ns(msg.header.stamp) == stamp_of_step(steps, DT)
    pairs = _pairs(msg)
    assert pairs["done"] == "true" and int(pairs["steps"]) == steps and pairs["reason"] == reason
    assert {k[len("count:"):]: int(v) for k, v in pairs.items() if k.startswith("count:")} == counts
    assert decode_manifest(payload) == manifest
    assert decode_manifest(serialize_message(msg)) == manifest  # rclpy's own bytes decode the same


def test_a_reason_with_a_nul_character_is_refused_naming_it() -> None:
    """A ROS string ends at its first NUL (a reason '\\x00' came back as ''): refused, not cut silently."""
    manifest = Manifest(steps=3, counts={}, reason="stop\x00here", late_steps=0, control_steps=3, max_lag_s=0.0,
                        real_time=False)
    with pytest.raises(ValueError, match=r"KeyValue 'reason' = 'stop\\x00here': a ROS string cannot hold a NUL"):
        encode_manifest(manifest, DT)


def test_manifest_written_by_rclpy_and_non_done_messages() -> None:
    msg = DiagnosticArray()
    msg.header.stamp.sec = 1
    values = {"done": "true", "steps": "1500", "reason": "diverged", "count:imu": "1500", "count:/position": "15",
              "real_time": "true", "late_steps": "3", "control_steps": "1500", "max_lag_s": "0.0125"}
    msg.status = [DiagnosticStatus(name=SIM_STEP.name, values=[KeyValue(key=k, value=v) for k, v in values.items()])]
    manifest = decode_manifest(serialize_message(msg))
    assert manifest == Manifest(steps=1500, counts={"imu": 1500, "position": 15}, reason="diverged", late_steps=3,
                                control_steps=1500, max_lag_s=0.0125, real_time=True)
    msg.status[0].values = [KeyValue(key="done", value="false"), KeyValue(key="steps", value="3")]
    assert decode_manifest(serialize_message(msg)) is None


# ------------------------------------------------------------------------------------ controller diagnostics


@settings(max_examples=80, deadline=None)
@given(st.lists(FLOATS, min_size=DIAGNOSTICS_SIZE, max_size=DIAGNOSTICS_SIZE), st.booleans(), st.booleans(),
       st.booleans(), st.integers(0, 10**6))
def test_controller_diagnostics_round_trip_exact(values: list[float], ea: bool, saturated: bool, capped: bool,
                                                  k: int) -> None:
    diagnostics = np.array(values)
    diagnostics[D_EA], diagnostics[D_SATURATED], diagnostics[D_THRUST_CAPPED] = float(ea), float(saturated), \
        float(capped)
    payload = encode_controller_diagnostics(stamp_of_step(k, DT), diagnostics)
    msg = deserialize_message(payload, DiagnosticArray)
    assert step_of_stamp(_ns(msg.header.stamp), DT) == k
    pairs = _pairs(msg)
    assert pairs["mode"] == ("ea" if ea else "baseline") and msg.status[0].message == pairs["mode"]
    assert pairs["saturated"] == ("true" if saturated else "false")
    assert set(pairs) == {key for key, _ in DIAGNOSTIC_KEYS} | {"mode", "saturated", "thrust_capped"}
    back = diagnostics_vector(pairs)
    np.testing.assert_array_equal(back.view(np.uint64)[~np.isnan(diagnostics)],
                                  diagnostics.view(np.uint64)[~np.isnan(diagnostics)])  # bit for bit (-0.0 too)
    np.testing.assert_array_equal(np.isnan(back), np.isnan(diagnostics))


def test_controller_diagnostics_keys_and_older_bags() -> None:
    diagnostics = np.arange(DIAGNOSTICS_SIZE, dtype=float) + 0.1
    diagnostics[D_EA], diagnostics[D_SATURATED], diagnostics[D_THRUST_CAPPED] = 1.0, 0.0, 1.0
    pairs = _pairs(deserialize_message(encode_controller_diagnostics(0, diagnostics), DiagnosticArray))
    assert float(pairs["det_corr"]) == diagnostics[D_DET_CORRELATION]
    assert float(pairs["delta_norm"]) == diagnostics[D_DELTA_NORM]
    assert float(pairs["ea_change_tau_z"]) == diagnostics[D_EA_CHANGE + 3]
    assert pairs["thrust_capped"] == "true"
    partial = diagnostics_vector({"det_corr": "0.5", "mode": "baseline"})  # an older bag's subset
    assert partial[D_DET_CORRELATION] == 0.5 and partial[D_EA] == 0.0 and math.isnan(partial[D_DELTA_NORM])


# ------------------------------------------------------------------------------------ stamps and steps


@given(st.integers(0, 2**31 - 1), st.sampled_from([0.001, 0.0005, 0.002, 0.004, 0.01, 0.02]))
def test_stamps_are_integer_nanoseconds_on_the_grid(k: int, dt: float) -> None:
    stamp = stamp_of_step(k, dt)
    assert stamp == k * round(dt * 1e9) and isinstance(stamp, int)
    assert step_of_stamp(stamp, dt) == k
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(stamp, 1_000_000_000)
    assert WIRE["clock"].decode(serialize_message(msg))[0] == stamp  # as rclpy carries it


@given(st.integers(0, 10**9), st.integers(1, 999_999))
def test_off_grid_stamps_are_refused(k: int, offset: int) -> None:
    with pytest.raises(ValueError, match=r"header.stamp = \d+ ns: not on the dt = 0.001 s grid"):
        step_of_stamp(stamp_of_step(k, DT) + offset, DT)


def test_step_ns_refuses_fractional_nanoseconds() -> None:
    assert step_ns(0.001) == 1_000_000 and step_ns(2.5e-4) == 250_000
    for dt in (1.5e-10, 0.0, -0.001):
        with pytest.raises(ValueError, match="whole number of nanoseconds"):
            step_ns(dt)
    assert stamp_of_step(1500, DT) == 1_500_000_000


# ------------------------------------------------------------------------------------ layouts and vectors


def test_layouts_match_the_topics_table_and_frames() -> None:
    for name, layout in WIRE.items():
        assert layout.type_name == BY_NAME[name].type_name, name
    frames = {"odom": ("world", "base_link"), "sim/ground_truth": ("world", "base_link"), "imu": ("base_link",),
              "position": ("world",), "velocity": ("base_link",), "cmd": ("base_link",),
              "sim/applied_wrench": ("base_link",), "reference": ("world",)}
    for name, expected in frames.items():
        fixed = WIRE[name].fixed_fields
        assert (fixed["header.frame_id"], *([fixed["child_frame_id"]] if "child_frame_id" in fixed else [])) \
            == expected, name


def _state() -> np.ndarray:
    q = quat_from_euler_zyx(np.array([0.1, -0.2, 2.5]))
    return make_state(RNG.normal(size=3), RNG.normal(size=3), q, RNG.normal(size=3))


def test_odometry_vector_in_ros_fields() -> None:
    x = _state()
    odometry = RNG.normal(size=ODOM_SIZE)
    state_to_odometry_into(x, odometry)
    msg = deserialize_message(WIRE["odom"].encode(stamp_of_step(42, DT), odometry), Odometry)
    assert msg.header.frame_id == "world" and msg.child_frame_id == "base_link"
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    assert (p.x, p.y, p.z) == tuple(x[0:3])
    assert (q.w, q.x, q.y, q.z) == tuple(x[6:10])  # ROS order x, y, z, w; the state's w, x, y, z
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    assert (v.x, v.y, v.z, w.x, w.y, w.z) == (*x[3:6], *x[10:13])
    np.testing.assert_array_equal(np.asarray(msg.pose.covariance), odometry[7:43])
    np.testing.assert_array_equal(np.asarray(msg.twist.covariance), odometry[49:85])
    _, decoded = WIRE["odom"].decode(serialize_message(msg))
    np.testing.assert_array_equal(states_from_odometry(decoded)[0], x)


def test_imu_not_provided_parts_in_ros_fields() -> None:
    values = RNG.normal(size=IMU_SIZE)
    values[4] = NOT_PROVIDED  # no orientation
    values[28] = NOT_PROVIDED  # no specific force
    msg = deserialize_message(WIRE["imu"].encode(0, values), Imu)
    assert msg.orientation_covariance[0] == -1.0 and msg.linear_acceleration_covariance[0] == -1.0
    assert msg.angular_velocity.x == values[13] and msg.angular_velocity_covariance[0] == values[16]


def test_wrench_vector_in_ros_fields() -> None:
    u = RNG.normal(size=4)
    msg = deserialize_message(WIRE["cmd"].encode(stamp_of_step(5, DT), wrench_vector(u)), WrenchStamped)
    assert msg.header.frame_id == "base_link" and msg.wrench.force.z == u[0]
    assert (msg.wrench.force.x, msg.wrench.force.y) == (0.0, 0.0)
    assert (msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z) == tuple(u[1:4])
    np.testing.assert_array_equal(wrench_from_vector(WIRE["cmd"].decode(serialize_message(msg))[1]), u)


def test_setpoint_vector_in_ros_fields_and_rebuilt_reference() -> None:
    params = VehicleParams()
    setpoint = RNG.normal(size=SETPOINT_SIZE)
    q = quat_from_euler_zyx(np.array([0.2, -0.1, 2.9]))  # (w, x, y, z)
    setpoint[3:7] = (q[1], q[2], q[3], q[0])
    msg = deserialize_message(WIRE["reference"].encode(stamp_of_step(250, DT), setpoint), MultiDOFJointTrajectory)
    assert msg.joint_names == ["base_link"] and len(msg.points) == 1
    point = msg.points[0]
    t, r = point.transforms[0].translation, point.transforms[0].rotation
    assert (t.x, t.y, t.z) == tuple(setpoint[0:3]) and (r.w, r.x, r.y, r.z) == tuple(q)
    assert (point.velocities[0].linear.x, point.velocities[0].angular.z) == (setpoint[7], setpoint[12])
    assert (point.accelerations[0].linear.y, point.accelerations[0].angular.x) == (setpoint[14], setpoint[16])
    reference = reference_from_setpoint(0.25, WIRE["reference"].decode(serialize_message(msg))[1], params)
    np.testing.assert_array_equal(reference.position, setpoint[0:3])
    np.testing.assert_array_equal(reference.body_rates, setpoint[10:13])
    np.testing.assert_allclose(reference.rotation.T @ reference.rotation, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(reference.body_velocity, reference.rotation.T @ setpoint[7:10], atol=1e-14)
    gravity = np.array([0.0, 0.0, params.gravity])
    assert reference.thrust == pytest.approx(params.mass * np.linalg.norm(setpoint[13:16] + gravity), rel=1e-15)
