"""Conversions between the stack's arrays / dataclasses and the ROS messages of the node graph.

ROS-message-only (imports message types, never rclpy), so every conversion is unit-testable
without DDS. Conventions: quaternions are (w, x, y, z) in ``ea_model`` and (x, y, z, w) in the
messages; stamps are t_k = k dt of the sim clock, carried as whole nanoseconds k * dt_ns.

Topics and what they carry:
  /sim/ground_truth, /odom  nav_msgs/Odometry: pose in `world`, twist (v^B, ω^B) in `base_link`
  /imu                      sensor_msgs/Imu: gyro, specific force, AHRS quaternion; a quantity not
                            provided at that sample has covariance[0] = -1; covariances σ² diagonals
  /position                 geometry_msgs/PoseWithCovarianceStamped (position covariance σ²)
  /velocity                 geometry_msgs/TwistWithCovarianceStamped (v^B, `base_link`)
  /reference                trajectory_msgs/MultiDOFJointTrajectory (one point)
  /cmd                      geometry_msgs/WrenchStamped (force.z = thrust, torque = body torques)
  /sim/step                 diagnostic_msgs/DiagnosticArray: per-step manifest (+ final done flag)
  /controller/diagnostics   diagnostic_msgs/DiagnosticArray: det_corr, delta_norm, mode, saturated
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from ea_model.measurements import AttitudeSample, ImuSample, Measurement, PositionSample, VelocitySample
from ea_model.state import POS, QUAT, RATE, VEL
from geometry_msgs.msg import (
    PoseWithCovarianceStamped,
    Transform,
    Twist,
    TwistWithCovarianceStamped,
    WrenchStamped,
)
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

WORLD_FRAME = "world"
BODY_FRAME = "base_link"
NOT_PROVIDED = -1.0

# --------------------------------------------------------------------------------------------
# stamps


def step_ns(dt: float) -> int:
    """dt in whole nanoseconds (the graph's stamps are k * step_ns(dt))."""
    ns = round(dt * 1e9)
    if ns <= 0 or abs(ns - dt * 1e9) > 1e-3:
        raise ValueError(f"dt = {dt} s is not a whole number of nanoseconds")
    return ns


def stamp_of_step(k: int, dt: float) -> Time:
    """The stamp of step k: t_k = k dt."""
    ns = k * step_ns(dt)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def step_of_stamp(stamp: Time, dt: float) -> int:
    """k of a stamp t_k (raises if the stamp is not on the step grid)."""
    ns = stamp_to_ns(stamp)
    dt_ns = step_ns(dt)
    k, rest = divmod(ns, dt_ns)
    if rest:
        raise ValueError(f"stamp {ns} ns is not a multiple of dt = {dt_ns} ns")
    return k


# --------------------------------------------------------------------------------------------
# quaternions and small vectors


def _xyzw(q_wxyz: np.ndarray) -> tuple[float, float, float, float]:
    return float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]), float(q_wxyz[0])


def _set_quat(msg_q, q_wxyz: np.ndarray) -> None:
    msg_q.x, msg_q.y, msg_q.z, msg_q.w = _xyzw(q_wxyz)


def _quat(msg_q) -> np.ndarray:
    return np.array([msg_q.w, msg_q.x, msg_q.y, msg_q.z], dtype=float)


def _set_vec(msg_v, v: np.ndarray) -> None:
    msg_v.x, msg_v.y, msg_v.z = float(v[0]), float(v[1]), float(v[2])


def _vec(msg_v) -> np.ndarray:
    return np.array([msg_v.x, msg_v.y, msg_v.z], dtype=float)


def _diag3(variance: float) -> list[float]:
    return [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, variance]


def _diag6_xyz(variance: float) -> list[float]:
    cov = [0.0] * 36
    for i in range(3):
        cov[7 * i] = variance
    return cov


def _std(variance: float) -> float:
    return math.sqrt(variance)


# --------------------------------------------------------------------------------------------
# state (ground truth and estimate)


