"""The lockstep protocol's wire formats (ROS-free): stamps on the step grid, payload layouts, the done manifest.

Every fixed-layout topic travels as pre-built CDR (``ea_bag.codec``): its payload is the stamp plus the
float vector of its layout in ea_model (ODOM_*, IMU_*, SETPOINT_*, WRENCH_*, ...), so a node encodes and
decodes a message in a few µs and the graph computes on exactly the floats the ROS-free loop uses. The two
string-valued topics are DiagnosticArrays of KeyValue pairs: ``sim/step`` (the done manifest, here) and
``controller/diagnostics`` (``ea_controller.diagnostics``). How the nodes step on these messages is
``ea_ros.lockstep``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

from ea_bag.codec import (
    FixedLayout,
    clock_layout,
    decode_diagnostics,
    encode_diagnostics,
    imu_layout,
    odometry_layout,
    pose_with_covariance_layout,
    trajectory_point_layout,
    twist_with_covariance_layout,
    wrench_layout,
)
from ea_bag.codec import restamp as restamp  # re-exported: the nodes' floor mode restamps fixed payloads

from ea_ros.topics import (
    APPLIED_WRENCH,
    CLOCK,
    CMD,
    GROUND_TRUTH,
    IMU,
    ODOM,
    POSITION,
    REFERENCE,
    VELOCITY,
)

WORLD_FRAME = "world"
BODY_FRAME = "base_link"


def layouts() -> dict[str, FixedLayout]:
    """The wire layout of every fixed-layout topic (relative name → layout)."""
    return {
        CLOCK.name: clock_layout(),
        GROUND_TRUTH.name: odometry_layout(WORLD_FRAME, BODY_FRAME),
        ODOM.name: odometry_layout(WORLD_FRAME, BODY_FRAME),
        APPLIED_WRENCH.name: wrench_layout(BODY_FRAME),
        CMD.name: wrench_layout(BODY_FRAME),
        IMU.name: imu_layout(BODY_FRAME),
        POSITION.name: pose_with_covariance_layout(WORLD_FRAME),
        VELOCITY.name: twist_with_covariance_layout(BODY_FRAME),
        REFERENCE.name: trajectory_point_layout(WORLD_FRAME, BODY_FRAME),
    }


# ------------------------------------------------------------------------------------ stamps


def step_ns(dt: float) -> int:
    """dt in whole nanoseconds (the graph's stamps are k * step_ns(dt))."""
    ns = round(dt * 1e9)
    if ns <= 0 or abs(ns - dt * 1e9) > 1e-3:
        raise ValueError(f"dt = {dt} s is not a whole number of nanoseconds")
    return ns


def stamp_of_step(k: int, dt: float) -> int:
    """The stamp t_k = k dt of step k [ns]."""
    return k * step_ns(dt)


def step_of_stamp(stamp_ns: int, dt: float) -> int:
    """k of a stamp t_k [ns]; ValueError if the stamp is not on the step grid."""
    k, rest = divmod(int(stamp_ns), step_ns(dt))
    if rest:
        raise ValueError(f"header.stamp = {stamp_ns} ns: not on the dt = {dt} s grid")
    return k


# ------------------------------------------------------------------------------------ done manifest


@dataclass
class Manifest:
    """The sim's done manifest: the flight ended after ``steps`` steps (sim/step, published once)."""

    steps: int
    counts: dict[str, int] = field(default_factory=dict)  # messages published per topic (relative names)
    reason: str = ""  # why the run ended early, if it did
    late_steps: int = 0  # real time: control instants whose command missed its deadline (ea_sim.command_latency)
    control_steps: int = 0  # control instants flown
    max_lag_s: float = 0.0  # real time: largest command latency (first command at least as new as t_k - t_k), wall
    real_time: bool = False
    skipped_control_steps: int = 0  # real time: control instants the controller jumped over (it was behind)
    p99_lag_s: float = 0.0  # real time: 99th percentile of the command latency


def encode_manifest(manifest: Manifest, dt: float) -> bytes:
    """The done manifest as a DiagnosticArray stamped t_steps."""
    pairs = [("step", str(manifest.steps)), ("topics", ""), ("done", "true"), ("steps", str(manifest.steps)),
             ("reason", manifest.reason), ("real_time", "true" if manifest.real_time else "false"),
             ("control_steps", str(manifest.control_steps)), ("late_steps", str(manifest.late_steps)),
             ("max_lag_s", repr(float(manifest.max_lag_s))),
             ("skipped_control_steps", str(manifest.skipped_control_steps)),
             ("p99_lag_s", repr(float(manifest.p99_lag_s)))]
    pairs += [("count:" + topic, str(n)) for topic, n in sorted(manifest.counts.items())]
    return encode_diagnostics(stamp_of_step(manifest.steps, dt), "sim/step", "done", "ea_sim", 0, pairs)


def manifest_from_values(values: Mapping[str, str]) -> Manifest | None:
    """The done manifest of a decoded sim/step message (None if it is not a done manifest)."""
    if values.get("done") != "true":
        return None
    counts = {key[len("count:"):].lstrip("/"): int(v) for key, v in values.items() if key.startswith("count:")}
    return Manifest(steps=int(values.get("steps", 0)), counts=counts, reason=values.get("reason", ""),
                    late_steps=int(values.get("late_steps", 0)), control_steps=int(values.get("control_steps", 0)),
                    max_lag_s=float(values.get("max_lag_s", 0.0)), real_time=values.get("real_time") == "true",
                    skipped_control_steps=int(values.get("skipped_control_steps", 0)),
                    p99_lag_s=float(values.get("p99_lag_s", 0.0)))


def decode_manifest(payload: bytes) -> Manifest | None:
    """The done manifest of a sim/step payload (None for anything else)."""
    return manifest_from_values(decode_diagnostics(payload)[1])


# ------------------------------------------------------------------------------------ progress file


class Progress(NamedTuple):
    """The sim's progress, rewritten about once per wall second into ``$EA_PROGRESS_FILE`` (one line, fields in
    this order); the supervisor's progress line and the tests read it."""

    step: int  # steps flown
    steps: int  # steps of the flight
    wall_s: float  # wall time since the flight started
    late_steps: int  # real time: late control instants so far
    max_lag_s: float  # real time: largest command latency so far
    skipped_control_steps: int = 0  # real time: control instants the controller jumped over so far
    p99_lag_s: float = 0.0  # real time: 99th percentile of the command latency so far
    sim_s: float = 0.0  # simulated time flown

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall second (0 before the first wall second)."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0


def format_progress(progress: Progress) -> str:
    """The progress file's line."""
    return (f"{progress.step} {progress.steps} {progress.wall_s:.3f} {progress.late_steps} {progress.max_lag_s:.6f} "
            f"{progress.skipped_control_steps} {progress.p99_lag_s:.6f} {progress.sim_s:.6f}\n")


def parse_progress(text: str) -> Progress | None:
    """A progress line back (None for an empty or partial one; an older five-field line is read too)."""
    fields = text.split()
    if len(fields) not in (5, 8):
        return None
    try:
        head = (int(fields[0]), int(fields[1]), float(fields[2]), int(fields[3]), float(fields[4]))
        if len(fields) == 5:
            return Progress(*head)
        return Progress(*head, int(fields[5]), float(fields[6]), float(fields[7]))
    except ValueError:
        return None
