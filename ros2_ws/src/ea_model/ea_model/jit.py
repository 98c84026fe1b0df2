"""The compiler of the hot path: ``@kernel`` = numba ``njit`` with an on-disk cache that cannot go stale.

Every compiled kernel of the stack is declared with :func:`kernel` (nopython mode, no fastmath, so
results are IEEE-exact and the same in every process). numba caches compiled machine code per
function, but invalidates a cache entry only when *that function's* source file changes, not when
a kernel it calls (and inlines) in another file does. To make a stale kernel impossible, the cache
directory is keyed by a hash of the source of every module listed in :data:`KERNEL_MODULES`: any
edit to any kernel gives a fresh directory and a full recompile (about a minute, once).

The directory is ``$EA_NUMBA_CACHE_DIR/<hash>`` (default ``<sys.prefix>/var/cache/ea_numba``).
Set ``NUMBA_DISABLE_JIT=1`` to run the kernels as plain Python (slow; for debugging).

numba is imported at the first *call* of a kernel, not when a kernel module is imported: ``@kernel``
returns a :class:`LazyKernel` until then, and that first call makes the numba dispatcher of every kernel
declared so far and rebinds every module-level name that held one of them to its dispatcher (calls by
those names then go straight to numba; a reference kept elsewhere forwards, one Python call more).
A process that imports kernel modules without calling a kernel (the recorder: ``ea_ros.validation``)
never imports numba (~0.3-0.5 s of CPU). Two optional imports numba makes on the way are skipped
(:func:`_import_numba`): ``coverage`` (when no coverage measurement is running) and ``scipy.linalg``
(which numba's CPU target imports only to ask whether BLAS is there): ~0.3-0.4 s of CPU in each node.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
import threading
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
    "ea_estimator.ukf_kernels",
    "ea_estimator.iekf_kernels",
    "ea_estimator.disturbance_kernels",
    "ea_controller.control_kernels",
    "ea_controller.geometric_kernels",
    "ea_ros.validation",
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
    import importlib.metadata  # ~30 ms: only where the hash is computed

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


NUMBA_OPTIONS: dict[str, Any] = {"cache": True, "fastmath": False, "nogil": True}
"""The options of every kernel's ``numba.njit`` (nopython, cached, IEEE-exact: no fastmath)."""

_lock = threading.RLock()
_pending: list[LazyKernel] = []  # declared, no dispatcher yet (numba not imported by this module yet)
_numba: list[Any] = []  # [the numba module] once imported and configured