def state_to_odometry(
    x: np.ndarray, k: int, dt: float, pose_cov: np.ndarray | None = None, twist_cov: np.ndarray | None = None
) -> Odometry:
    """13-state → Odometry (pose in `world`, twist (v^B, ω^B) in `base_link`), 6x6 covariances."""
    msg = Odometry()
    msg.header.stamp = stamp_of_step(k, dt)
    msg.header.frame_id = WORLD_FRAME
    msg.child_frame_id = BODY_FRAME
    _set_vec(msg.pose.pose.position, x[POS])
    _set_quat(msg.pose.pose.orientation, x[QUAT])
    _set_vec(msg.twist.twist.linear, x[VEL])
    _set_vec(msg.twist.twist.angular, x[RATE])
    if pose_cov is not None:
        msg.pose.covariance = np.asarray(pose_cov, dtype=float).reshape(36).tolist()
    if twist_cov is not None:
        msg.twist.covariance = np.asarray(twist_cov, dtype=float).reshape(36).tolist()
    return msg


def odometry_to_state(msg: Odometry) -> np.ndarray:
    """Odometry → 13-state (position, v^B, quaternion (w, x, y, z), ω^B)."""
    x = np.empty(13)
    x[POS] = _vec(msg.pose.pose.position)
    x[VEL] = _vec(msg.twist.twist.linear)
    x[QUAT] = _quat(msg.pose.pose.orientation)
    x[RATE] = _vec(msg.twist.twist.angular)
    return x


def odometry_twist_covariance(msg: Odometry) -> np.ndarray:
    return np.array(msg.twist.covariance, dtype=float).reshape(6, 6)


def odometry_pose_covariance(msg: Odometry) -> np.ndarray:
    return np.array(msg.pose.covariance, dtype=float).reshape(6, 6)


# --------------------------------------------------------------------------------------------
# sensor samples


@dataclass
class SampleMessages:
    """The sensor messages of one step (None: not published at that step)."""

    imu: Imu | None = None
    position: PoseWithCovarianceStamped | None = None
    velocity: TwistWithCovarianceStamped | None = None
    late: list[tuple[str, object]] = field(default_factory=list)  # (topic, msg) delayed samples, own stamps

    def topics(self) -> list[str]:
        """The topics of step k's own samples (what the manifest lists; late samples are not listed)."""
        return [t for t, m in (("/imu", self.imu), ("/position", self.position), ("/velocity", self.velocity))
                if m is not None]


def samples_to_messages(samples: Iterable[Measurement], k: int, dt: float) -> SampleMessages:
    """The samples of step k → /imu (gyro, accel and AHRS attitude in one message), /position, /velocity.

    A sample stamped before t_k (delivered late by a sensor_delay fault) becomes its own message in
    ``late``, stamped with its true time.
    """
    out = SampleMessages()
    stamp = stamp_of_step(k, dt)
    now = k * dt
    on_time = []
    for sample in samples:
        if sample.time < now - 1e-9:
            late = samples_to_messages([sample], round(sample.time / dt), dt)
            out.late.extend((t, getattr(late, t[1:])) for t in late.topics())
        else:
            on_time.append(sample)
    samples = on_time
    imu: ImuSample | None = None
    attitude: AttitudeSample | None = None
    for sample in samples:
        if isinstance(sample, ImuSample):
            if imu is not None:
                raise ValueError("two IMU samples in one step")
            imu = sample
        elif isinstance(sample, AttitudeSample):
            if attitude is not None:
                raise ValueError("two attitude samples in one step")
            attitude = sample
        elif isinstance(sample, PositionSample):
            msg = PoseWithCovarianceStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = WORLD_FRAME
            _set_vec(msg.pose.pose.position, sample.position)
            msg.pose.pose.orientation.w = 1.0
            msg.pose.covariance = _diag6_xyz(sample.std**2)
            out.position = msg
        elif isinstance(sample, VelocitySample):
            msg = TwistWithCovarianceStamped()
            msg.header.stamp = stamp
            msg.header.frame_id = BODY_FRAME
            _set_vec(msg.twist.twist.linear, sample.velocity)
            msg.twist.covariance = _diag6_xyz(sample.std**2)
            out.velocity = msg
        else:
            raise TypeError(f"unknown sample type {type(sample).__name__}")
    if imu is not None and (imu.gyro is None and imu.accel is None):
        imu = None
    if imu is not None or attitude is not None:
        msg = Imu()
        msg.header.stamp = stamp
        msg.header.frame_id = BODY_FRAME
        msg.orientation_covariance[0] = NOT_PROVIDED
        msg.angular_velocity_covariance[0] = NOT_PROVIDED
        msg.linear_acceleration_covariance[0] = NOT_PROVIDED
        if attitude is not None:
            _set_quat(msg.orientation, attitude.quaternion)
            msg.orientation_covariance = _diag3(attitude.std**2)
        if imu is not None and imu.gyro is not None:
            _set_vec(msg.angular_velocity, imu.gyro)
            msg.angular_velocity_covariance = _diag3(imu.gyro_std**2)
        if imu is not None and imu.accel is not None:
            _set_vec(msg.linear_acceleration, imu.accel)
            msg.linear_acceleration_covariance = _diag3(imu.accel_std**2)
        out.imu = msg
    return out


