#!/usr/bin/env python3
"""Benchmark of the ROS-free closed loop: prints JSON, asserts nothing.

Median cost of one closed-loop step split into plant (integration + sensor sampling), EKF (fusion +
prediction), reference and controller, in µs, and the steps per second of the whole loop at
dt = 1 ms. Reference point: RotorPy runs about 680 steps/s on a machine like this, with no
estimator in its loop; the project's goal is >= 20x that (13,600 steps/s) with EKF and INDI.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--preset", default="paper_text")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--mode", default="ea", choices=("baseline", "ea"))
    args = parser.parse_args()

    import numpy as np
    from ea_bringup.closed_loop import initial_wrench, run_closed_loop
    from ea_bringup.loop_config import flight_config
    from ea_controller.indi import controller_init, controller_step
    from ea_controller.virtual_input import lqr_gain
    from ea_estimator.ekf import ekf_fuse, ekf_init, ekf_predict, twist_covariance
    from ea_model.randomness import stream
    from ea_reference.reference import make_reference
    from ea_sim.plant import plant_init, plant_step
    from ea_sim.sensors import make_sensor_suite, sample_sensors

    config = flight_config(args.preset, {"controller.mode": args.mode})
    dt, params = config.settings.dt, config.vehicle
    reference = make_reference(config.reference, params)
    ref0 = reference.at(0.0)
    u0 = initial_wrench(ref0)
    plant = plant_init(ref0.state13(), u0, config.plant, stream(0, "plant.initial"))
    rng = stream(0, "plant.process")
    suite = make_sensor_suite(config.sensors, dt, 0)
    ekf = ekf_init(ref0.state13(), u0, config.estimator)
    ctrl = controller_init(u0, config.controller.mode)
    gain = lqr_gain(config.controller.lqr)
    costs: dict[str, list[float]] = {"plant_us": [], "ekf_us": [], "reference_us": [], "controller_us": []}
    clock = time.perf_counter
    for k in range(args.steps):
        t0 = clock()
        samples = sample_sensors(suite, k, plant.x, plant.u_act, params)
        t1 = clock()
        ekf = ekf_fuse(ekf, samples, params, config.estimator)
        t2 = clock()
        ref = reference.at(k * dt)
        t3 = clock()
        u_cmd, ctrl, _ = controller_step(ctrl, ekf.x, twist_covariance(ekf), ref, config.controller, params, dt, gain)
        t4 = clock()
        plant = plant_step(plant, u_cmd, dt, params, config.plant, rng)
        t5 = clock()
        ekf = ekf_predict(ekf, u_cmd, dt, params, config.estimator)
        t6 = clock()
        costs["plant_us"].append((t1 - t0 + t5 - t4) * 1e6)
        costs["ekf_us"].append((t2 - t1 + t6 - t5) * 1e6)
        costs["reference_us"].append((t3 - t2) * 1e6)
        costs["controller_us"].append((t4 - t3) * 1e6)

    start = clock()
    record = run_closed_loop(config, args.steps * dt, compute_nees=False)
    elapsed = clock() - start
    steps_per_s = len(record.time) / elapsed
    result = {
        "preset": config.preset,
        "mode": config.controller.mode,
        "dt_s": dt,
        "steps": args.steps,
        **{name: round(statistics.median(values), 1) for name, values in costs.items()},
        "closed_loop_steps_per_s": round(steps_per_s, 1),
        "real_time_factor": round(steps_per_s * dt, 3),
        "goal_steps_per_s": 13600,
        "rotorpy_reference_steps_per_s": 680,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
