"""Validation of received messages (ROS-free), used by every receiving node of the graph.

A message is checked as the float vector its payload decodes to (its layout in ea_model: ODOM_*, IMU_*, POSE_*,
TWIST_*, SETPOINT_*, WRENCH_*): NaN/Inf in
any field the stack reads, zero/negative variances of a provided quantity (on /imu a covariance[0]
of exactly -1 marks "not provided", REP-145), non-unit quaternions (|‖q‖ − 1| > 1e-6). A stamp off
the dt grid or out of order is checked by :class:`MessageGuard` against the node's current step.
The reason for a drop names the field and its value, e.g. ``"angular_velocity.x = nan: not finite"``.
:class:`MessageGuard` counts the drops per topic and field (for the node's final log line).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from ea_model.jit import kernel

QUATERNION_TOLERANCE = 1e-6
NOT_PROVIDED = -1.0

OK, NOT_FINITE, NON_POSITIVE_VARIANCE, NOT_UNIT = 0, 1, 2, 3

# (first value, count) groups per checked kind: (values, covariance, covariance diagonal indices, quaternion?)
# Each check is (kind, start, stop, extra): kind 0 finite values, 1 covariance diagonal > 0 at start+extra*i,
# 2 unit quaternion at start..start+4; a group is skipped when its "provided" index holds NOT_PROVIDED.
_CHECKS: dict[str, tuple[tuple[int, int, int, int, int], ...]] = {
    # (provided index or -1, check kind, start, stop, stride)
    "imu": ((4, 0, 0, 13, 1), (4, 1, 4, 13, 4), (4, 2, 0, 4, 1),
            (16, 0, 13, 25, 1), (16, 1, 16, 25, 4),
            (28, 0, 25, 37, 1), (28, 1, 28, 37, 4)),
    "position": ((-1, 0, 0, 3, 1), (-1, 0, 7, 43, 1), (-1, 1, 7, 22, 7)),
    "velocity": ((-1, 0, 0, 3, 1), (-1, 0, 6, 42, 1), (-1, 1, 6, 21, 7)),
    "wrench": ((-1, 0, 0, 6, 1),),
    "odometry": ((-1, 0, 0, 85, 1), (-1, 2, 3, 7, 1), (-1, 1, 49, 85, 7)),
    "truth": ((-1, 0, 0, 85, 1), (-1, 2, 3, 7, 1)),  # ground truth: exact, its covariances are zero
    "setpoint": ((-1, 0, 0, 19, 1), (-1, 2, 3, 7, 1)),
}


@kernel
def _check(values: np.ndarray, checks: np.ndarray) -> tuple[int, int]:
    """(code, index) of the first failed check (OK, -1 if none)."""
    for c in range(checks.shape[0]):
        provided, kind, start, stop, stride = checks[c, 0], checks[c, 1], checks[c, 2], checks[c, 3], checks[c, 4]
        if provided >= 0 and values[provided] == NOT_PROVIDED:
            continue
        if kind == 0:
            for i in range(start, stop, stride):
                if not math.isfinite(values[i]):
                    return NOT_FINITE, i
        elif kind == 1:
            for i in range(start, stop, stride):
                if not values[i] > 0.0:
                    return NON_POSITIVE_VARIANCE, i
        else:
            norm = math.sqrt(values[start] ** 2 + values[start + 1] ** 2 + values[start + 2] ** 2
                             + values[start + 3] ** 2)
            if not abs(norm - 1.0) <= QUATERNION_TOLERANCE:
                return NOT_UNIT, start
    return OK, -1


_CHECK_ARRAYS = {kind: np.array(checks, dtype=np.int64) for kind, checks in _CHECKS.items()}


def validate(kind: str, values: np.ndarray, field_names: tuple[str, ...]) -> str | None:
    """None if the decoded ``values`` of a ``kind`` message are usable, else the reason naming the field."""
    code, index = _check(values, _CHECK_ARRAYS[kind])
    if code == OK:
        return None
    name = field_names[index]
    if code == NOT_FINITE:
        return f"{name} = {float(values[index])!r}: not finite"
    if code == NON_POSITIVE_VARIANCE:
        return f"{name} = {float(values[index])!r}: variance must be > 0"
    quaternion = name.rsplit(".", 1)[0]
    norm = math.sqrt(float(np.sum(values[index:index + 4] ** 2)))
    return f"{quaternion} norm = {norm!r}: not a unit quaternion (|‖q‖ − 1| > {QUATERNION_TOLERANCE:g})"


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

    def __init__(self, logger: Any = None, throttle_s: float = 1.0) -> None:
        self.logger = logger
        self.throttle_s = throttle_s
        self.accepted: Counter[str] = Counter()
        self.dropped: Counter[tuple[str, str]] = Counter()  # (topic, field) -> n
        self.duplicates: Counter[str] = Counter()

    def drop(self, topic: str, reason: str) -> None:
        """Count a dropped message under the field its reason names; warn (throttled)."""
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

    def admit(self, topic: str, k: int, current: int, buffered: Callable[[int], bool], future_slack: int,
              stale_ok: bool = False) -> bool:
        """Whether a valid message of step k is accepted (False: a duplicate ignored, or dropped and counted).

        ``stale_ok``: an older stamp is accepted (the caller counts it as a late sample) instead of
        being ignored as a duplicate.
        """
        order = check_step(k, current, buffered(k), future_slack)
        if order == "duplicate" and not (stale_ok and k < current):
            self.duplicates[topic] += 1
            return False
        if order and order != "duplicate":
            self.drop(topic, order)
            return False
        self.accepted[topic] += 1
        return True
