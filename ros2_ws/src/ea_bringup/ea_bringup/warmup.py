"""Compile every kernel once, before a flight's processes start (they then all load the cache).

numba compiles a kernel on its first call (and caches it, ``ea_model.jit``). Without a warm cache the
five processes of a graph would each compile the same kernels at once, on a first run or after a
kernel source changed: a minute of start-up on a small machine, inside the nodes' step timeouts.
:func:`warm_kernels` flies a few steps of the ROS-free loop for each virtual-input law and sensor
set, each estimator kind and control law, and validates one message of each kind, then marks the cache
directory warm.
"""

from __future__ import annotations

import subprocess
import sys
import time

from ea_model.jit import WARM_MARKER, cache_directory, kernels_warm


def warm_kernels() -> float:
    """Compile (or load) every hot kernel; returns the seconds it took."""
    start = time.monotonic()
    import numpy as np  # the stack: only in the warm-up process
    from ea_flight.flight_config import flight_config  # the stack: only in the warm-up process
    from ea_ros.protocol import layouts  # the stack: only in the warm-up process
    from ea_ros.validation import validate  # the stack: only in the warm-up process

    from ea_bringup.closed_loop import run_closed_loop  # the stack: only in the warm-up process

    for preset, mode in (("paper_text", "ea"), ("paper_code", "baseline")):
        run_closed_loop(flight_config(preset, {"controller.mode": mode}), 0.02)
    filters: tuple[dict[str, str | bool], ...] = ({"estimator.kind": "ukf"}, {"estimator.kind": "iekf"},
                                                   {"estimator.disturbance_states": True})
    for estimator in filters:
        run_closed_loop(flight_config("paper_text", {"controller.mode": "ea", **estimator}), 0.02)
    for law in ("indi", "geometric"):
        for awareness in ("additive", "parametric"):
            run_closed_loop(flight_config("paper_text", {"controller.mode": "ea", "controller.law": law,
                                                         "controller.awareness": awareness}), 0.02)
    _warm_real_time_batch()
    wire = layouts()
    for kind, topic in (("imu", "imu"), ("position", "position"), ("velocity", "velocity"), ("wrench", "cmd"),
                        ("odometry", "odom"), ("setpoint", "reference")):
        validate(kind, np.zeros(wire[topic].size), wire[topic].field_names)
    directory = cache_directory()
    directory.mkdir(parents=True, exist_ok=True)
    (directory / WARM_MARKER).write_text(f"{time.monotonic() - start:.1f} s\n")
    return time.monotonic() - start


def _warm_real_time_batch() -> None:
    """The estimator's catch-up kernel (real time only: no lockstep flight calls it)."""
    import numpy as np  # the stack: only in the warm-up process
    from ea_estimator.catch_up import StepBatch  # the stack: only in the warm-up process
    from ea_estimator.ekf import Estimator  # the stack: only in the warm-up process
    from ea_flight.flight_config import flight_config  # the stack: only in the warm-up process

    config = flight_config("paper_text", {})
    estimator = Estimator(config.settings.dt, config.vehicle, config.estimator, config.initial)
    batch = StepBatch(estimator, capacity=2)
    batch.add(estimator.u_act.copy(), None, None, None)
    batch.add(estimator.u_act.copy(), None, None, None)
    batch.run()
    assert np.all(np.isfinite(estimator.x))


def ensure_warm(quiet: bool = False) -> None:
    """Warm the kernel cache in a child process unless it is warm already (a few ms when it is)."""
    if kernels_warm():
        return
    if not quiet:
        print("compiling the numba kernels (once per source change: 1-3 minutes on 2 cores) ...", file=sys.stderr,
              flush=True)
    subprocess.run([sys.executable, "-m", "ea_bringup.warmup"], check=True)


if __name__ == "__main__":
    print(f"kernels compiled in {warm_kernels():.1f} s ({cache_directory()})")
