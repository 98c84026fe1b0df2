"""Which control law a flight runs (``controller.law``), built in one place.

Every law is an :class:`ea_controller.indi.Controller`: the same ``step(odometry, setpoint, truth)``, ``observe``,
``mode`` (the live baseline | ea switch), ``u_cmd``/``u_act`` arrays and diagnostics vector, so the node, the
ROS-free loop, scoring and replay use any law unchanged.
"""

from __future__ import annotations

from ea_model.params import VehicleParams
from ea_model.settings import InitialConditions

from ea_controller.config import ControlLaw, ControllerConfig
from ea_controller.indi import Controller


def make_controller(dt: float, params: VehicleParams, config: ControllerConfig,
                    initial: InitialConditions | None = None) -> Controller:
    """The controller ``config`` asks for, its actuator model started at ``initial.command``."""
    if config.law == ControlLaw.GEOMETRIC:
        from ea_controller.geometric import GeometricController  # only when asked: its kernels are its own

        return GeometricController(dt, params, config, initial)
    return Controller(dt, params, config, initial)
