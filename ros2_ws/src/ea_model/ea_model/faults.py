"""Sensor fault schedule (ROS-free): parsed from ``KIND:START-END[:ARG[:SENSOR]]`` strings.

The schedule lives in one parameter, ``sim.faults``: a comma-separated string of faults ('' = none),
e.g. ``"position_outage:2-4, position_outlier:6-8:25, noise_scale:10-12:3, sensor_delay:5-10:0.1:position"``.
Windows are [START, END) in simulated seconds. The schedule lives here, in the shared model, because
both the simulated sensors (``ea_sim``, which apply the faults) and the estimator (which must know
which samples of a step exist, see :mod:`ea_model.sensor_schedule`) read it.

Kinds:

* ``position_outage``, ``imu_dropout``, ``attitude_dropout`` (no ARG): the sensor takes no sample
  inside the window (no noise is drawn either); the estimator dead-reckons on its model.
* ``position_outlier:S-E:M``: every position fix inside the window gets a spike of M metres in a
  random direction (stream ``fault.position_outlier`` of the seed; the nominal noise streams are
  untouched). The reported σ stays the nominal one: the EKF's χ² gate has to reject them.
* ``noise_scale:S-E:F``: every sensor's white noise is F × σ inside the window (gyro, accel,
  attitude, position, velocity), but the samples still report the nominal σ (the estimator is not
  told). F > 0.
* ``sensor_delay:S-E:D:SENSOR`` with SENSOR one of imu, attitude, position, velocity: a sample of
  that sensor *taken* inside the window is delivered D seconds later (D rounded to whole steps,
  ≥ 1 step) still carrying its true stamp. Semantics: the estimator never fuses a measurement
  older than its current time (it has no state history to roll back), so a late sample is
  rejected as *stale* and counted (the estimator's per-sensor ``stale`` counter, graph and core).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum

from ea_model.config import ConfigError
from ea_model.sensor_suite import Sensor


class FaultKind(StrEnum):
    """Sensor fault kinds of ``sim.faults`` (see :mod:`ea_sim.faults`)."""

    POSITION_OUTAGE = "position_outage"
    IMU_DROPOUT = "imu_dropout"
    ATTITUDE_DROPOUT = "attitude_dropout"
    POSITION_OUTLIER = "position_outlier"
    NOISE_SCALE = "noise_scale"
    SENSOR_DELAY = "sensor_delay"


FAULTS_PARAMETER = "sim.faults"
DROPOUT_KINDS = {FaultKind.POSITION_OUTAGE: Sensor.POSITION, FaultKind.IMU_DROPOUT: Sensor.IMU,
                 FaultKind.ATTITUDE_DROPOUT: Sensor.ATTITUDE}
KINDS = tuple(kind.value for kind in FaultKind)
DELAY_SENSORS = tuple(sensor.value for sensor in Sensor)
SYNTAX = ("KIND:START-END[:ARG] with KIND one of " + ", ".join(KINDS)
          + " (position_outlier:S-E:METRES, noise_scale:S-E:FACTOR, sensor_delay:S-E:SECONDS:SENSOR with "
          + "SENSOR one of " + ", ".join(DELAY_SENSORS) + "); 0 <= START < END in seconds")
FAULTS_HELP = ("sensor faults, comma-separated " + SYNTAX + " ('' = none)")


@dataclass(frozen=True)
class Fault:
    """One fault: kind, window [start_s, end_s), argument (metres / factor / seconds), sensor."""

    kind: FaultKind
    start_s: float
    end_s: float
    arg: float = math.nan
    sensor: str = ""

    def active(self, time: float) -> bool:
        """True inside the window [start_s, end_s)."""
        return self.start_s <= time < self.end_s

    def text(self) -> str:
        """The fault in its parameter syntax."""
        out = f"{self.kind}:{self.start_s:g}-{self.end_s:g}"
        if not math.isnan(self.arg):
            out += f":{self.arg:g}"
        if self.sensor:
            out += f":{self.sensor}"
        return out


def _error(name: str, value: object, part: str, why: str) -> ConfigError:
    return ConfigError(f"parameter '{name}' = {value!r}: fault '{part}' {why}; allowed: {SYNTAX}")


def parse_fault(part: str, name: str = FAULTS_PARAMETER, value: object = None) -> Fault:
    """One ``KIND:START-END[:ARG[:SENSOR]]`` → Fault; ConfigError naming the field, value and syntax."""
    value = part if value is None else value
    fields = [f.strip() for f in part.strip().split(":")]
    kind = fields[0]
    if kind not in KINDS:
        raise _error(name, value, part, f"has unknown kind '{kind}'")
    if len(fields) < 2:
        raise _error(name, value, part, "has no window START-END")
    try:
        start, end = (float(v) for v in fields[1].split("-"))
    except ValueError:
        raise _error(name, value, part, f"window '{fields[1]}' is not START-END in seconds") from None
    if not (math.isfinite(start) and math.isfinite(end) and 0.0 <= start < end):
        raise _error(name, value, part, f"window '{fields[1]}' needs 0 <= START < END")
    args = fields[2:]
    wanted = 0 if kind in DROPOUT_KINDS else 2 if kind == "sensor_delay" else 1
    if len(args) != wanted:
        raise _error(name, value, part, f"takes {wanted} argument(s) after the window, got {len(args)}")
    arg, sensor = math.nan, ""
    if wanted:
        try:
            arg = float(args[0])
        except ValueError:
            raise _error(name, value, part, f"argument '{args[0]}' is not a number") from None
        if not (math.isfinite(arg) and arg > 0.0):
            raise _error(name, value, part, f"argument {args[0]} must be finite and > 0")
    if kind == "sensor_delay":
        sensor = args[1]
        if sensor not in DELAY_SENSORS:
            raise _error(name, value, part, f"has unknown sensor '{sensor}'")
    return Fault(FaultKind(kind), start, end, arg, sensor)


def parse_faults(value: str | Sequence[str], name: str = FAULTS_PARAMETER) -> tuple[Fault, ...]:
    """A comma string (or a list of strings) of faults → tuple of Fault (validated)."""
    if isinstance(value, str):
        parts: Iterable[str] = value.split(",")
    elif isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
        parts = (p for v in value for p in v.split(","))
    else:
        raise ConfigError(f"parameter '{name}' = {value!r}: must be a string; allowed: comma-separated {SYNTAX}")
    return tuple(parse_fault(p, name, value) for p in parts if p.strip())


def fault_windows(faults: str | Sequence[str]) -> list[tuple[str, float, float]]:
    """[(kind, from_s, to_s)] of a ``sim.faults`` value (for scoring and plots)."""
    return [(f.kind.value, f.start_s, f.end_s) for f in parse_faults(faults)]


def delay_steps(fault: Fault, dt: float) -> int:
    """The delay of a sensor_delay fault in whole steps of dt (≥ 1)."""
    steps = round(fault.arg / dt)
    if steps < 1 or abs(steps * dt - fault.arg) > 1e-9 + 1e-6 * fault.arg:
        raise ConfigError(f"parameter '{FAULTS_PARAMETER}': fault '{fault.text()}': delay {fault.arg:g} s must be a "
                          f"whole number (>= 1) of steps of dt = {dt} s")
    return steps


@dataclass(frozen=True)
class FaultSchedule:
    """The parsed faults plus what sample_sensors needs per step."""

    faults: tuple[Fault, ...] = ()

    def dropped(self, sensor: str, time: float) -> bool:
        """True when a dropout fault removes the sample of ``sensor`` at ``time``."""
        return any(DROPOUT_KINDS.get(f.kind) == sensor and f.active(time) for f in self.faults)

    def outlier_metres(self, time: float) -> float:
        """Size of the position outlier spike at ``time`` [m] (0 outside outlier windows)."""
        return sum(f.arg for f in self.faults if f.kind == "position_outlier" and f.active(time))

    def noise_factor(self, time: float) -> float:
        """Factor on every sensor's white noise at ``time`` (1 outside noise_scale windows)."""
        factor = 1.0
        for f in self.faults:
            if f.kind == "noise_scale" and f.active(time):
                factor *= f.arg
        return factor

    def delay(self, sensor: str, time: float, dt: float) -> int:
        """Steps of delay for a sample of ``sensor`` taken at ``time`` (0 = on time)."""
        return max((delay_steps(f, dt) for f in self.faults
                    if f.kind == "sensor_delay" and f.sensor == sensor and f.active(time)), default=0)
