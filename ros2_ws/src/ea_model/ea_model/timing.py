"""The closed loop's clock: physics steps of dt, the control period, sample rates as whole steps.

Timing is one concept shared by every component: the plant steps at ``settings.dt``, the controller
acts every ``controller.period_steps`` steps, each sensor samples every ``steps_per_sample`` steps.
The parameters that more than one node reads live here, below every node package: the sim, the
estimator and the reference declare :class:`ControlLoop` (under the users' names ``controller.*``)
without importing the controller, and :class:`ea_controller.config.ControllerConfig` extends it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from ea_model.config import ConfigError, spec


class StateSource(StrEnum):
    """What state the controller flies on: the estimate (/odom) or the ground truth (Σ still from /odom)."""

    ESTIMATE = "estimate"
    TRUTH = "truth"


@dataclass(frozen=True)
class ControlLoop:
    """The controller parameters that the whole loop must agree on (schema section ``controller.``)."""

    period_steps: int = spec(
        1, "control period in physics steps: the command is computed every period_steps steps and held in "
           "between (physics stays at dt); a multiple of estimator.period_steps", minimum=1,
    )
    state_source: StateSource = spec(
        StateSource.ESTIMATE,
        "estimate: fly on /odom; truth: fly on the ground truth (EA still takes Σ from /odom), to tell estimator "
        "effects from controller effects")


def steps_per_sample(rate_hz: float, dt: float, name: str) -> int:
    """The sample period in steps; the rate must divide the step rate 1/dt exactly (ConfigError naming ``name``)."""
    ratio = 1.0 / (rate_hz * dt)
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-6 * ratio:
        raise ConfigError(
            f"parameter '{name}' = {rate_hz!r} Hz: the sample period must be a whole number of steps "
            f"of dt = {dt} s (allowed: 1/(n dt) for n = 1, 2, ..., at most {1.0 / dt:g} Hz)"
        )
    return steps
