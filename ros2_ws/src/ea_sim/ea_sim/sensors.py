"""Sensor models: IMU (gyro, accelerometer), AHRS attitude, position fixes, body velocity.

Each sensor samples on the shared schedule (:mod:`ea_model.sensor_schedule`: rates, outages and
faults), draws its white noise from its own named random stream (``sensor.<name>``, drawn only
when the sensor takes a sample, so the ROS-free loop and the node graph consume identical
streams) and writes the sample straight into the float vector of its ROS message
(IMU_*/POSE_*/TWIST_* of :mod:`ea_model.sensor_suite`): /imu carries gyro, specific force and the AHRS attitude
(a quantity not
sampled at that step has covariance[0] = -1), /position a fix with covariance σ² I₃, /velocity
a body-velocity measurement. Covariances carry the *nominal* σ² even inside a noise_scale fault
(the estimator is not told). A delayed sample keeps its true stamp and is returned, as its own
message, at the step it is delivered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from ea_model.dynamics import specific_force_into
from ea_model.jit import kernel
from ea_model.params import VehicleParams
from ea_model.randomness import NormalBlocks
from ea_model.rotations import quat_exp_into
from ea_model.sensor_schedule import SensorSchedule
from ea_model.sensor_suite import IMU_SIZE, NOT_PROVIDED, POSE_SIZE, TWIST_SIZE, Sensor, SensorsConfig
from ea_model.timing import steps_per_sample

UNKNOWN_VARIANCE = 1.0e12
"""Variance written for a quantity a message carries but the sensor does not measure (the fix's orientation,
the velocity sensor's angular rate): REP-145's "large covariance" convention for an unknown quantity."""

# Flags of sample_kernel: which parts of the step's messages are sampled.
TAKE_GYRO, TAKE_ACCEL, TAKE_ATTITUDE, TAKE_POSITION, TAKE_VELOCITY = 1, 2, 4, 8, 16


@kernel
def _clear_imu(imu: np.ndarray) -> None:
    for i in range(IMU_SIZE):
        imu[i] = 0.0
    imu[3] = 1.0  # orientation (0, 0, 0, 1): identity, marked not provided below
    imu[4] = NOT_PROVIDED
    imu[16] = NOT_PROVIDED
    imu[28] = NOT_PROVIDED


@kernel
def sample_kernel(
    flags: int, x: np.ndarray, u_act: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray,
    noise_factor: float, stds: np.ndarray, gyro_normals: np.ndarray, accel_normals: np.ndarray,
    attitude_normals: np.ndarray, position_normals: np.ndarray, velocity_normals: np.ndarray,
    gyro_bias: np.ndarray, accel_bias: np.ndarray, outlier_m: float, outlier_direction: np.ndarray,
    imu: np.ndarray, position: np.ndarray, velocity: np.ndarray,
) -> None:
    """Write the samples of one step (``flags``: TAKE_*) into the /imu, /position and /velocity vectors.

    ``stds`` = (gyro, accel, attitude, position, velocity) nominal σ; the noise drawn is
    noise_factor σ z (z the standard normals given), the covariance written is the nominal σ² I₃.
    """
    _clear_imu(imu)
    if flags & TAKE_ATTITUDE:
        sigma = stds[2]
        noise = np.empty(3)
        for i in range(3):
            noise[i] = noise_factor * sigma * attitude_normals[i]
        rotation = np.empty(4)
        quat_exp_into(noise, rotation)
        w, qx, qy, qz = x[6], x[7], x[8], x[9]
        rw, rx, ry, rz = rotation[0], rotation[1], rotation[2], rotation[3]
        qw2 = w * rw - qx * rx - qy * ry - qz * rz
        qx2 = w * rx + qx * rw + qy * rz - qz * ry
        qy2 = w * ry - qx * rz + qy * rw + qz * rx
        qz2 = w * rz + qx * ry - qy * rx + qz * rw
        norm = math.sqrt(qw2 * qw2 + qx2 * qx2 + qy2 * qy2 + qz2 * qz2)
        scale = 1.0 / norm if qw2 >= 0.0 else -1.0 / norm
        imu[0], imu[1], imu[2], imu[3] = qx2 * scale, qy2 * scale, qz2 * scale, qw2 * scale
        variance = sigma * sigma
        imu[4], imu[8], imu[12] = variance, variance, variance
    if flags & TAKE_GYRO:
        sigma = stds[0]
        for i in range(3):
            imu[13 + i] = x[10 + i] + gyro_bias[i] + noise_factor * sigma * gyro_normals[i]
        variance = sigma * sigma
        imu[16], imu[20], imu[24] = variance, variance, variance
    if flags & TAKE_ACCEL:
        sigma = stds[1]
        force = np.empty(3)
        specific_force_into(x, u_act, packed, allocation, inverse, force)
        for i in range(3):
            imu[25 + i] = force[i] + accel_bias[i] + noise_factor * sigma * accel_normals[i]
        variance = sigma * sigma
        imu[28], imu[32], imu[36] = variance, variance, variance
    if flags & TAKE_POSITION:
        sigma = stds[3]
        for i in range(POSE_SIZE):
            position[i] = 0.0
        spike = 0.0
        if outlier_m != 0.0:
            d0, d1, d2 = outlier_direction[0], outlier_direction[1], outlier_direction[2]
            spike = outlier_m / math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        for i in range(3):
            position[i] = x[i] + (noise_factor * sigma * position_normals[i] + spike * outlier_direction[i])
        position[6] = 1.0  # orientation (0, 0, 0, 1): not measured, covariance marks it (see below)
        variance = sigma * sigma
        position[7], position[14], position[21] = variance, variance, variance
        position[28], position[35], position[42] = UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE
    if flags & TAKE_VELOCITY:
        sigma = stds[4]
        for i in range(TWIST_SIZE):
            velocity[i] = 0.0
        for i in range(3):
            velocity[i] = x[3 + i] + noise_factor * sigma * velocity_normals[i]
        variance = sigma * sigma
        velocity[6], velocity[13], velocity[20] = variance, variance, variance
        velocity[27], velocity[34], velocity[41] = UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE


@dataclass
class SensorFrame:
    """The sensor messages of one step as float vectors (valid until the next :meth:`SensorSuite.sample`).

    ``imu``/``position``/``velocity`` hold the step's own samples when the matching ``has_*`` is
    true; ``late`` lists delayed samples delivered now as (topic, stamp step, vector), each with
    its own (older) stamp.
    """

    step: int = 0
    imu: np.ndarray = field(default_factory=lambda: np.zeros(IMU_SIZE))
    position: np.ndarray = field(default_factory=lambda: np.zeros(POSE_SIZE))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(TWIST_SIZE))
    has_imu: bool = False
    has_position: bool = False
    has_velocity: bool = False
    late: list[tuple[str, int, np.ndarray]] = field(default_factory=list)

    def topics(self) -> tuple[str, ...]:
        """The topics (relative names) of the step's own samples."""
        return tuple(t for t, has in (("imu", self.has_imu), ("position", self.has_position),
                                      ("velocity", self.has_velocity)) if has)


class SensorSuite:
    """The simulated sensors of one flight: schedule, random streams, bias states, the frame it fills."""

    def __init__(self, config: SensorsConfig, schedule: SensorSchedule, params: VehicleParams, seed: int) -> None:
        self.config = config
        self.schedule = schedule
        self.params = params
        imu = config.imu
        self.stds = np.array([imu.gyro_std, imu.accel_std, config.attitude.noise_std, config.position.noise_std,
                              config.velocity.noise_std])
        self._streams = {name: NormalBlocks(seed, "sensor." + name)
                         for name in ("gyro", "accel", "gyro_bias", "accel_bias", "attitude", "position", "velocity")}
        self._outlier_stream = NormalBlocks(seed, "fault.position_outlier")  # drawn only inside outlier windows
        self.gyro_bias = np.zeros(3)
        self.accel_bias = np.zeros(3)
        imu_dt = steps_per_sample(imu.rate_hz, schedule.dt, "sensors.imu.rate_hz") * schedule.dt
        self._gyro_walk = imu.gyro_bias_walk * math.sqrt(imu_dt)
        self._accel_walk = imu.accel_bias_walk * math.sqrt(imu_dt)
        self._zeros = np.zeros(3)
        self.frame = SensorFrame()
        self._pending: dict[int, list[tuple[str, int, np.ndarray]]] = {}
        self._late_frame = SensorFrame()

    def _take(self, name: str, wanted: bool) -> np.ndarray:
        return self._streams[name].take(3) if wanted else self._zeros

    def sample(self, k: int, x: np.ndarray, u_act: np.ndarray, packed: np.ndarray | None = None) -> SensorFrame:
        """The samples of step k of true state x with delivered wrench u_act (the suite's frame, refilled).

        ``packed``: the plant's parameters (with its disturbance): the accelerometer measures the specific
        force the plant actually feels (default: the vehicle's).
        """
        schedule, imu_config, p = self.schedule, self.config.imu, self.params
        imu_taken = bool(schedule.taken[Sensor.IMU][k])
        gyro = imu_taken and imu_config.gyro_enabled
        accel = imu_taken and imu_config.accel_enabled
        attitude = bool(schedule.taken[Sensor.ATTITUDE][k])
        position = bool(schedule.taken[Sensor.POSITION][k])
        velocity = bool(schedule.taken[Sensor.VELOCITY][k])
        if gyro and self._gyro_walk > 0.0:
            self.gyro_bias += self._gyro_walk * self._streams["gyro_bias"].take(3)
        if accel and self._accel_walk > 0.0:
            self.accel_bias += self._accel_walk * self._streams["accel_bias"].take(3)
        outlier = float(schedule.outlier_m[k]) if position else 0.0
        flags = ((TAKE_GYRO if gyro else 0) | (TAKE_ACCEL if accel else 0) | (TAKE_ATTITUDE if attitude else 0)
                 | (TAKE_POSITION if position else 0) | (TAKE_VELOCITY if velocity else 0))
        frame = self.frame
        frame.step = k
        frame.late = []
        sample_kernel(flags, x, u_act, p.packed if packed is None else packed, p.allocation, p.allocation_inverse,
                      float(schedule.noise_factor[k]),
                      self.stds, self._take("gyro", gyro), self._take("accel", accel),
                      self._take("attitude", attitude), self._take("position", position),
                      self._take("velocity", velocity), self.gyro_bias, self.accel_bias, outlier,
                      self._outlier_stream.take(3) if outlier else self._zeros, frame.imu, frame.position,
                      frame.velocity)
        on_time = {sensor: schedule.delay[sensor][k] == 0 for sensor in Sensor} if schedule.faults.faults else None
        if on_time is None:
            frame.has_imu, frame.has_position, frame.has_velocity = imu_taken or attitude, position, velocity
        else:
            self._hold_late(k, gyro, accel, attitude, position, velocity)
            frame.has_imu = (imu_taken and on_time[Sensor.IMU]) or (attitude and on_time[Sensor.ATTITUDE])
            frame.has_position = position and on_time[Sensor.POSITION]
            frame.has_velocity = velocity and on_time[Sensor.VELOCITY]
            frame.late = self._pending.pop(k, [])
        return frame

    def _hold_late(self, k: int, gyro: bool, accel: bool, attitude: bool, position: bool, velocity: bool) -> None:
        """Keep copies of this step's delayed samples for their delivery step; strip them from the frame."""
        schedule, frame = self.schedule, self.frame
        imu_delay = int(schedule.delay[Sensor.IMU][k]) if gyro or accel else 0
        attitude_delay = int(schedule.delay[Sensor.ATTITUDE][k]) if attitude else 0
        if imu_delay or attitude_delay:
            imu_part, attitude_part = frame.imu.copy(), frame.imu.copy()
            _clear_imu(attitude_part)
            attitude_part[0:13] = imu_part[0:13]  # orientation and its covariance only
            imu_part[0:4], imu_part[4:13] = (0.0, 0.0, 0.0, 1.0), 0.0
            imu_part[4] = NOT_PROVIDED
            if imu_delay:
                self._pending.setdefault(k + imu_delay, []).append(("imu", k, imu_part))
            if attitude_delay:
                self._pending.setdefault(k + attitude_delay, []).append(("imu", k, attitude_part))
            # what stays on time in this step's /imu
            if imu_delay and not attitude_delay:
                frame.imu[:] = attitude_part
            elif attitude_delay and not imu_delay:
                frame.imu[:] = imu_part
        for sensor, taken, vector in ((Sensor.POSITION, position, frame.position),
                                      (Sensor.VELOCITY, velocity, frame.velocity)):
            delay = int(schedule.delay[sensor][k]) if taken else 0
            if delay:
                self._pending.setdefault(k + delay, []).append((sensor.value, k, vector.copy()))
