"""Plant parameters (schema section ``sim.``): duration, process noise, initial error, divergence bound, faults,
initial command, an unmodelled disturbance.

They live in ea_model (like the sensor suite, ``ea_model.sensor_suite``) because every node reads some of
them (the flight's duration and fault schedule); the plant itself is ``ea_sim``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from ea_model.config import ConfigError, section, spec
from ea_model.faults import FAULTS_HELP, FaultSchedule, parse_faults


class InitialCommand(StrEnum):
    """The wrench the rotors deliver at t = 0: the reference's collective thrust, m g, or nothing (public code)."""

    REFERENCE = "reference"
    HOVER = "hover"
    ZERO = "zero"


@dataclass(frozen=True)
class DisturbanceConfig:
    """A constant body-frame force and torque on the plant that no model knows (to show rejection)."""

    force_n: tuple[float, ...] = spec((0.0, 0.0, 0.0), "body-frame force f_d^B on the plant [N]", length=3)
    torque_nm: tuple[float, ...] = spec((0.0, 0.0, 0.0), "body-frame torque tau_d^B on the plant [N m]", length=3)
    start_s: float = spec(0.0, "the disturbance acts from this time on [s]", minimum=0.0)
    end_s: float = spec(1.0e9, "... until this time [s] (default: the whole flight)", minimum=0.0)

    def __post_init__(self) -> None:
        if not self.end_s > self.start_s:
            raise ConfigError(f"parameter 'sim.disturbance.end_s' = {self.end_s!r} must exceed "
                              f"sim.disturbance.start_s = {self.start_s!r}")

    @property
    def active(self) -> bool:
        """Some force or torque is set."""
        return any(v != 0.0 for v in (*self.force_n, *self.torque_nm))


@dataclass(frozen=True)
class PlantConfig:
    """Run length, process disturbance and start-up error of the simulated vehicle."""

    duration_s: float = spec(20.0, "simulated flight time [s]", minimum=0.0, exclusive_minimum=True)
    process_noise_std: tuple[float, ...] = spec(
        (1.0e-6, 1.0e-4, 1.0e-6, 1.0e-4),
        "per-step std of the true-state disturbance for (position, velocity, attitude, rates)",
        minimum=0.0, length=4,
    )
    initial_error_std: tuple[float, ...] = spec(
        (0.05, 0.02, 0.005, 0.005),
        "std of the true start about the nominal start for (position, velocity, attitude, rates)",
        minimum=0.0, length=4,
    )
    divergence_bound_m: float = spec(
        10.0, "stop the run when the true or perceived position error exceeds this [m]",
        minimum=0.0, exclusive_minimum=True,
    )
    faults: str = spec("", FAULTS_HELP)
    initial_command: InitialCommand = spec(
        InitialCommand.REFERENCE,
        "the wrench the rotors deliver at t = 0: reference (the reference's collective thrust, no torque), hover "
        "(m g) or zero (the public code: the flight starts in free fall while the thrust builds up); sets "
        "initial.command",
    )
    disturbance: DisturbanceConfig = section(DisturbanceConfig, "disturbance.")

    def __post_init__(self) -> None:
        parse_faults(self.faults, "sim.faults")  # ConfigError naming the field, value and syntax

    def fault_schedule(self) -> FaultSchedule:
        """The parsed faults."""
        return FaultSchedule(parse_faults(self.faults, "sim.faults"))
