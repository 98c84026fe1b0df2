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
    parser.add_argument("--graph-runs", type=int, default=3, help="graph flights for the real-time factor (0 = skip)")
    parser.add_argument("--graph-duration", type=float, default=3.0, help="simulated seconds per graph flight")
    parser.add_argument("--domain-id", type=int, default=95)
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
    if args.graph_runs > 0:
        result["graph"] = graph_figures(args, config)
    print(json.dumps(result, indent=2))
    return 0


def graph_figures(args: argparse.Namespace, config) -> dict:
    """Lockstep graph with the recorder on: real-time factor (median of runs), per-node step latency, bag size.

    Latencies come from the recorder's receive times (wall clock) of the stamped messages:
    estimator = /odom(t_k) after the last sample of t_k; controller = /cmd(t_k) after the later of
    /odom(t_k) and /reference(t_k); sim = /sim/step(t_k+1) after /cmd(t_k). The recorder's receive
    time includes the transport delay to the recorder, the same for every topic.
    """
    import shutil
    import tempfile

    from ea_bringup.graph import run_graph
    from mcap.reader import make_reader

    factors, stepping, latencies, sizes = [], [], {"sim": [], "estimator": [], "controller": []}, []
    for run in range(args.graph_runs):
        out = Path(tempfile.mkdtemp(prefix="ea_bench_"))
        start = time.perf_counter()
        bag = run_graph(args.preset, {"controller.mode": args.mode}, args.graph_duration, out, args.domain_id + run)
        wall = time.perf_counter() - start
        log = (out / "logs" / "sim.log").read_text()
        stepping_s = float(log.split(" s wall (")[0].rsplit(" in ", 1)[1]) if " s wall (" in log else wall
        factors.append(args.graph_duration / wall)
        stepping.append(args.graph_duration / stepping_s)
        sizes.append(sum(f.stat().st_size for f in bag.iterdir()) / args.graph_duration * 60.0 / 1e6)
        received: dict[str, dict[int, int]] = {}
        with open(next(bag.glob("*.mcap")), "rb") as handle:
            for _schema, channel, message in make_reader(handle).iter_messages():
                stamp = int.from_bytes(message.data[4:8], "little") * 10**9 + int.from_bytes(message.data[8:12],
                                                                                              "little")
                received.setdefault(channel.topic, {})[stamp] = message.log_time
        step_ns = round(config.settings.dt * 1e9)
        for stamp, odom_time in received.get("/odom", {}).items():
            inputs = [received[t][stamp] for t in ("/imu", "/position", "/velocity") if stamp in received.get(t, {})]
            if inputs:
                latencies["estimator"].append((odom_time - max(inputs)) / 1e3)
            if stamp in received.get("/cmd", {}) and stamp in received.get("/reference", {}):
                latencies["controller"].append((received["/cmd"][stamp] - max(odom_time,
                                                received["/reference"][stamp])) / 1e3)
            if stamp in received.get("/cmd", {}) and stamp + step_ns in received.get("/sim/step", {}):
                latencies["sim"].append((received["/sim/step"][stamp + step_ns] - received["/cmd"][stamp]) / 1e3)
        shutil.rmtree(out, ignore_errors=True)
    return {
        "flights": args.graph_runs,
        "simulated_s_each": args.graph_duration,
        "real_time_factor_median": round(statistics.median(factors), 3),
        "real_time_factor_stepping_only_median": round(statistics.median(stepping), 3),
        "mean_step_latency_us": {k: round(statistics.fmean(v), 1) if v else None for k, v in latencies.items()},
        "bag_mb_per_simulated_minute": round(statistics.median(sizes), 1),
        "goal_real_time_factor": 1.0,
    }


if __name__ == "__main__":
    sys.exit(main())
