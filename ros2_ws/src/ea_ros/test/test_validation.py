"""Property tests of the received-message validation: malformed → rejected naming the field."""

from __future__ import annotations

import math

import numpy as np
from ea_model.measurements import AttitudeSample, ImuSample, PositionSample, VelocitySample
from ea_ros.ros_messages import (
    reference_to_message,
    samples_to_messages,
    stamp_of_step,
    state_to_odometry,
    wrench_to_message,
)
from ea_ros.validation import MessageGuard, check_step, validate
from hypothesis import given, settings
from hypothesis import strategies as st

DT = 0.001
BAD = st.sampled_from([math.nan, math.inf, -math.inf])
FINITE = st.floats(-1e6, 1e6, allow_nan=False)
UNIT = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1).map(lambda q: np.asarray(q) / np.linalg.norm(q))


def _sensor_messages(q, v):
    return samples_to_messages([ImuSample(0.0, v, 0.01, v, 0.02), AttitudeSample(0.0, q, 0.001),
                                PositionSample(0.0, v, 1.5), VelocitySample(0.0, v, 0.1)], 0, DT)


def _odom(q, v):
    x = np.r_[v, v, q, v]
    return state_to_odometry(x, 3, DT, np.eye(6), np.eye(6) * 0.01)


class _Ref:
    def __init__(self, v):
        self.position = self.velocity = self.acceleration = self.body_rates = self.body_angular_acceleration = v


def _messages(q, v):
    m = _sensor_messages(q, v)
    return {"/imu": m.imu, "/position": m.position, "/velocity": m.velocity, "/cmd": wrench_to_message(
        np.r_[v, 1.0], 0, DT), "/odom": _odom(q, v), "/reference": reference_to_message(_Ref(v), q, 0, DT)}


# (topic, attribute path to a numeric field, field name the reason must start with)
FIELDS = [
    ("/imu", "angular_velocity.y", "angular_velocity.y"),
    ("/imu", "linear_acceleration.z", "linear_acceleration.z"),
    ("/imu", "orientation.w", "orientation.w"),
    ("/position", "pose.pose.position.x", "pose.pose.position.x"),
    ("/velocity", "twist.twist.linear.z", "twist.twist.linear.z"),
    ("/cmd", "wrench.force.z", "wrench.force.z"),
    ("/cmd", "wrench.torque.x", "wrench.torque.x"),
    ("/odom", "pose.pose.position.y", "pose.pose.position.y"),
    ("/odom", "pose.pose.orientation.x", "pose.pose.orientation.x"),
    ("/odom", "twist.twist.angular.z", "twist.twist.angular.z"),
    ("/reference", "points.0.transforms.0.translation.x", "points[0].transforms[0].translation.x"),
    ("/reference", "points.0.accelerations.0.angular.y", "points[0].accelerations[0].angular.y"),
]


def _set(msg, path: str, value: float) -> None:
    *head, last = path.split(".")
    for part in head:
        msg = msg[int(part)] if part.isdigit() else getattr(msg, part)
    setattr(msg, last, value)


@settings(max_examples=60, deadline=None)
@given(UNIT, st.lists(FINITE, min_size=3, max_size=3))
def test_valid_messages_are_accepted(q, v) -> None:
    for topic, msg in _messages(q, np.asarray(v)).items():
        assert validate(topic, msg) is None, topic


@settings(max_examples=120, deadline=None)
@given(UNIT, st.lists(FINITE, min_size=3, max_size=3), st.sampled_from(FIELDS), BAD)
def test_non_finite_fields_are_rejected_naming_the_field(q, v, where, bad) -> None:
    topic, path, name = where
    msg = _messages(q, np.asarray(v))[topic]
    _set(msg, path, bad)
    reason = validate(topic, msg)
    assert reason is not None and reason.startswith(name) and "not finite" in reason


@settings(max_examples=80, deadline=None)
@given(UNIT, st.floats(1e-5, 0.5), st.sampled_from(["/imu", "/odom", "/reference"]), st.booleans())
def test_non_unit_quaternions_are_rejected(q, eps, topic, grow) -> None:
    q = q * (1 + eps if grow else 1 - eps)
    msg = _messages(q, np.zeros(3))[topic]
    reason = validate(topic, msg)
    assert reason is not None and "not a unit quaternion" in reason
    assert reason.startswith(("orientation", "pose.pose.orientation", "points[0].transforms[0].rotation"))


@settings(max_examples=80, deadline=None)
@given(st.floats(-1e3, 0.0, allow_nan=False).filter(lambda c: c != -1.0),
       st.sampled_from([("/imu", "angular_velocity_covariance", 4), ("/imu", "orientation_covariance", 8),
                        ("/position", "pose.covariance", 7), ("/velocity", "twist.covariance", 14),
                        ("/odom", "twist.covariance", 21)]))
def test_zero_or_negative_covariance_is_rejected(value, where) -> None:
    topic, path, index = where
    msg = _messages(np.array([1.0, 0, 0, 0]), np.zeros(3))[topic]
    holder = msg
    for part in path.split("."):
        holder = getattr(holder, part)
    holder[index] = value
    reason = validate(topic, msg)
    assert reason is not None and reason.startswith(f"{path}[{index}] = ") and "must be > 0" in reason


def test_not_provided_imu_parts_are_not_checked() -> None:
    msg = samples_to_messages([AttitudeSample(0.0, np.array([1.0, 0, 0, 0]), 0.001)], 0, DT).imu
    msg.angular_velocity.x = math.nan  # not provided (covariance[0] = -1): ignored
    assert validate("/imu", msg) is None


@given(st.integers(0, 1000), st.integers(0, 1000))
def test_stamp_order(step, current) -> None:
    reason = check_step(step, current, buffered=False)
    if step < current:
        assert reason == "duplicate"
    elif step > current + 1:
        assert "from the future" in reason and "header.stamp" in reason
    else:
        assert reason is None
    assert check_step(current, current, buffered=True) == "duplicate"


def test_guard_counts_drops_duplicates_and_off_grid_stamps() -> None:
    guard = MessageGuard()
    good = wrench_to_message([9.0, 0, 0, 0], 2, DT)
    assert guard.admit("/cmd", good, DT, 2, lambda k: False) == 2
    assert guard.admit("/cmd", good, DT, 3, lambda k: False) is None  # duplicate of an older stamp
    bad = wrench_to_message([math.nan, 0, 0, 0], 3, DT)
    assert guard.admit("/cmd", bad, DT, 3, lambda k: False) is None
    future = wrench_to_message([9.0, 0, 0, 0], 9, DT)
    assert guard.admit("/cmd", future, DT, 3, lambda k: False) is None
    off = wrench_to_message([9.0, 0, 0, 0], 3, DT)
    off.header.stamp = stamp_of_step(3, DT)
    off.header.stamp.nanosec += 1
    assert guard.admit("/cmd", off, DT, 3, lambda k: False) is None
    assert guard.accepted["/cmd"] == 1 and guard.duplicates["/cmd"] == 1
    assert guard.dropped[("/cmd", "wrench.force.z")] == 1 and guard.dropped[("/cmd", "header.stamp")] == 2
    assert "/cmd ok=1 dropped=3" in guard.summary()
