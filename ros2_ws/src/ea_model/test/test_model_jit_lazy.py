"""``@kernel`` imports numba at the first kernel *call*, not when a kernel module is imported.

Each check runs in a fresh interpreter (what a node process is: nothing imported yet) with its own kernel
cache directory, so that what is imported, and when, is that process's own doing:

* importing kernel modules (the recorder's ``ea_ros.validation``, ``ea_model.rotations``) imports no numba;
* the first call makes every pending kernel's dispatcher and rebinds the module-level names to it (calls by
  name then go straight to numba), a wrapper kept elsewhere still works, from Python and inside a kernel;
* the results are the compiled kernels' (the same as numba's own dispatcher gives);
* numba's start-up skipped ``scipy.linalg`` (BLAS found on disk instead, the same ``_HAVE_BLAS``) and
  ``coverage`` (importable as usual afterwards); compiling a kernel that calls BLAS/LAPACK still works.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

MODULE = '''
import math

import numpy as np
from ea_model.jit import kernel


@kernel
def inner(x):
    return math.sqrt(x) + 1.0


@kernel
def caller(x):
    return inner(x) - 1.0


holder = {"f": inner}  # a wrapper kept outside the module's globals


def make_outer():
    f = holder["f"]

    @kernel
    def outer(x):
        return f(x) * 2.0  # a closure over the wrapper, inside a kernel

    return outer


outer = make_outer()


@kernel
def matmul(a, b):
    return a @ b


@kernel
def pseudo_inverse(a):
    return np.linalg.pinv(a)


def declare_late():
    @kernel
    def late(x):
        return x + 1.0

    return late
'''


def _run(tmp_path: Path, code: str) -> dict:
    (tmp_path / "lazy_probe.py").write_text(MODULE)
    env = dict(os.environ, EA_NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    env.pop("NUMBA_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    result: dict = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def test_importing_kernel_modules_imports_no_numba(tmp_path: Path) -> None:
    result = _run(tmp_path, """
        import json, sys
        import ea_model.rotations, ea_model.state, ea_ros.validation
        import lazy_probe
        from ea_model.jit import LazyKernel
        print(json.dumps({"numba": "numba" in sys.modules,
                          "lazy": type(ea_model.rotations.quat_to_rotmat).__name__ == "LazyKernel"
                                  and isinstance(lazy_probe.inner, LazyKernel)}))
    """)
    assert result == {"numba": False, "lazy": True}


def test_first_call_makes_every_dispatcher_and_rebinds_names(tmp_path: Path) -> None:
    result = _run(tmp_path, """
        import json, sys
        import numpy as np
        import lazy_probe
        from lazy_probe import inner as imported_before
        a = np.arange(9.0).reshape(3, 3) + np.eye(3)
        out = {"caller": lazy_probe.caller(4.0), "outer": lazy_probe.outer(4.0), "held": lazy_probe.holder["f"](9.0)}
        import numba
        from numba.core.registry import CPUDispatcher
        out["rebound"] = all(isinstance(getattr(lazy_probe, n), CPUDispatcher)
                             for n in ("inner", "caller", "matmul", "pseudo_inverse"))
        out["rebound_elsewhere"] = isinstance(imported_before, CPUDispatcher)  # this module's name too
        out["held_type"] = type(lazy_probe.holder["f"]).__name__
        out["held_signatures"] = len(lazy_probe.holder["f"].signatures)  # dispatcher attributes forward
        plain = numba.njit(cache=False)(lazy_probe.inner.py_func)
        out["same_as_numba"] = lazy_probe.inner(2.0) == plain(2.0)
        late = lazy_probe.declare_late()  # declared once numba is in: the dispatcher at once
        out["late_is_dispatcher"] = isinstance(late, CPUDispatcher) and late(1.0) == 2.0
        out["matmul"] = bool(np.array_equal(lazy_probe.matmul(a, a), a @ a))
        out["pinv"] = bool(np.allclose(lazy_probe.pseudo_inverse(a), np.linalg.pinv(a)))
        print(json.dumps(out))
    """)
    assert result == {"caller": 2.0, "outer": 6.0, "held": 4.0, "rebound": True, "rebound_elsewhere": True,
                      "held_type": "LazyKernel", "held_signatures": 1, "same_as_numba": True,
                      "late_is_dispatcher": True, "matmul": True, "pinv": True}


def test_numba_start_up_skips_scipy_linalg_and_coverage(tmp_path: Path) -> None:
    pytest.importorskip("scipy")
    result = _run(tmp_path, """
        import json, sys
        import lazy_probe
        lazy_probe.caller(4.0)  # numba imported, its CPU target initialised, a kernel compiled
        out = {"numba": "numba" in sys.modules, "scipy_linalg": "scipy.linalg" in sys.modules,
               "coverage_entry": "coverage" in sys.modules}
        import numba.np.arraymath
        out["have_blas"] = numba.np.arraymath._HAVE_BLAS
        try:
            import coverage  # noqa: F401
            out["coverage_importable"] = True
        except ImportError:
            out["coverage_importable"] = False
        print(json.dumps(out))
    """)
    try:
        import coverage  # noqa: F401
        installed = True
    except ImportError:
        installed = False
    assert result == {"numba": True, "scipy_linalg": False, "coverage_entry": False, "have_blas": True,
                      "coverage_importable": installed}