class LazyKernel:
    """A kernel until numba is needed: the first call (or a dispatcher attribute such as ``signatures``)
    makes the dispatcher of every pending kernel (:func:`materialize_kernels`) and forwards to its own."""

    def __init__(self, function: Callable[..., Any]) -> None:
        functools.update_wrapper(self, function)
        self.py_func = function
        self.dispatcher: Any = None

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        dispatcher = self.dispatcher
        if dispatcher is None:
            materialize_kernels()
            dispatcher = self.dispatcher
        return dispatcher(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # only for what the wrapper itself lacks
        if name.startswith("__") or name == "dispatcher":
            raise AttributeError(name)
        if self.dispatcher is None:
            materialize_kernels()
        return getattr(self.dispatcher, name)

    def __repr__(self) -> str:
        return f"<kernel {self.py_func.__module__}.{self.py_func.__qualname__}>"


def _blas_check(ensure_blas: Callable[[], None]) -> Callable[[], None]:
    """numba.np.linalg.ensure_blas (``ensure_blas``) without its import of scipy.linalg (~0.25-0.35 s of CPU)
    where scipy.linalg.cython_blas is found on disk (numba's compiled BLAS wrappers import it themselves at
    their first call); numba's check of its Fortran integer width still runs. Elsewhere the real check."""

    def check() -> None:
        from numba.np import linalg  # lazily: at the first kernel call (see the module docstring)

        spec = importlib.util.find_spec("scipy")
        locations = [] if spec is None else list(spec.submodule_search_locations or [])
        if any(Path(location, "linalg").glob("cython_blas*") for location in locations):
            linalg._check_lapack_int_width()
        else:
            ensure_blas()

    return check


def _import_numba() -> Any:
    """Import numba and point its cache at :func:`cache_directory`; without two optional imports:

    * ``coverage``, which numba imports if installed to report the lines it compiles to a coverage
      measurement that is running. Hidden only when it is not imported yet, i.e. no measurement runs
      in this process (a running one has imported it), and importable as usual afterwards.
    * ``scipy.linalg``, which numba's CPU target imports once, when it first loads or compiles a kernel,
      only to set ``numba.np.arraymath._HAVE_BLAS`` (whether ``np.dot`` may call BLAS): the same answer
      is given by :func:`_blas_check` while those registries load. Compiling a kernel that
      uses BLAS or LAPACK still imports scipy.linalg through numba's own checks.
    """
    hide_coverage = "coverage" not in sys.modules
    if hide_coverage:
        sys.modules["coverage"] = None  # type: ignore[assignment]  # import coverage -> ImportError
    try:
        import numba  # lazily: at the first kernel call (see the module docstring)
    finally:
        if hide_coverage and "coverage" in sys.modules and sys.modules["coverage"] is None:
            del sys.modules["coverage"]
    if not os.environ.get("NUMBA_CACHE_DIR"):
        cast(Any, numba.config).CACHE_DIR = str(cache_directory())
    try:
        from numba.core.cpu import CPUContext  # lazily: at the first kernel call (see the module docstring)

        load = CPUContext.load_additional_registries
        if not getattr(load, "_ea_lazy_blas", False) and "numba.np.arraymath" not in sys.modules:

            @functools.wraps(load)
            def load_additional_registries(self: Any) -> None:
                from numba.np import linalg  # lazily: at the first kernel call (see the module docstring)

                if "numba.np.arraymath" in sys.modules or "scipy.linalg" in sys.modules:
                    load(self)
                    return
                ensure_blas = linalg.ensure_blas
                linalg.ensure_blas = _blas_check(ensure_blas)
                try:
                    load(self)
                finally:
                    linalg.ensure_blas = ensure_blas

            load_additional_registries._ea_lazy_blas = True  # type: ignore[attr-defined]
            cast(Any, CPUContext).load_additional_registries = load_additional_registries
    except (ImportError, AttributeError):  # another numba layout: its own (slower) start-up
        pass
    from numba.extending import typeof_impl  # lazily: at the first kernel call (see the module docstring)

    @typeof_impl.register(LazyKernel)
    def _typeof_lazy_kernel(value: LazyKernel, context: Any) -> Any:
        # a wrapper kept outside a module's globals and used inside a kernel types as its dispatcher
        if value.dispatcher is None:
            materialize_kernels()
        return typeof_impl(value.dispatcher, context)

    return numba


def materialize_kernels() -> None:
    """Import numba (once) and make the dispatcher of every kernel declared so far; rebind the module-level
    names holding their :class:`LazyKernel` (every loaded module) to the dispatchers. Idempotent."""
    with _lock:
        if not _numba:
            _numba.append(_import_numba())
        if not _pending:
            return
        numba = _numba[0]
        made = {}
        for lazy in _pending:
            lazy.dispatcher = numba.njit(**NUMBA_OPTIONS)(lazy.py_func)
            made[id(lazy)] = lazy.dispatcher
        _pending.clear()
        for module in list(sys.modules.values()):
            namespace = getattr(module, "__dict__", None)
            if not isinstance(namespace, dict):
                continue
            for name, value in list(namespace.items()):
                if type(value) is LazyKernel and id(value) in made:
                    namespace[name] = made[id(value)]


def kernel(function: F) -> F:
    """Compile ``function`` with numba (nopython, cached, IEEE-exact: no fastmath) at its first call.

    Before numba is imported this returns a :class:`LazyKernel` (numba is imported at the first call of
    any kernel); afterwards the numba dispatcher itself.
    """
    with _lock:
        if _numba:
            return cast(F, _numba[0].njit(**NUMBA_OPTIONS)(function))
        lazy = LazyKernel(function)
        _pending.append(lazy)
        return cast(F, lazy)


def kernels_warm() -> bool:
    """Every kernel has been compiled into the cache for the current sources."""
    return (cache_directory() / WARM_MARKER).is_file()