def imu_to_samples(msg: Imu, time: float) -> list[Measurement]:
    """/imu → [ImuSample (if gyro or accel provided), AttitudeSample (if orientation provided)]."""
    out: list[Measurement] = []
    gyro_var = float(msg.angular_velocity_covariance[0])
    accel_var = float(msg.linear_acceleration_covariance[0])
    att_var = float(msg.orientation_covariance[0])
    gyro = _vec(msg.angular_velocity) if gyro_var >= 0.0 else None
    accel = _vec(msg.linear_acceleration) if accel_var >= 0.0 else None
    if gyro is not None or accel is not None:
        out.append(ImuSample(time, gyro, _std(max(gyro_var, 0.0)), accel, _std(max(accel_var, 0.0))))
    if att_var >= 0.0:
        out.append(AttitudeSample(time, _quat(msg.orientation), _std(att_var)))
    return out


def position_to_sample(msg: PoseWithCovarianceStamped, time: float) -> PositionSample:
    return PositionSample(time, _vec(msg.pose.pose.position), _std(float(msg.pose.covariance[0])))


def velocity_to_sample(msg: TwistWithCovarianceStamped, time: float) -> VelocitySample:
    return VelocitySample(time, _vec(msg.twist.twist.linear), _std(float(msg.twist.covariance[0])))


# --------------------------------------------------------------------------------------------
# per-step manifest


@dataclass
class Manifest:
    """What the sim published for step k (or, with done, the end of the run after ``steps`` steps)."""

    step: int
    topics: list[str] = field(default_factory=list)
    done: bool = False
    steps: int = 0  # done: number of steps flown
    counts: dict[str, int] = field(default_factory=dict)  # done: messages published per topic
    reason: str = ""  # done: why the run ended early, if it did


def manifest_to_message(manifest: Manifest, dt: float) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = stamp_of_step(manifest.step, dt)
    status = DiagnosticStatus(name="sim/step", hardware_id="ea_sim", level=DiagnosticStatus.OK,
                              message="done" if manifest.done else "step")
    values = [KeyValue(key="step", value=str(manifest.step)), KeyValue(key="topics", value=",".join(manifest.topics)),
              KeyValue(key="done", value="true" if manifest.done else "false")]
    if manifest.done:
        values.append(KeyValue(key="steps", value=str(manifest.steps)))
        values.append(KeyValue(key="reason", value=manifest.reason))
        values.extend(KeyValue(key="count:" + t, value=str(n)) for t, n in sorted(manifest.counts.items()))
    status.values = values
    msg.status = [status]
    return msg


