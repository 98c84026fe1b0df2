"""Run-wide settings every node shares: the step, the seed, and the nominal initial conditions.

``dt`` and ``seed`` are top-level parameters of ``config/*.yaml``. The nominal initial conditions
(``initial.state``, ``initial.command``) are *derived* for each flight by ``ea_bringup`` from the
reference at t = 0 and ``sim.initial_command`` and handed to every node with the rest of the
resolved parameters; a preset does not set them (the defaults, hover at the origin, apply to a node
started on its own).
"""

from __future__ import annotations

from dataclasses import dataclass

from ea_model.config import ConfigError, Sections, spec
from ea_model.params import VehicleParams
from ea_model.state import HOVER_AT_ORIGIN, INPUT_DIM, QUAT, STATE_DIM

HOVER_COMMAND = (VehicleParams().hover_thrust, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RunSettings:
    """Simulation step and seed."""

    dt: float = spec(0.001, "solution interval dt [s]", minimum=0.0, exclusive_minimum=True, maximum=0.1)
    seed: int = spec(0, "seed from which every random stream derives", minimum=0)


@dataclass(frozen=True)
class InitialConditions:
    """The nominal start x0 (13-state) and the wrench u0 the rotors deliver at t = 0."""

    state: tuple[float, ...] = spec(
        HOVER_AT_ORIGIN,
        "nominal initial state x0: position [m], body velocity [m/s], quaternion (w, x, y, z), body rates "
        "[rad/s]; derived from the reference at t = 0 by ea_bringup (presets leave it out)",
        length=STATE_DIM,
    )
    command: tuple[float, ...] = spec(
        HOVER_COMMAND,
        "delivered wrench u0 at t = 0 (thrust [N], torques [N m]): the actuator state the plant, the "
        "estimator and the controller start from; derived from sim.initial_command by ea_bringup",
        length=INPUT_DIM,
    )

    def __post_init__(self) -> None:
        q = self.state[QUAT]
        norm = sum(v * v for v in q) ** 0.5
        if not abs(norm - 1.0) < 1e-6:
            raise ConfigError(f"parameter 'initial.state' = {list(self.state)}: the quaternion (elements 6-9) has "
                              f"norm {norm!r}; expected a unit quaternion (w, x, y, z)")


SECTIONS: Sections = {"": RunSettings, "vehicle.": VehicleParams, "initial.": InitialConditions}
"""The schema sections every node declares (the flight's step, seed, vehicle and initial conditions)."""
