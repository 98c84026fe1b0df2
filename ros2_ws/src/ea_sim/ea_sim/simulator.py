"""The simulated world of one flight: the true vehicle, its sensors and the stop test (ROS-free).

:class:`Simulator` is what the ROS-free loop composes and what ``ea_sim``'s node wraps: per step,
:meth:`sense` (the samples of t_k), then, once cmd_k is known, :meth:`stop_reason` and
:meth:`advance`. Its outputs are the float vectors of the sim's messages (ODOM_* of ea_model.state,
IMU_*/POSE_*/TWIST_* of ea_model.sensor_suite):
``truth`` (/sim/ground_truth, zero covariances) and ``applied_wrench`` (/sim/applied_wrench, the
wrench the rotors deliver at t_k), refreshed by :meth:`sense`.
"""

from __future__ import annotations

import numpy as np
from ea_model.mixer import WRENCH_SIZE, WRENCH_THRUST, WRENCH_TORQUE
from ea_model.params import VehicleParams
from ea_model.plant_config import PlantConfig
from ea_model.sensor_schedule import SensorSchedule, sensor_schedule
from ea_model.sensor_suite import SensorsConfig
from ea_model.settings import InitialConditions
from ea_model.state import ODOM_SIZE, state_to_odometry_into

from ea_sim.plant import Plant
from ea_sim.sensors import SensorFrame, SensorSuite
from ea_sim.stopping import stop_reason


class Simulator:
    """Plant + sensors of a flight of ``steps`` steps, seeded by ``seed``."""

    def __init__(self, dt: float, steps: int, params: VehicleParams, plant: PlantConfig, sensors: SensorsConfig,
                 initial: InitialConditions, seed: int) -> None:
        self.dt = dt
        self.steps = steps
        self.config = plant
        self.schedule: SensorSchedule = sensor_schedule(sensors, plant.faults, dt, steps + 1)
        self.plant = Plant(np.asarray(initial.state), np.asarray(initial.command), params, plant, dt, seed)
        self.sensors = SensorSuite(sensors, self.schedule, params, seed)
        self.truth = np.zeros(ODOM_SIZE)
        self.applied_wrench = np.zeros(WRENCH_SIZE)

    @property
    def x(self) -> np.ndarray:
        """The true 13-state now (a live view)."""
        return self.plant.x

    @property
    def u_act(self) -> np.ndarray:
        """The wrench the rotors deliver now (a live view)."""
        return self.plant.u_act

    def sense(self, k: int) -> SensorFrame:
        """Step k's ground truth, delivered wrench and sensor samples (the frame is reused every step)."""
        plant = self.plant
        state_to_odometry_into(plant.x, self.truth)
        self.applied_wrench[WRENCH_THRUST] = plant.u_act[0]
        self.applied_wrench[WRENCH_TORQUE] = plant.u_act[1:4]
        return self.sensors.sample(k, plant.x, plant.u_act, plant.packed)

    def stop_reason(self, k: int, estimate_position: np.ndarray, reference_position: np.ndarray) -> str:
        """The stop test after cmd_k ('' = go on); see :func:`ea_sim.stopping.stop_reason`."""
        return stop_reason(k, self.dt, self.plant.x, estimate_position, reference_position,
                           self.config.divergence_bound_m)

    def advance(self, u_cmd: np.ndarray) -> None:
        """Integrate from t_k to t_{k+1} under the held command ``u_cmd``."""
        self.plant.step(u_cmd)