def message_to_manifest(msg: DiagnosticArray) -> Manifest:
    values = {kv.key: kv.value for kv in msg.status[0].values}
    topics = [t for t in values.get("topics", "").split(",") if t]
    counts = {key[len("count:"):]: int(v) for key, v in values.items() if key.startswith("count:")}
    return Manifest(step=int(values["step"]), topics=topics, done=values.get("done") == "true",
                    steps=int(values.get("steps", 0)), counts=counts, reason=values.get("reason", ""))


# --------------------------------------------------------------------------------------------
# reference


def reference_to_message(ref, quaternion_wxyz: np.ndarray, k: int, dt: float) -> MultiDOFJointTrajectory:
    """ReferenceState → one-point trajectory: transform (position, attitude), velocities (world
    velocity, body rates), accelerations (world acceleration, body angular acceleration).
    ``quaternion_wxyz`` is the reference attitude as a quaternion (rotmat_to_quat(ref.rotation))."""
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = stamp_of_step(k, dt)
    msg.header.frame_id = WORLD_FRAME
    msg.joint_names = [BODY_FRAME]
    point = MultiDOFJointTrajectoryPoint()
    transform = Transform()
    _set_vec(transform.translation, ref.position)
    _set_quat(transform.rotation, quaternion_wxyz)
    velocity = Twist()
    _set_vec(velocity.linear, ref.velocity)
    _set_vec(velocity.angular, ref.body_rates)
    acceleration = Twist()
    _set_vec(acceleration.linear, ref.acceleration)
    _set_vec(acceleration.angular, ref.body_angular_acceleration)
    point.transforms = [transform]
    point.velocities = [velocity]
    point.accelerations = [acceleration]
    msg.points = [point]
    return msg


@dataclass(frozen=True)
class Setpoint:
    """What /reference carries (see ea_model.reference_state.reference_from_setpoint)."""

    position: np.ndarray
    quaternion: np.ndarray  # (w, x, y, z)
    velocity: np.ndarray  # world
    acceleration: np.ndarray  # world
    body_rates: np.ndarray
    body_angular_acceleration: np.ndarray


def message_to_setpoint(msg: MultiDOFJointTrajectory) -> Setpoint:
    point = msg.points[0]
    return Setpoint(
        position=_vec(point.transforms[0].translation),
        quaternion=_quat(point.transforms[0].rotation),
        velocity=_vec(point.velocities[0].linear),
        acceleration=_vec(point.accelerations[0].linear),
        body_rates=_vec(point.velocities[0].angular),
        body_angular_acceleration=_vec(point.accelerations[0].angular),
    )


# --------------------------------------------------------------------------------------------
# command and controller diagnostics


def wrench_to_message(u: Sequence[float], k: int, dt: float) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = stamp_of_step(k, dt)
    msg.header.frame_id = BODY_FRAME
    msg.wrench.force.z = float(u[0])
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = float(u[1]), float(u[2]), float(u[3])
    return msg


def message_to_wrench(msg: WrenchStamped) -> np.ndarray:
    w = msg.wrench
    return np.array([w.force.z, w.torque.x, w.torque.y, w.torque.z], dtype=float)


def controller_diagnostics_to_message(
    det_corr: float, delta_norm: float, mode: str, saturated: bool, k: int, dt: float
) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = stamp_of_step(k, dt)
    status = DiagnosticStatus(name="controller", hardware_id="ea_controller", level=DiagnosticStatus.OK,
                              message=mode)
    status.values = [KeyValue(key="det_corr", value=repr(float(det_corr))),
                     KeyValue(key="delta_norm", value=repr(float(delta_norm))),
                     KeyValue(key="mode", value=mode),
                     KeyValue(key="saturated", value="true" if saturated else "false")]
    msg.status = [status]
    return msg


def message_to_controller_diagnostics(msg: DiagnosticArray) -> dict[str, object]:
    values = {kv.key: kv.value for kv in msg.status[0].values}
    return {"det_corr": float(values["det_corr"]), "delta_norm": float(values["delta_norm"]),
            "mode": values["mode"], "saturated": values["saturated"] == "true"}
