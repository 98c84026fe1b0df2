"""Message ↔ array conversions of the node graph (no DDS, no ROS context)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_model.measurements import AttitudeSample, ImuSample, PositionSample, VelocitySample
from ea_model.params import VehicleParams
from ea_model.reference_state import ReferenceState, project_to_setpoint, reference_from_setpoint, setpoint_quaternion
from ea_model.rotations import quat_from_euler_zyx, rotmat_from_euler_zyx
from ea_model.state import make_state
from ea_ros.ros_messages import (
    Manifest,
    controller_diagnostics_to_message,
    imu_to_samples,
    manifest_to_message,
    message_to_controller_diagnostics,
    message_to_manifest,
    message_to_setpoint,
    message_to_wrench,
    odometry_pose_covariance,
    odometry_to_state,
    odometry_twist_covariance,
    position_to_sample,
    reference_to_message,
    samples_to_messages,
    stamp_of_step,
    state_to_odometry,
    step_of_stamp,
    velocity_to_sample,
    wrench_to_message,
)
from rclpy.serialization import deserialize_message, serialize_message

DT = 0.001
RNG = np.random.default_rng(3)


def _wire(msg):
    """Through CDR, as on the wire."""
    return deserialize_message(serialize_message(msg), type(msg))


def _state():
    q = quat_from_euler_zyx(np.array([0.1, -0.2, 2.5]))
    return make_state(RNG.normal(size=3), RNG.normal(size=3), q, RNG.normal(size=3))


def test_stamps():
    for k in (0, 1, 999, 1000, 123456789):
        assert step_of_stamp(stamp_of_step(k, DT), DT) == k
    assert stamp_of_step(1500, DT).sec == 1 and stamp_of_step(1500, DT).nanosec == 500_000_000
    with pytest.raises(ValueError):
        step_of_stamp(stamp_of_step(3, 0.0005), DT)


def test_odometry_round_trip():
    x = _state()
    a = RNG.normal(size=(6, 6))
    pose, twist = a @ a.T, a.T @ a
    msg = _wire(state_to_odometry(x, 42, DT, pose, twist))
    assert msg.header.frame_id == "world" and msg.child_frame_id == "base_link"
    assert (msg.pose.pose.orientation.x, msg.pose.pose.orientation.w) == (x[7], x[6])  # (x, y, z, w) order
    np.testing.assert_array_equal(odometry_to_state(msg), x)
    np.testing.assert_array_equal(odometry_pose_covariance(msg), pose)
    np.testing.assert_array_equal(odometry_twist_covariance(msg), twist)
    assert step_of_stamp(msg.header.stamp, DT) == 42


def _imu(gyro=True, accel=True, time=0.0):
    return ImuSample(time, RNG.normal(size=3) if gyro else None, 0.03, RNG.normal(size=3) if accel else None, 0.06)


def test_sample_round_trip_all_sensors():
    q = quat_from_euler_zyx(np.array([0.3, 0.1, -1.0]))
    t = 7 * DT  # samples of step 7 (an earlier stamp would be a late, sensor_delay sample)
    samples = [_imu(time=t), AttitudeSample(t, q, 0.001), PositionSample(t, RNG.normal(size=3), 1.5),
               VelocitySample(t, RNG.normal(size=3), 0.01)]
    msgs = samples_to_messages(samples, 7, DT)
    assert msgs.topics() == ["/imu", "/position", "/velocity"]
    imu = _wire(msgs.imu)
    assert imu.orientation.w == q[0] and imu.orientation.x == q[1]
    assert imu.angular_velocity_covariance[0] == pytest.approx(0.03**2)
    back = imu_to_samples(imu, 0.007)
    assert isinstance(back[0], ImuSample) and isinstance(back[1], AttitudeSample)
    np.testing.assert_array_equal(back[0].gyro, samples[0].gyro)
    np.testing.assert_array_equal(back[0].accel, samples[0].accel)
    assert back[0].gyro_std == pytest.approx(0.03, rel=1e-15) and back[0].accel_std == pytest.approx(0.06, rel=1e-15)
    np.testing.assert_array_equal(back[1].quaternion, q)
    assert back[1].std == pytest.approx(0.001, rel=1e-15)
    pos = position_to_sample(_wire(msgs.position), 0.007)
    np.testing.assert_array_equal(pos.position, samples[2].position)
    assert pos.std == pytest.approx(1.5, rel=1e-15) and pos.time == 0.007
    vel = velocity_to_sample(_wire(msgs.velocity), 0.007)
    np.testing.assert_array_equal(vel.velocity, samples[3].velocity)
    assert msgs.velocity.header.frame_id == "base_link"


def test_not_provided_quantities():
    msgs = samples_to_messages([_imu(accel=False)], 0, DT)
    imu = _wire(msgs.imu)
    assert imu.linear_acceleration_covariance[0] == -1.0 and imu.orientation_covariance[0] == -1.0
    (back,) = imu_to_samples(imu, 0.0)
    assert back.accel is None and back.gyro is not None
    only_att = samples_to_messages([AttitudeSample(0.0, np.array([1.0, 0, 0, 0]), 0.01)], 0, DT)
    imu = _wire(only_att.imu)
    assert imu.angular_velocity_covariance[0] == -1.0 and imu.linear_acceleration_covariance[0] == -1.0
    (att,) = imu_to_samples(imu, 0.0)
    assert isinstance(att, AttitudeSample)
    assert samples_to_messages([], 0, DT).topics() == []


def test_manifest_round_trip():
    m = Manifest(step=12, topics=["/imu", "/position"])
    assert message_to_manifest(_wire(manifest_to_message(m, DT))) == m
    done = Manifest(step=300, done=True, steps=300, counts={"/imu": 300, "/position": 3}, reason="")
    assert message_to_manifest(_wire(manifest_to_message(done, DT))) == done


def test_wrench_and_diagnostics_round_trip():
    u = RNG.normal(size=4)
    msg = _wire(wrench_to_message(u, 5, DT))
    np.testing.assert_array_equal(message_to_wrench(msg), u)
    assert msg.wrench.force.z == u[0] and msg.header.frame_id == "base_link"
    d = message_to_controller_diagnostics(_wire(controller_diagnostics_to_message(0.123456789012345, math.nan, "ea",
                                                                                   True, 5, DT)))
    assert d["det_corr"] == 0.123456789012345 and math.isnan(d["delta_norm"]) and d["mode"] == "ea"
    assert d["saturated"] is True


def _reference(params):
    euler = np.array([0.2, -0.1, 2.9])
    rotation = rotmat_from_euler_zyx(euler)
    v, a = RNG.normal(size=3), RNG.normal(size=3)
    return ReferenceState(time=0.25, position=RNG.normal(size=3), velocity=v, acceleration=a,
                          jerk=RNG.normal(size=3), snap=RNG.normal(size=3), yaw=euler[2], yaw_rate=0.3,
                          yaw_acceleration=0.1, rotation=rotation, euler=euler, body_velocity=rotation.T @ v,
                          body_rates=RNG.normal(size=3), body_angular_acceleration=RNG.normal(size=3),
                          thrust=params.mass * np.linalg.norm(a + np.array([0.0, 0.0, params.gravity])))


def test_reference_message_matches_projection():
    """What the controller rebuilds from /reference is exactly project_to_setpoint (the core's view)."""
    params = VehicleParams()
    ref = _reference(params)
    msg = _wire(reference_to_message(ref, setpoint_quaternion(ref), 250, DT))
    sp = message_to_setpoint(msg)
    rebuilt = reference_from_setpoint(0.25, sp.position, sp.quaternion, sp.velocity, sp.acceleration, sp.body_rates,
                                      sp.body_angular_acceleration, params)
    projected = project_to_setpoint(ref, params)
    for name in ("position", "velocity", "acceleration", "rotation", "euler", "body_velocity", "body_rates",
                 "body_angular_acceleration", "jerk", "snap"):
        np.testing.assert_array_equal(getattr(rebuilt, name), getattr(projected, name), err_msg=name)
    assert (rebuilt.thrust, rebuilt.yaw, rebuilt.time) == (projected.thrust, projected.yaw, projected.time)
    # and the projection is faithful where it carries information
    np.testing.assert_allclose(projected.rotation, ref.rotation, atol=1e-14)
    np.testing.assert_allclose(projected.euler, ref.euler, atol=1e-13)
    np.testing.assert_allclose(projected.body_velocity, ref.body_velocity, atol=1e-13)
    assert projected.thrust == pytest.approx(ref.thrust, rel=1e-14)
    assert projected.yaw_rate == 0.0 and not projected.jerk.any() and not projected.snap.any()
