"""The compiler of the hot path: ``@kernel`` = numba ``njit`` with an on-disk cache that cannot go stale.

Every compiled kernel of the stack is declared with :func:`kernel` (nopython mode, no fastmath, so
results are IEEE-exact and the same in every process). numba caches compiled machine code per
function, but invalidates a cache entry only when *that function's* source file changes, not when
a kernel it calls (and inlines) in another file does. To make a stale kernel impossible, the cache
directory is keyed by a hash of the source of every module listed in :data:`KERNEL_MODULES`: any
edit to any kernel gives a fresh directory and a full recompile (about a minute, once).

The directory is ``$EA_NUMBA_CACHE_DIR/<hash>`` (default ``<sys.prefix>/var/cache/ea_numba``).
Set ``NUMBA_DISABLE_JIT=1`` to run the kernels as plain Python (slow; for debugging).
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

F = TypeVar("F", bound=Callable[..., Any])

WARM_MARKER = ".warm"
"""File written into the cache directory once every kernel has been compiled there (ea_bringup.warmup)."""

#: Every module that defines or calls kernels (their source hashes key the cache directory).
KERNEL_MODULES = (
    "ea_model.jit",
    "ea_model.rotations",
    "ea_model.state",
    "ea_model.mixer",
    "ea_model.dynamics",
    "ea_model.integrator",
    "ea_model.jacobians",
    "ea_sim.plant",
    "ea_sim.sensors",
    "ea_estimator.ekf_kernels",
    "ea_estimator.ekf_batch",
    "ea_controller.control_kernels",
    "ea_ros.validation",
    "ea_analysis.metrics",
)


def _source_path(module: str) -> Path | None:
    """The file of ``package.module`` found without importing the package (find_spec of a submodule would
    import its parent: every node would import ea_analysis only to hash one file)."""
    package, _, name = module.partition(".")
    try:
        found = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if found is None or not found.submodule_search_locations:
        return None
    for location in found.submodule_search_locations:
        path = Path(location) / f"{name}.py"
        if path.is_file():
            return path
    return None


def kernel_source_hash() -> str:
    """sha256 (16 hex digits) over the sources of :data:`KERNEL_MODULES` (absent modules count as empty)."""
    digest = hashlib.sha256(importlib.metadata.version("numba").encode())
    for module in KERNEL_MODULES:
        path = _source_path(module)
        digest.update(module.encode())
        if path is not None and path.is_file():
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_directory() -> Path:
    """Where compiled kernels are cached for the current sources."""
    base = os.environ.get("EA_NUMBA_CACHE_DIR") or str(Path(sys.prefix) / "var" / "cache" / "ea_numba")
    return Path(base) / kernel_source_hash()


_configured: list[bool] = []


def kernel(function: F) -> F:
    """Compile ``function`` with numba (nopython, cached, IEEE-exact: no fastmath)."""
    import numba

    if not _configured:
        if not os.environ.get("NUMBA_CACHE_DIR"):
            cast(Any, numba.config).CACHE_DIR = str(cache_directory())
        _configured.append(True)
    return cast(F, numba.njit(cache=True, fastmath=False, nogil=True)(function))


def kernels_warm() -> bool:
    """Every kernel has been compiled into the cache for the current sources."""
    return (cache_directory() / WARM_MARKER).is_file()
