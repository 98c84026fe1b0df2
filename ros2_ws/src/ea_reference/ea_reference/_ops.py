"""Elementary functions for code that runs on Python floats (hot path) and on numpy arrays (batches).

The trajectory and flatness formulas are written once, component-wise, with ``+ - * /`` and the
few transcendental functions below; :data:`SCALAR` uses ``math`` (fast for one instant, as the
1 kHz loop needs), :data:`ARRAY` uses numpy (for vectorized sampling).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

Num = Any  # float or np.ndarray of shape (N,)
Vec = tuple[Num, Num, Num]


def _clip01_scalar(u: float) -> float:
    return 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)


def _positive_scalar(x: float) -> float:
    return x if x > 0.0 else 0.0


def _asin_scalar(x: float) -> float:
    return math.asin(-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))


@dataclass(frozen=True)
class Ops:
    """The function set used by the component-wise formulas."""

    sin: Callable[[Num], Num]
    cos: Callable[[Num], Num]
    sqrt: Callable[[Num], Num]
    atan2: Callable[[Num, Num], Num]
    asin: Callable[[Num], Num]  # clipped to [-1, 1] first
    clip01: Callable[[Num], Num]
    positive: Callable[[Num], Num]  # max(x, 0)
    zeros_like: Callable[[Num], Num]
    smallest: Callable[[Num], float]  # min over a batch (identity for a scalar)


SCALAR = Ops(
    sin=math.sin,
    cos=math.cos,
    sqrt=math.sqrt,
    atan2=math.atan2,
    asin=_asin_scalar,
    clip01=_clip01_scalar,
    positive=_positive_scalar,
    zeros_like=lambda t: 0.0,
    smallest=lambda x: x,
)

ARRAY = Ops(
    sin=np.sin,
    cos=np.cos,
    sqrt=np.sqrt,
    atan2=np.arctan2,
    asin=lambda x: np.arcsin(np.clip(x, -1.0, 1.0)),
    clip01=lambda u: np.clip(u, 0.0, 1.0),
    positive=lambda x: np.maximum(x, 0.0),
    zeros_like=lambda t: np.zeros_like(t, dtype=float),
    smallest=lambda x: float(np.min(x)) if np.size(x) else math.inf,
)


def dot(a: Vec, b: Vec) -> Num:
    """a · b."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec, b: Vec) -> Vec:
    """a × b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
