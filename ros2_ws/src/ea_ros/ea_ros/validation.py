"""Validation of received messages (ROS-free: message types only), used by every receiving node.

``validate(topic, msg)`` returns ``None`` for a valid message or a reason naming the field and its
value, e.g. ``"angular_velocity.x = nan: not finite"``. Checked: NaN/Inf in every numeric field the
stack reads, zero/negative covariance of a provided quantity (on /imu a covariance[0] of exactly
-1 marks "not provided", REP-145), non-unit quaternions (|‖q‖ − 1| > 1e-6), stamps off the dt grid.
Stamp order is checked by :func:`check_step` against the node's current step.
:class:`MessageGuard` counts the drops per topic and reason (for the node's final log line).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence

QUATERNION_TOLERANCE = 1e-6
NOT_PROVIDED = -1.0


def _finite(name: str, values: Sequence[float]) -> str | None:
    for axis, value in zip("xyzw" if len(values) <= 4 else range(len(values)), values, strict=False):
        if not math.isfinite(float(value)):
            return f"{name}.{axis} = {float(value)!r}: not finite"
    return None


def _vec(name: str, v) -> str | None:
    return _finite(name, (v.x, v.y, v.z))


def _quat(name: str, q) -> str | None:
    reason = _finite(name, (q.x, q.y, q.z, q.w))
    if reason:
        return reason
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        return f"{name} norm = {norm!r}: not a unit quaternion (|‖q‖ − 1| > {QUATERNION_TOLERANCE:g})"
    return None


def _covariance(name: str, cov: Sequence[float], diagonal: Sequence[int]) -> str | None:
    for i, value in enumerate(cov):
        if not math.isfinite(float(value)):
            return f"{name}[{i}] = {float(value)!r}: not finite"
    for i in diagonal:
        if not float(cov[i]) > 0.0:
            return f"{name}[{i}] = {float(cov[i])!r}: variance must be > 0"
    return None


def _first(*reasons: Callable[[], str | None]) -> str | None:
    for reason in reasons:
        text = reason()
        if text:
            return text
    return None


def _optional(name: str, cov: Sequence[float], check: Callable[[], str | None]) -> str | None:
    """A /imu quantity: covariance[0] == -1 → not provided (values unchecked), else checked."""
    if float(cov[0]) == NOT_PROVIDED:
        return None
    return _covariance(name + "_covariance", cov, (0, 4, 8)) or check()


def validate_imu(msg) -> str | None:
    return _first(
        lambda: _optional("orientation", msg.orientation_covariance, lambda: _quat("orientation", msg.orientation)),
        lambda: _optional("angular_velocity", msg.angular_velocity_covariance,
                          lambda: _vec("angular_velocity", msg.angular_velocity)),
        lambda: _optional("linear_acceleration", msg.linear_acceleration_covariance,
                          lambda: _vec("linear_acceleration", msg.linear_acceleration)),
    )


def validate_position(msg) -> str | None:
    return _first(lambda: _vec("pose.pose.position", msg.pose.pose.position),
                  lambda: _covariance("pose.covariance", msg.pose.covariance, (0, 7, 14)))


def validate_velocity(msg) -> str | None:
    return _first(lambda: _vec("twist.twist.linear", msg.twist.twist.linear),
                  lambda: _covariance("twist.covariance", msg.twist.covariance, (0, 7, 14)))


def validate_wrench(msg) -> str | None:
    return _first(lambda: _vec("wrench.force", msg.wrench.force), lambda: _vec("wrench.torque", msg.wrench.torque))


def validate_odometry(msg) -> str | None:
    return _first(
        lambda: _vec("pose.pose.position", msg.pose.pose.position),
        lambda: _quat("pose.pose.orientation", msg.pose.pose.orientation),
        lambda: _vec("twist.twist.linear", msg.twist.twist.linear),
        lambda: _vec("twist.twist.angular", msg.twist.twist.angular),
        lambda: _covariance("pose.covariance", msg.pose.covariance, ()),
        lambda: _covariance("twist.covariance", msg.twist.covariance, (0, 7, 14, 21, 28, 35)),
    )


def validate_reference(msg) -> str | None:
    if not msg.points:
        return "points = []: one point expected"
    point = msg.points[0]
    for name in ("transforms", "velocities", "accelerations"):
        if not getattr(point, name):
            return f"points[0].{name} = []: one entry expected"
    return _first(
        lambda: _vec("points[0].transforms[0].translation", point.transforms[0].translation),
        lambda: _quat("points[0].transforms[0].rotation", point.transforms[0].rotation),
        lambda: _vec("points[0].velocities[0].linear", point.velocities[0].linear),
        lambda: _vec("points[0].velocities[0].angular", point.velocities[0].angular),
        lambda: _vec("points[0].accelerations[0].linear", point.accelerations[0].linear),
        lambda: _vec("points[0].accelerations[0].angular", point.accelerations[0].angular),
    )


VALIDATORS: dict[str, Callable[[object], str | None]] = {
    "/imu": validate_imu,
    "/position": validate_position,
    "/velocity": validate_velocity,
    "/cmd": validate_wrench,
    "/odom": validate_odometry,
    "/reference": validate_reference,
}


def validate(topic: str, msg) -> str | None:
    """None if ``msg`` on ``topic`` is usable, else the reason (naming the field and value)."""
    return VALIDATORS[topic](msg)


def check_step(step: int, current: int, buffered: bool, future_slack: int = 1) -> str | None:
    """Stamp order against the node's current step: 'duplicate' (older than current or already
    buffered: ignored), 'future' (more than ``future_slack`` steps ahead), or None."""
    if step < current or buffered:
        return "duplicate"
    if step > current + future_slack:
        return f"header.stamp = step {step}: from the future (node is at step {current})"
    return None


class MessageGuard:
    """Per-topic counts of accepted and dropped messages, with a throttled warning per drop."""

    def __init__(self, logger=None, throttle_s: float = 1.0) -> None:
        self.logger = logger
        self.throttle_s = throttle_s
        self.accepted: Counter[str] = Counter()
        self.dropped: Counter[tuple[str, str]] = Counter()  # (topic, field) -> n
        self.duplicates: Counter[str] = Counter()
        self.future_slack = 1  # default for admit(); the graph parameter future_slack_steps sets it

    def drop(self, topic: str, reason: str) -> None:
        field = reason.split(" ", 1)[0]
        self.dropped[(topic, field)] += 1
        if self.logger is not None:
            total = sum(n for (t, _), n in self.dropped.items() if t == topic)
            self.logger.warning(f"dropped {topic}: {reason} ({total} dropped on {topic} so far)",
                                throttle_duration_sec=self.throttle_s)

    def summary(self) -> str:
        """'/imu ok=300 dropped=50 (angular_velocity.x=50), ...' for the final log line."""
        topics = sorted(set(self.accepted) | {t for t, _ in self.dropped} | set(self.duplicates))
        parts = []
        for topic in topics:
            fields = ", ".join(f"{f}={n}" for (t, f), n in sorted(self.dropped.items()) if t == topic)
            dropped = sum(n for (t, _), n in self.dropped.items() if t == topic)
            parts.append(f"{topic} ok={self.accepted[topic]} dropped={dropped}" + (f" ({fields})" if fields else "")
                         + (f" duplicates={self.duplicates[topic]}" if self.duplicates[topic] else ""))
        return "messages: " + "; ".join(parts)

    def admit(self, topic: str, msg, dt: float, current: int, buffered: Callable[[int], bool],
              future_slack: int | None = None, stale_ok: bool = False) -> int | None:
        """The step of a usable message, else None (dropped and counted, or a duplicate ignored).

        ``stale_ok``: an older stamp is returned (the caller counts it as a late sample) instead of
        being ignored as a duplicate.
        """
        from ea_ros.ros_messages import stamp_to_ns, step_of_stamp

        try:
            k = step_of_stamp(msg.header.stamp, dt)
        except ValueError:
            self.drop(topic, f"header.stamp = {stamp_to_ns(msg.header.stamp)} ns: not on the dt = {dt} s grid")
            return None
        reason = validate(topic, msg)
        if reason:
            self.drop(topic, reason)
            return None
        slack = self.future_slack if future_slack is None else future_slack
        order = check_step(k, current, buffered(k), slack)
        if order == "duplicate" and not (stale_ok and k < current):
            self.duplicates[topic] += 1
            return None
        if order and order != "duplicate":
            self.drop(topic, order)
            return None
        self.accepted[topic] += 1
        return k
