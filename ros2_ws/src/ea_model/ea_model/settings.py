"""Run-wide settings shared by every node: the step and the seed (top level of config/*.yaml)."""

from __future__ import annotations

from dataclasses import dataclass

from ea_model.config import spec


@dataclass(frozen=True)
class RunSettings:
    """Simulation step and seed."""

    dt: float = spec(0.001, "solution interval dt [s]", minimum=0.0, exclusive_minimum=True, maximum=0.1)
    seed: int = spec(0, "seed from which every random stream derives", minimum=0)
