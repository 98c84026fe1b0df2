"""Can the vehicle fly this reference? Peak demands of the reference against what the actuators can give.

Checked before a flight starts (``run.py``): over the whole reference (sampled at every physics step)
* collective thrust m |a + g e_z| against the most the actuators deliver (``vehicle.saturation``: all
  four rotors at Ω_max, 4 k_T Ω_max², or the top of the wrench box's ``box_thrust_range``);
* its vertical part m |a_z + g| against the same (beyond it the vehicle cannot hold its altitude);
* downward acceleration -a_z against what the least thrust gives, g - T_min / m (T_min = 0 for the
  rotors, the bottom of ``box_thrust_range`` for the wrench box);
* tilt, the angle of a + g e_z from the vertical, against the tilt at which full thrust still holds
  the altitude, acos(m g / T_max,collective);
* body angular acceleration per axis against what the plant's own saturation
  (:func:`ea_model.mixer.saturate_wrench`) delivers at hover thrust, over the inertia: with
  ``rotor``, two rotors at Ω_max and the other two with the rest of m g (yaw through the rotor drag
  torques); with ``wrench_box``, the box's torque limits ``box_torque_limit`` / J.
A demand above its limit is *infeasible*: the run warns, naming the quantity, the demand and the
limit (the flatness law's thrust cap then trades lateral acceleration for lift, so the vehicle lags
the reference but stays upright). A demand above twice its limit is refused unless the user allows
it, on the quantities whose excess nothing absorbs: the vertical ones (vertical thrust, downward
acceleration), since a vehicle that cannot hold its altitude falls (and at zero thrust the rotors
have no torque left). Collective thrust and tilt only warn: the thrust cap absorbs their excess.
Angular acceleration only warns: the saturation never trades lift for torque (``rotor``: thrust
first, then roll/pitch, then yaw; ``wrench_box``: each component clipped on its own), so a torque
the actuators cannot give costs attitude lag, not altitude. The paper's own experiments (the
T = 10 s lemniscate's yaw demand, the 5 and 8 m/s awareness steps, whose C^4 edges ask up to 5.4x
the roll authority) warn and fly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ea_flight.flight_config import FlightConfig
from ea_model.mixer import saturate_wrench
from ea_model.params import Saturation, VehicleParams
from ea_reference.reference import make_reference

REFUSE_FACTOR = 2.0
_TORQUE_PROBE_FACTOR = 1e3
"""The asked torque is this many times any torque the actuators could give: it always saturates."""


@dataclass(frozen=True)
class Demand:
    """One checked quantity: its peak demand over the reference, the vehicle's limit, and when it peaks."""

    quantity: str
    unit: str
    demand: float
    limit: float
    at_s: float
    refusable: bool = True  # False: the thrust cap or the saturation's priority absorbs the excess

    @property
    def ratio(self) -> float:
        """demand / limit."""
        return self.demand / self.limit if self.limit > 0.0 else math.inf

    @property
    def infeasible(self) -> bool:
        """The demand exceeds what the vehicle can give."""
        return self.ratio > 1.0

    @property
    def refused(self) -> bool:
        """The demand exceeds REFUSE_FACTOR times the limit on a quantity nothing absorbs."""
        return self.refusable and self.ratio > REFUSE_FACTOR

    def text(self) -> str:
        """'yaw angular acceleration 3.21 rad/s^2 at t = 1.2 s exceeds the limit 2.79 rad/s^2 (1.15x)'."""
        return (f"{self.quantity} {self.demand:.3g} {self.unit} at t = {self.at_s:.2f} s exceeds the limit "
                f"{self.limit:.3g} {self.unit} ({self.ratio:.2f}x)")


def angular_acceleration_limits(params: VehicleParams) -> np.ndarray:
    """Largest |ω̇| per body axis at hover thrust: the torque the plant's saturation delivers, over J.

    The torque is asked of :func:`ea_model.mixer.saturate_wrench` itself (the one model of what the
    actuators give, ``vehicle.saturation`` included): a far too large torque about one axis, both signs,
    at hover thrust; what comes back is that axis's authority. With ``rotor`` saturation (thrust first,
    then roll/pitch, then yaw) that is two rotors at Ω_max and the other two with the rest of m g;
    with ``wrench_box`` it is ``box_torque_limit``. J ω̇ = τ (the ω̇ rows of eq:x_dot_big),
    gyroscopic and damping terms neglected (a bound on the torque, not a simulation of the flight).
    """
    probe = _TORQUE_PROBE_FACTOR * max(params.max_collective_thrust * params.arm_length,
                                       max(params.box_torque_limit))
    limits = np.empty(3)
    for axis in range(3):
        delivered = []
        for sign in (1.0, -1.0):
            wrench = np.zeros(4)
            wrench[0] = params.hover_thrust
            wrench[axis + 1] = sign * probe
            delivered.append(abs(float(saturate_wrench(wrench, params)[axis + 1])))
        limits[axis] = min(delivered) / params.inertia[axis]
    return limits


def thrust_range(params: VehicleParams) -> tuple[float, float]:
    """(least, most) collective thrust the actuators deliver [N]: the rotors' [0, 4 k_T Ω_max²] or the box's range."""
    if params.saturation == Saturation.WRENCH_BOX:
        return float(params.box_thrust_range[0]), params.max_collective_thrust
    return 0.0, params.max_collective_thrust


def reference_demands(config: FlightConfig, duration_s: float) -> list[Demand]:
    """Peak demands of ``config.reference`` over [0, duration_s] against the vehicle's limits."""
    params = config.vehicle
    dt = config.settings.dt
    times = np.arange(max(round(duration_s / dt), 1)) * dt
    samples = make_reference(config.reference, params).sample(times)
    specific = samples.acceleration + np.array([0.0, 0.0, params.gravity])
    thrust = params.mass * np.linalg.norm(specific, axis=1)
    vertical = params.mass * np.abs(specific[:, 2])
    tilt = np.degrees(np.arccos(np.clip(specific[:, 2] / np.maximum(np.linalg.norm(specific, axis=1), 1e-12), -1, 1)))
    least, full = thrust_range(params)
    tilt_limit = math.degrees(math.acos(min(params.hover_thrust / full, 1.0)))
    descent_limit = max(params.gravity - least / params.mass, 0.0)
    demands = [
        _peak("collective thrust", "N", thrust, full, times, refusable=False),
        _peak("vertical thrust", "N", vertical, full, times),
        _peak("downward acceleration", "m/s^2", np.maximum(-samples.acceleration[:, 2], 0.0), descent_limit, times),
        _peak("tilt", "deg", tilt, tilt_limit, times, refusable=False),
    ]
    limits = angular_acceleration_limits(params)
    for axis, name in enumerate(("roll", "pitch", "yaw")):
        demands.append(_peak(f"{name} angular acceleration", "rad/s^2",
                             np.abs(samples.body_angular_acceleration[:, axis]), float(limits[axis]), times,
                             refusable=False))
    return demands


def _peak(quantity: str, unit: str, values: np.ndarray, limit: float, times: np.ndarray,
          refusable: bool = True) -> Demand:
    finite = np.where(np.isfinite(values), values, np.inf)
    index = int(np.argmax(finite))
    return Demand(quantity, unit, float(finite[index]), float(limit), float(times[index]), refusable)
