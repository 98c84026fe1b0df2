"""Fixed-step RK4 for the rigid body together with the first-order actuator lag.

The integrated state is (x in R^13, u_act in R^4): u_act is the wrench the rotors deliver and obeys
u_act_dot = (sat(u_cmd) - u_act) / tau with sat(u_cmd) held over the step (zero-order hold).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ea_model.dynamics import state_derivative
from ea_model.params import VehicleParams
from ea_model.rotations import quat_normalize
from ea_model.state import QUAT


def rk4(
    derivative: Callable[[float, np.ndarray], np.ndarray], y: np.ndarray, dt: float
) -> np.ndarray:
    """One classical Runge-Kutta 4 step of y_dot = derivative(s, y), s the time into the step."""
    k1 = derivative(0.0, y)
    k2 = derivative(0.5 * dt, y + 0.5 * dt * k1)
    k3 = derivative(0.5 * dt, y + 0.5 * dt * k2)
    k4 = derivative(dt, y + dt * k3)
    return y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def lag_factor(dt: float, time_constant: float) -> float:
    """alpha = 1 - exp(-dt/tau): exact discrete first-order lag under a held input."""
    return 1.0 - math.exp(-dt / time_constant)


def actuator_step(u_act: np.ndarray, u_target: np.ndarray, dt: float, params: VehicleParams) -> np.ndarray:
    """Exact discrete actuator lag: u_act(t+dt) for a held (already saturated) target."""
    return u_act + lag_factor(dt, params.actuator_time_constant) * (u_target - u_act)


def propagate(
    x: np.ndarray, u_act: np.ndarray, u_target: np.ndarray, dt: float, params: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate rigid body and actuator lag over dt with RK4; the quaternion is renormalized.

    ``u_target`` is the saturated command held over the step. Returns (x(t+dt), u_act(t+dt)).
    The actuator state is advanced with the exact exponential (the same map the controller and
    estimator use); inside the step the rigid body sees the exact lagged wrench at each stage.
    """
    tau = params.actuator_time_constant
    gap = u_act - u_target

    def wrench_at(s: float) -> np.ndarray:
        return u_target + gap * math.exp(-s / tau)

    x_next = rk4(lambda s, y: state_derivative(y, wrench_at(s), params), x, dt)
    x_next[QUAT] = quat_normalize(x_next[QUAT])
    return x_next, wrench_at(dt)
