"""The simulated vehicle: true state, delivered wrench after rotor saturation and lag, disturbances.

One step: the command held over [t_k, t_k+1] is saturated through the rotor limits, the rigid body
and the actuator lag are integrated with RK4 (ea_model.integrator.propagate), then the true state
is perturbed by the process disturbance x ← x ⊕ w, w ~ N(0, diag(std²)) (force/torque noise in the
velocity and rate groups).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ea_model.integrator import propagate
from ea_model.mixer import saturate_wrench
from ea_model.params import VehicleParams
from ea_model.state import ERROR_DIM, retract

from ea_sim.config import PlantConfig


def group_std(std4: tuple[float, ...] | np.ndarray) -> np.ndarray:
    """Expand (position, velocity, attitude, rates) stds to the 12 error coordinates."""
    return np.repeat(np.asarray(std4, dtype=float), 3)


@dataclass
class PlantState:
    """True vehicle state at ``time`` (step ``step``)."""

    x: np.ndarray  # 13-state
    u_act: np.ndarray  # wrench the rotors deliver now
    time: float
    step: int


def plant_init(
    x_nominal: np.ndarray, u_act0: np.ndarray, config: PlantConfig, rng: np.random.Generator
) -> PlantState:
    """Start at x_nominal ⊕ N(0, diag(initial_error_std²)) with the rotors delivering u_act0."""
    error = rng.standard_normal(ERROR_DIM) * group_std(config.initial_error_std)
    return PlantState(x=retract(x_nominal, error), u_act=np.array(u_act0, dtype=float), time=0.0, step=0)


def plant_step(
    state: PlantState,
    u_cmd: np.ndarray,
    dt: float,
    params: VehicleParams,
    config: PlantConfig,
    rng: np.random.Generator,
) -> PlantState:
    """Advance the true vehicle by one step under the held command ``u_cmd``."""
    x_next, u_next = propagate(state.x, state.u_act, saturate_wrench(u_cmd, params), dt, params)
    disturbance_std = group_std(config.process_noise_std)
    if np.any(disturbance_std > 0.0):
        x_next = retract(x_next, rng.standard_normal(ERROR_DIM) * disturbance_std)
    return PlantState(x=x_next, u_act=u_next, time=(state.step + 1) * dt, step=state.step + 1)
