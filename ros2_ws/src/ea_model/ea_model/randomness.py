"""Named, reproducible random streams: every stream derives from the one ``seed`` parameter."""

from __future__ import annotations

import zlib

import numpy as np


def stream(seed: int, name: str) -> np.random.Generator:
    """An independent generator for ``name`` (e.g. 'imu', 'position', 'process') under ``seed``.

    The same (seed, name) always gives the same sequence, in any process, so the node graph and
    the ROS-free loop draw identical noise.
    """
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, zlib.crc32(name.encode())])))
