"""Which sample each sensor takes at each step, and when it is delivered: one schedule for sim and estimator.

The schedule follows from the configuration alone (rates, enabled flags, outage windows and the
fault schedule ``sim.faults``), so the simulated sensors and the estimator compute the same one:
the sim takes exactly these samples and the estimator of the node graph knows, without a per-step
manifest, which messages of a step to wait for (:meth:`SensorSchedule.on_time`). Late samples
(``sensor_delay`` faults) keep their true stamp and are delivered ``delay`` steps later; the
estimator counts them as stale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ea_model.faults import DROPOUT_KINDS, FaultKind, FaultSchedule, delay_steps, parse_faults
from ea_model.sensor_suite import Sensor, SensorsConfig
from ea_model.timing import steps_per_sample

#: The message topic (relative name) that carries each sensor's samples (the AHRS attitude rides on /imu).
SENSOR_TOPICS = {Sensor.IMU: "imu", Sensor.ATTITUDE: "imu", Sensor.POSITION: "position", Sensor.VELOCITY: "velocity"}


@dataclass(frozen=True)
class SensorSchedule:
    """Per-step sampling plan of a flight of ``steps`` steps (arrays indexed by step k)."""

    steps: int
    dt: float
    taken: dict[Sensor, np.ndarray]  # bool (steps,): the sensor takes a sample at step k
    delay: dict[Sensor, np.ndarray]  # int (steps,): steps until a sample taken at k is delivered (0 = on time)
    noise_factor: np.ndarray  # float (steps,): factor on every sensor's white noise (noise_scale faults)
    outlier_m: np.ndarray  # float (steps,): position-fix spike size [m] (position_outlier faults)
    faults: FaultSchedule

    def on_time(self, sensor: Sensor, k: int) -> bool:
        """A sample of ``sensor`` taken at step k is delivered at step k."""
        return bool(self.taken[sensor][k] and self.delay[sensor][k] == 0)

    def topics_on_time(self, k: int) -> tuple[str, ...]:
        """The sensor topics (relative names) that carry a sample stamped t_k, delivered at step k."""
        return tuple(dict.fromkeys(SENSOR_TOPICS[s] for s in Sensor if self.on_time(s, k)))


def _in_windows(times: np.ndarray, windows: tuple[tuple[float, float], ...]) -> np.ndarray:
    inside = np.zeros(times.shape, dtype=bool)
    for start, end in windows:
        inside |= (times >= start) & (times < end)
    return inside


def sensor_schedule(sensors: SensorsConfig, faults_text: str, dt: float, steps: int) -> SensorSchedule:
    """The schedule of ``steps`` steps of dt; ConfigError for rates or delays that are not whole steps."""
    faults = FaultSchedule(parse_faults(faults_text))
    k = np.arange(steps)
    times = k * dt
    outages = sensors.outage_windows()
    taken: dict[Sensor, np.ndarray] = {}
    delay: dict[Sensor, np.ndarray] = {}
    for sensor in Sensor:
        period = steps_per_sample(sensors.rate_hz(sensor), dt, f"sensors.{sensor.value}.rate_hz")
        due = (k % period == 0) & ~_in_windows(times, outages[sensor])
        if not sensors.enabled(sensor):
            due[:] = False
        late = np.zeros(steps, dtype=np.int64)
        for fault in faults.faults:
            window = (times >= fault.start_s) & (times < fault.end_s)
            if DROPOUT_KINDS.get(fault.kind) == sensor:
                due &= ~window
            elif fault.kind == FaultKind.SENSOR_DELAY and fault.sensor == sensor.value:
                late = np.where(window, np.maximum(late, delay_steps(fault, dt)), late)
        taken[sensor] = due
        delay[sensor] = late
    noise_factor = np.ones(steps)
    outlier = np.zeros(steps)
    for fault in faults.faults:
        window = (times >= fault.start_s) & (times < fault.end_s)
        if fault.kind == FaultKind.NOISE_SCALE:
            noise_factor = np.where(window, noise_factor * fault.arg, noise_factor)
        elif fault.kind == FaultKind.POSITION_OUTLIER:
            outlier = np.where(window, outlier + fault.arg, outlier)
    return SensorSchedule(steps, dt, taken, delay, noise_factor, outlier, faults)
