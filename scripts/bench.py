#!/usr/bin/env python3
"""Speed figures of the stack as JSON, every one a ratio to something measured in the same run; asserts nothing.

* core: steps per second of the ROS-free closed loop at dt = 1 ms (plant + sensors, EKF, reference,
  INDI/EA), its cost split per component (µs per step), and, with --rotorpy-python PATH (a python
  with rotorpy 3.0.0 installed; never a dependency of this project), RotorPy's Multirotor + SE3Control
  at dt = 1 ms measured right after: the ratio core / RotorPy.
* recording: core steps/s without a recording, with the compact record.zip and with the bag (the default),
  flown alternately; the bag's slowdown (goal ≤ 2×), the bytes of each and what record.zip saves per flight.
* codec: µs per message of ea_bag's hand-written CDR codec (FixedLayout.encode / encode_many / decode,
  encode_diagnostics) against rclpy.serialization.serialize_message / deserialize_message of the same messages.
* graph: the lockstep node graph's wall time per step against its floor — the same processes, topics,
  message types and QoS with the computation removed (bench floor mode: every node publishes fixed
  payloads with the step's stamp instead of simulating, estimating and controlling) — flown in the same
  run, alternately.
* scoring: seconds to score a 20 s graph bag and a 20 s core record.
* main command: wall seconds of the README's main command (``./scripts/run.py --mode ea --period 20
  --cycles 1``: a 20 s graph flight, scored), after set-up, as a subprocess; with its start-up (below).
* start-up (``--startup-repeats N``, default 3): short flights (``run.py --duration 0.2 --no-score``) whose
  processes are traced (:data:`STARTUP_TRACER`): seconds from launching the nodes to simulation step 0 (and to
  step 1, the first closed loop), per node — python start, imports, node build (of which loading the compiled
  kernels and the /parameter_events wait), CPU seconds until ready — and the critical path: the node ready last,
  then DDS discovery until the sim's subscriber gate passed, then the gate to step 0. Medians and every total.
* real time (``--real-time-s S``): real-time flights of S simulated seconds at the default (paper's) rates and
  at the lighter setting (:data:`REAL_TIME_SETTINGS`), and the README's live switch (12 s, baseline → EA at
  7 s): late and skipped control steps, command latency p99 and largest, tracking RMSE against the lockstep
  flight of the same seed, the machine's load before each.
* bag writing/reading and the Foxglove bridge's cost to a publisher (``bench_extra.py``).
* derivation: µs per source message of a bag's derived topics at the end of a flight (``BagDerivation.write``:
  /tf, /tf_static, controller/ea_diagnostics, flight/errors), the bulk path against the per-message one it
  replaced, alternately in this run, on a core flight's source messages collected one by one as the graph's
  recorder collects them (wall and CPU time, the load before each; and whether both wrote the same file).
* the machine's load average before and after.

``--only NAMES`` runs a subset, e.g. the start-up figures alone (1-2 minutes; domains DOMAIN+20 and +25):

  ./scripts/bench.py --only startup,main_command --startup-repeats 5 --domain-id 30
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

if TYPE_CHECKING:
    import numpy as np
    from ea_bag.codec import FixedLayout

ROTORPY_SNIPPET = r"""
import sys, time, numpy as np
from rotorpy.vehicles.multirotor import Multirotor
from rotorpy.vehicles.crazyflie_params import quad_params
from rotorpy.controllers.quadrotor_control import SE3Control
from rotorpy.trajectories.hover_traj import HoverTraj
steps = int(sys.argv[1])
vehicle = Multirotor(quad_params)
controller = SE3Control(quad_params)
trajectory = HoverTraj()
state = {'x': np.zeros(3), 'v': np.zeros(3), 'q': np.array([0, 0, 0, 1.0]), 'w': np.zeros(3),
         'wind': np.zeros(3), 'rotor_speeds': np.ones(4) * 1788.53}
dt = 0.001
def run(n):
    s = dict(state)
    for k in range(n):
        t = k * dt
        flat = trajectory.update(t)
        control = controller.update(t, s, flat)
        s = vehicle.step(s, control, dt)
run(200)
start = time.perf_counter(); run(steps); elapsed = time.perf_counter() - start
print(steps / elapsed)
"""


def load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def core_figures(preset: str, mode: str, steps: int, overrides: dict | None = None) -> dict:
    """Steps/s of the ROS-free loop and µs per step per component (the loop of ea_bringup.closed_loop, timed)."""
    from ea_bringup.closed_loop import build_components, run_closed_loop
    from ea_flight.flight_config import flight_config, with_duration

    config = with_duration(flight_config(preset, {"controller.mode": mode, **(overrides or {})}), steps * 0.001)
    run_closed_loop(config, 0.05)  # compiled kernels loaded
    runs = []
    for _ in range(3):
        start = time.perf_counter()
        record = run_closed_loop(config)
        runs.append(len(record) * config.controller.period_steps / (time.perf_counter() - start))
    parts = build_components(config, steps)
    sim, estimator, setpoints, controller = parts.simulator, parts.estimator, parts.setpoints, parts.controller
    costs: dict[str, list[float]] = {"plant_and_sensors_us": [], "ekf_us": [], "reference_us": [], "controller_us": []}
    clock = time.perf_counter
    import numpy as np

    u_cmd = np.array(config.initial.command)
    for k in range(steps):
        t0 = clock()
        frame = sim.sense(k)
        t1 = clock()
        estimator.fuse(frame.imu if frame.has_imu else None, frame.position if frame.has_position else None,
                       frame.velocity if frame.has_velocity else None)
        odometry = estimator.odometry()
        t2 = clock()
        setpoint = setpoints.at(k)
        t3 = clock()
        u_cmd[:] = controller.step(odometry, setpoint)
        t4 = clock()
        sim.advance(u_cmd)
        t5 = clock()
        estimator.predict(u_cmd)
        t6 = clock()
        costs["plant_and_sensors_us"].append((t1 - t0 + t5 - t4) * 1e6)
        costs["ekf_us"].append((t2 - t1 + t6 - t5) * 1e6)
        costs["reference_us"].append((t3 - t2) * 1e6)
        costs["controller_us"].append((t4 - t3) * 1e6)
    return {"steps_per_s": round(statistics.median(runs), 1), "runs_steps_per_s": [round(r, 1) for r in runs],
            **{name: round(statistics.median(values), 2) for name, values in costs.items()}}


#: The estimator kinds and control laws of the paradigms study (issue 19), as parameter overrides.
PARADIGMS: dict[str, dict[str, str | bool]] = {
    "ekf": {}, "ukf": {"estimator.kind": "ukf"}, "iekf": {"estimator.kind": "iekf"},
    "ekf_disturbance": {"estimator.disturbance_states": True}, "geometric": {"controller.law": "geometric"},
    "parametric": {"controller.awareness": "parametric"},
}


def paradigm_figures(preset: str, mode: str, steps: int, rotorpy: float | None, graph_repeats: int,
                     graph_duration_s: float, domain_id: int) -> dict:
    """Per filter and law: core steps/s and µs per step of estimator and controller (same run), each kind's ratio
    to RotorPy when measured; and the lockstep graph's wall per simulated second with ukf against ekf, flown
    alternately."""
    out: dict = {}
    for name, overrides in PARADIGMS.items():
        figures = core_figures(preset, mode, steps, overrides)
        out[name] = {"steps_per_s": figures["steps_per_s"], "estimator_us": figures["ekf_us"],
                     "controller_us": figures["controller_us"]}
        if rotorpy:
            out[name]["over_rotorpy"] = round(figures["steps_per_s"] / rotorpy, 1)
    if graph_repeats > 0:
        from ea_bringup.flight import fly
        from ea_flight.flight_config import flight_config

        walls: dict[str, list[float]] = {"ekf": [], "ukf": []}
        for repeat in range(graph_repeats):
            for kind in ("ekf", "ukf"):
                config = flight_config(preset, {"controller.mode": mode, **PARADIGMS[kind]})
                run_dir = Path(tempfile.mkdtemp(prefix=f"ea_bench_{kind}_"))
                try:
                    start = time.perf_counter()
                    fly(config, graph_duration_s, "graph", run_dir / "run", domain_id=domain_id + repeat)
                    walls[kind].append((time.perf_counter() - start) / graph_duration_s)
                finally:
                    shutil.rmtree(run_dir, ignore_errors=True)
        ekf, ukf = statistics.median(walls["ekf"]), statistics.median(walls["ukf"])
        out["graph_wall_per_simulated_s"] = {"ekf": [round(v, 2) for v in walls["ekf"]],
                                             "ukf": [round(v, 2) for v in walls["ukf"]],
                                             "ukf_over_ekf": round(ukf / ekf, 3), "simulated_s_each": graph_duration_s}
    return out


def recording_figures(preset: str, mode: str, steps: int, repeats: int = 3) -> dict:
    """What recording costs a core flight of ``steps`` steps, flown alternately in this run: without a recording
    (``fly()`` without an output directory), with the compact record (``record_format=zip``, what sweeps keep)
    and with the bag (the default: ``ea_bringup.flight.record_to_bag``). Steps per second (medians of
    ``repeats``), the bag's slowdown, the bytes of each recording and what the record saves against the bag
    (bytes and seconds per flight), and the seconds to score each (in this process)."""
    from ea_analysis.scoring import score_recording
    from ea_bringup.flight import fly
    from ea_flight.flight_config import flight_config

    config = flight_config(preset, {"controller.mode": mode})
    duration = steps * config.settings.dt
    root = Path(tempfile.mkdtemp(prefix="ea_bench_recording_"))
    walls: dict[str, list[float]] = {"none": [], "zip": [], "bag": []}
    sizes: dict[str, int] = {}
    scoring: dict[str, list[float]] = {"zip": [], "bag": []}
    try:
        fly(config, 0.05, "core", root / "warm")  # kernels and rosbags' type store loaded
        for repeat in range(repeats):
            for kind in ("none", "zip", "bag"):
                out = None if kind == "none" else root / f"{kind}{repeat}"
                start = time.perf_counter()
                result = fly(config, duration, "core", out, record_format="zip" if kind == "zip" else "bag")
                walls[kind].append(time.perf_counter() - start)
                if result.recording is not None:
                    files = [result.recording] if result.recording.is_file() else list(result.recording.iterdir())
                    sizes[kind] = sum(f.stat().st_size for f in files)
                    start = time.perf_counter()
                    score_recording(result.recording)
                    scoring[kind].append(time.perf_counter() - start)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    median = {kind: statistics.median(values) for kind, values in walls.items()}
    return {"simulated_s_each": duration, "flights_each": repeats,
            "steps_per_s_without_recording": round(steps / median["none"], 1),
            "steps_per_s_with_record_zip": round(steps / median["zip"], 1),
            "steps_per_s_with_bag": round(steps / median["bag"], 1),
            "bag_slowdown": round(median["bag"] / median["none"], 3),
            "record_zip_slowdown": round(median["zip"] / median["none"], 3),
            "bag_bytes": sizes["bag"], "record_zip_bytes": sizes["zip"],
            "record_zip_saves_bytes": sizes["bag"] - sizes["zip"],
            "record_zip_saves_s": round(median["bag"] - median["zip"], 3),
            "score_bag_s": round(statistics.median(scoring["bag"]), 3),
            "score_record_zip_s": round(statistics.median(scoring["zip"]), 3),
            "wall_s_each": {kind: [round(v, 3) for v in values] for kind, values in walls.items()}}


def codec_figures(n: int = 20000) -> dict:
    """µs per message of ea_bag's hand-written CDR codec against rclpy's serializer, in this run, for each topic
    layout of the graph and for the controller's diagnostics: ``FixedLayout.encode`` (one message, what a node
    publishes), ``encode_many`` (a core flight's bag, per message), ``decode``, and
    ``rclpy.serialization.serialize_message`` / ``deserialize_message`` of the same message (built once,
    outside the timing)."""
    import numpy as np
    from diagnostic_msgs.msg import DiagnosticArray
    from ea_bag.codec import encode_diagnostics
    from ea_controller.diagnostics import DIAGNOSTICS_SIZE, encode_controller_diagnostics
    from ea_ros.protocol import layouts
    from rclpy.serialization import deserialize_message, serialize_message

    rng = np.random.default_rng(0)
    stamps = np.arange(n, dtype=np.int64) * 1_000_000
    out: dict = {"messages": n}
    for topic, layout in layouts().items():
        out[topic] = _layout_codec_figures(layout, rng.normal(size=(n, layout.size)), stamps)
    diagnostics = rng.normal(size=(n, DIAGNOSTICS_SIZE))
    payload = encode_controller_diagnostics(0, diagnostics[0])
    message = deserialize_message(payload, DiagnosticArray)
    pairs = [(kv.key, kv.value) for kv in message.status[0].values]
    ours = per_message_us(lambda i: encode_diagnostics(int(stamps[i]), "controller", "ea", "ea_controller", 0, pairs),
                          n)
    rclpy = per_message_us(lambda _i: serialize_message(message), n)
    out["controller/diagnostics"] = {"type": "diagnostic_msgs/msg/DiagnosticArray", "bytes": len(payload),
                                     "encode_us": ours, "rclpy_serialize_us": rclpy,
                                     "rclpy_over_encode": round(rclpy / ours, 2) if ours else None,
                                     "encode_controller_diagnostics_us": per_message_us(
                                         lambda i: encode_controller_diagnostics(int(stamps[i]), diagnostics[i]), n)}
    return out


def per_message_us(function: Callable[[int], object], count: int) -> float:
    """Mean µs of ``function(i)`` over i = 0 .. count - 1."""
    start = time.perf_counter()
    for i in range(count):
        function(i)
    return round((time.perf_counter() - start) / count * 1e6, 3)


def _layout_codec_figures(layout: FixedLayout, values: np.ndarray, stamps: np.ndarray) -> dict:
    """One layout's codec figures (see :func:`codec_figures`)."""
    import importlib

    from rclpy.serialization import deserialize_message, serialize_message

    n = len(stamps)
    package, _, name = layout.type_name.split("/")
    cls = getattr(importlib.import_module(f"{package}.msg"), name)
    payloads = [layout.encode(int(stamps[i]), values[i]) for i in range(n)]
    message = deserialize_message(payloads[0], cls)
    start = time.perf_counter()
    layout.encode_many(stamps, values)
    bulk = (time.perf_counter() - start) / n * 1e6
    ours = per_message_us(lambda i: layout.encode(int(stamps[i]), values[i]), n)
    rclpy = per_message_us(lambda _i: serialize_message(message), n)
    return {"type": layout.type_name, "bytes": layout.nbytes, "encode_us": ours, "encode_many_us": round(bulk, 3),
            "rclpy_serialize_us": rclpy, "rclpy_over_encode": round(rclpy / ours, 2) if ours else None,
            "decode_us": per_message_us(lambda i: layout.decode(payloads[i]), n),
            "rclpy_deserialize_us": per_message_us(lambda i: deserialize_message(payloads[i], cls), n)}


def derivation_figures(preset: str, mode: str, steps: int, repeats: int = 3) -> dict:
    """The end-of-flight derivation of a bag's derived topics (ea_bringup.derived_topics.BagDerivation.write), in µs
    per source message (/odom, /sim/ground_truth, /reference, /controller/diagnostics): the bulk path (numpy per
    source, ``BagWriter.write_batch``) and the per-message one (``DerivedTopics.derive`` and ``BagWriter.write`` per
    message: ``_write_sequential``), ``repeats`` times each, alternately, on the source messages of a core flight of
    ``steps`` steps read back from its bag in file order and collected one by one (``collect``, whose cost per
    message is given too).  Wall (perf_counter) and CPU (process_time) seconds; the machine's load before each."""
    from ea_bag.write import BagWriter
    from ea_bringup import derived_topics
    from ea_bringup.flight import fly
    from ea_flight.flight_config import flight_config
    from mcap.reader import make_reader

    config = flight_config(preset, {"controller.mode": mode})
    root = Path(tempfile.mkdtemp(prefix="ea_bench_derivation_"))
    try:
        result = fly(config, steps * config.settings.dt, "core", root / "flight")
        assert result.recording is not None
        derived = {"/" + name for name in derived_topics.RECORDED}
        with open(next(result.recording.glob("*.mcap")), "rb") as stream:
            messages = [(channel.topic, message.log_time, message.publish_time, bytes(message.data))
                        for _schema, channel, message in make_reader(stream).iter_messages(log_time_order=False)
                        if channel.topic not in derived]
        runs: dict[str, dict[str, list[float]]] = {kind: {"wall": [], "cpu": []} for kind in ("bulk", "per_message")}
        loads: list[list[float]] = []
        collect_us: list[float] = []
        sources = derived_count = 0
        for repeat in range(repeats):
            for kind in ("per_message", "bulk"):
                derivation = derived_topics.BagDerivation()
                start = time.perf_counter()
                for message in messages:
                    derivation.collect(*message)
                collect_us.append((time.perf_counter() - start) / len(messages) * 1e6)
                sources = len(derivation.collected())
                writer = BagWriter(root / kind / str(repeat) / "bag")
                derivation.declare(writer)
                loads.append(load())
                wall, cpu = time.perf_counter(), time.process_time()
                if kind == "bulk":
                    derived_count = derivation.write(writer)
                else:
                    derived_topics._write_sequential(derivation.derived, derivation.collected(), writer)
                runs[kind]["cpu"].append((time.process_time() - cpu) / sources * 1e6)
                runs[kind]["wall"].append((time.perf_counter() - wall) / sources * 1e6)
                writer.close()
        same = all((root / "bulk" / str(r) / "bag" / "bag_0.mcap").read_bytes()
                   == (root / "per_message" / str(r) / "bag" / "bag_0.mcap").read_bytes() for r in range(repeats))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    median = {kind: {clock: statistics.median(values) for clock, values in figures.items()}
              for kind, figures in runs.items()}
    return {"simulated_s": steps * config.settings.dt, "source_messages": sources, "derived_messages": derived_count,
            "bulk_us_per_source_message": round(median["bulk"]["wall"], 2),
            "per_message_us_per_source_message": round(median["per_message"]["wall"], 2),
            "speedup": round(median["per_message"]["wall"] / median["bulk"]["wall"], 1),
            "bulk_cpu_us_per_source_message": round(median["bulk"]["cpu"], 2),
            "per_message_cpu_us_per_source_message": round(median["per_message"]["cpu"], 2),
            "speedup_cpu": round(median["per_message"]["cpu"] / median["bulk"]["cpu"], 1),
            "bulk_s_per_flight": round(median["bulk"]["wall"] * sources / 1e6, 3),
            "collect_us_per_message": round(statistics.median(collect_us), 3),
            "same_file": same, "repeats": repeats, "load_before_each": loads,
            "runs_us_per_source_message": {kind: {clock: [round(v, 2) for v in values] for clock, values in
                                                  figures.items()} for kind, figures in runs.items()}}


def rotorpy_figure(python: str, steps: int) -> float | None:
    """RotorPy's steps/s in ``python`` (None if it cannot run there)."""
    try:
        out = subprocess.run([python, "-c", ROTORPY_SNIPPET, str(steps)], capture_output=True, text=True,
                             timeout=600, env={k: v for k, v in os.environ.items() if not k.startswith("PYTHON")})
    except (OSError, subprocess.TimeoutExpired) as err:
        print(f"bench.py: RotorPy did not run: {err}", file=sys.stderr)
        return None
    if out.returncode != 0:
        print(f"bench.py: RotorPy failed:\n{out.stderr[-1500:]}", file=sys.stderr)
        return None
    return float(out.stdout.strip().splitlines()[-1])


def graph_figures(preset: str, mode: str, duration_s: float, repeats: int, domain_id: int) -> dict:
    """Wall time per step of lockstep graph flights and of their floor, alternately, plus bag size."""
    from ea_bag import read_bag_once
    from ea_bringup.flight import fly
    from ea_flight.flight_config import flight_config

    config = flight_config(preset, {"controller.mode": mode})
    per_step: dict[str, list[float]] = {"graph": [], "floor": []}
    sizes = []
    for repeat in range(repeats):
        for kind in ("floor", "graph"):
            out = Path(tempfile.mkdtemp(prefix=f"ea_bench_{kind}_"))
            try:
                result = fly(config, duration_s, "graph", out / "run", domain_id=domain_id + repeat,
                             floor=kind == "floor")
                # the recorder's wall-clock receive times (MCAP publish_time) of the first and last clock tick
                assert result.recording is not None
                clock = read_bag_once(result.recording, ("/clock",)).messages["/clock"]
                per_step[kind].append((clock[-1][1] - clock[0][1]) / (len(clock) - 1) / 1e3)
                if kind == "graph":
                    sizes.append(sum(f.stat().st_size for f in result.recording.iterdir()) / duration_s * 60 / 1e6)
            finally:
                shutil.rmtree(out, ignore_errors=True)
    graph, floor = statistics.median(per_step["graph"]), statistics.median(per_step["floor"])
    return {"flights_each": repeats, "simulated_s_each": duration_s,
            "graph_us_per_step": [round(v, 1) for v in per_step["graph"]],
            "floor_us_per_step": [round(v, 1) for v in per_step["floor"]],
            "graph_steps_per_s": round(1e6 / graph, 1), "floor_steps_per_s": round(1e6 / floor, 1),
            "graph_over_floor": round(graph / floor, 3),
            "real_time_factor_lockstep": round(1e6 / graph / 1000.0, 3),
            "bag_mb_per_simulated_minute": round(statistics.median(sizes), 1)}


def scoring_figures(preset: str, domain_id: int) -> dict:
    """Seconds to score a 20 s core record and a 20 s graph bag (flown here once each): in this process, and
    ``./scripts/score.py`` as a whole process (median of 3)."""
    from ea_analysis.scoring import score_recording
    from ea_bringup.flight import fly
    from ea_flight.flight_config import flight_config

    config = flight_config(preset)
    out = Path(tempfile.mkdtemp(prefix="ea_bench_score_"))
    try:
        figures = {}
        for backend in ("core", "graph"):  # core: the compact record (the core bag's scoring: recording figures)
            result = fly(config, 20.0, backend, out / backend, domain_id=domain_id,
                         record_format="zip" if backend == "core" else "bag")
            assert result.recording is not None
            start = time.perf_counter()
            score_recording(result.recording)
            figures[f"score_{backend}_20s_s"] = round(time.perf_counter() - start, 3)
            # What a user runs: ./scripts/score.py as a whole process (interpreter start, imports, read, score).
            command = [str(Path(__file__).resolve().parent / "score.py"), str(result.recording)]
            walls = []
            for _ in range(3):
                start = time.perf_counter()
                subprocess.run(command, check=True, capture_output=True, timeout=120)
                walls.append(time.perf_counter() - start)
            figures[f"score_py_{backend}_20s_process_s"] = round(statistics.median(walls), 3)
        return figures
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main_command_figures(domain_id: int) -> dict:
    """Wall seconds of the README's main command (set-up done), run as a user runs it, with its start-up
    (launching the nodes to step 0, :func:`startup_breakdown`) from the start-up tracer."""
    from ea_bringup.warmup import ensure_warm

    ensure_warm()
    out = Path(tempfile.mkdtemp(prefix="ea_bench_main_"))
    command = [str(Path(__file__).resolve().parent / "run.py"), "--mode", "ea", "--period", "20", "--cycles", "1",
               "--quiet", "--out", str(out / "run"), "--domain-id", str(domain_id)]
    try:
        load_before = load()
        done, wall, startup = traced_run(command, out)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    figures = {"command": "./scripts/run.py --mode ea --period 20 --cycles 1", "exit_code": done.returncode,
               "wall_s": round(wall, 2), "wall_over_simulated": round(wall / 20.0, 3), "load_before": load_before}
    if done.returncode != 0:
        figures["stderr_tail"] = done.stderr[-600:]
    if "error" not in startup:
        figures["launch_to_step0_s"] = startup["launch_to_step0_s"]
        figures["run_py_start_to_launch_s"] = startup.get("run_py_start_to_launch_s")
        figures["startup"] = startup
    return figures


#: The start-up tracer (bench only): a ``sitecustomize`` first on the PYTHONPATH of a run.py subprocess, so that every
#: Python process of that run (run.py and each node it starts) appends timestamped events to
#: ``$EA_STARTUP_TRACE_DIR/<pid>.jsonl``: ``time.monotonic()`` (one clock for all processes of the machine) and the
#: process's CPU time. It wraps public entry points only (subprocess.Popen, rclpy.init, rclpy Node construction and
#: create_publisher/create_subscription, Publisher.publish of /clock, numba's Dispatcher.compile — a cached kernel is
#: loaded there) and, where they exist, the graph's gates in ea_ros.node_support; it changes nothing a node does.
STARTUP_TRACER = r"""
import functools, importlib.abc, json, os, sys, time

_DIR = os.environ.get("EA_STARTUP_TRACE_DIR")


def _event(kind, **fields):
    record = {"t": time.monotonic(), "c": time.process_time(), "e": kind, **fields}
    try:
        with open(os.path.join(_DIR, f"{os.getpid()}.jsonl"), "a") as out:
            out.write(json.dumps(record) + "\n")
    except OSError:
        pass


def _module_of(argv):
    argv = [str(a) for a in argv]
    return argv[argv.index("-m") + 1] if "-m" in argv[:-1] else (os.path.basename(argv[1]) if len(argv) > 1 else "")


_state = {"depth": 0, "clock": 0}


def _wrap(owner, name, before=None, after=None):
    original = getattr(owner, name, None)
    if original is None or getattr(original, "_ea_traced", False):
        return

    @functools.wraps(original)
    def traced(*args, **kwargs):
        if before:
            before(args, kwargs)
        result = original(*args, **kwargs)
        if after:
            after(args, kwargs, result)
        return result

    traced._ea_traced = True
    setattr(owner, name, traced)


def _patch(name, module):
    if name == "subprocess":
        def spawned(args, kwargs, _result):
            command = args[1] if len(args) > 1 else kwargs.get("args")
            if isinstance(command, (list, tuple)):
                _event("spawn", pid=args[0].pid, module=_module_of(command), t_before=_state.pop("spawn_t", None))

        _wrap(module.Popen, "__init__", lambda a, k: _state.__setitem__("spawn_t", time.monotonic()), spawned)
    elif name == "rclpy":
        _wrap(module, "init", lambda a, k: _event("rclpy_init"))
    elif name == "rclpy.node":
        node = module.Node
        _wrap(node, "__init__", lambda a, k: _event("node", name=str(a[1]) if len(a) > 1 else ""))
        for method in ("create_publisher", "create_subscription"):
            _wrap(node, method, after=lambda a, k, r: _event("entity"))
    elif name == "rclpy.publisher":
        def published(args, _kwargs):
            if _state["clock"] < 2 and str(getattr(args[0], "topic_name", "")).endswith("/clock"):
                _event("clock", n=_state["clock"])
                _state["clock"] += 1

        _wrap(module.Publisher, "publish", published)
    elif name == "numba.core.dispatcher":
        dispatcher = module.Dispatcher
        original = dispatcher.compile

        @functools.wraps(original)
        def compile(self, sig):
            outer = _state["depth"] == 0
            _state["depth"] += 1
            start, cpu = time.monotonic(), time.process_time()
            try:
                return original(self, sig)
            finally:
                _state["depth"] -= 1
                if outer:
                    _event("kernel", name=getattr(self, "__name__", "?"), s=time.monotonic() - start,
                           cpu=time.process_time() - cpu)

        dispatcher.compile = compile
    elif name == "ea_ros.node_support":
        flight_node = getattr(module, "FlightNode", None)
        if flight_node is not None:
            _wrap(flight_node, "wait_for_subscribers", lambda a, k: _event("gate"), lambda a, k, r: _event("gate_done"))
        _wrap(module, "wait_for_parameter_event_subscribers", lambda a, k: _event("pe_gate"),
              lambda a, k, r: _event("pe_gate_done"))


class _Finder(importlib.abc.MetaPathFinder):
    NAMES = {"subprocess", "rclpy", "rclpy.node", "rclpy.publisher", "numba.core.dispatcher", "ea_ros.node_support"}

    def find_spec(self, fullname, path, target=None):
        if fullname not in self.NAMES:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(fullname, path, target)
            if spec is not None and spec.loader is not None and hasattr(spec.loader, "exec_module"):
                execute = spec.loader.exec_module

                def exec_module(module, execute=execute, fullname=fullname):
                    execute(module)
                    _patch(fullname, module)

                spec.loader.exec_module = exec_module
                return spec
            if spec is not None:
                return spec
        return None


if _DIR:
    _event("start", module=_module_of(sys.orig_argv if hasattr(sys, "orig_argv") else sys.argv))
    if "subprocess" in sys.modules:
        _patch("subprocess", sys.modules["subprocess"])
    sys.meta_path.insert(0, _Finder())
    import atexit

    atexit.register(lambda: _event("exit"))
"""

#: The node modules a flight starts (ea_bringup.graph.NODE_MODULES), by the short name the figures use.
STARTUP_NODES = {"ea_sim.sim_node": "sim", "ea_estimator.estimator_node": "estimator",
                 "ea_reference.reference_node": "reference", "ea_controller.controller_node": "controller",
                 "ea_bringup.recorder_node": "recorder"}


def _read_trace(trace_dir: Path) -> dict[int, list[dict]]:
    events: dict[int, list[dict]] = {}
    for path in trace_dir.glob("*.jsonl"):
        rows = []
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
        events[int(path.stem)] = rows
    return events


def startup_breakdown(trace_dir: Path) -> dict:
    """The start-up of one traced run.py (see :data:`STARTUP_TRACER`): seconds from launching the nodes to step 0
    (the sim's first /clock) and to step 1 (the first closed loop: its first command was in), per node (python
    start, imports, node build — of which loading the compiled kernels and waiting for /parameter_events — until
    its last publisher or subscription exists, i.e. ready to be matched; CPU seconds until then), and the critical
    path: the node ready last, then discovery (until the sim's subscriber gate passed) and the rest of the gate."""
    events = _read_trace(trace_dir)
    spawns = {e["pid"]: e for rows in events.values() for e in rows if e["e"] == "spawn"}
    parent = next((rows for rows in events.values()  # run.py: the process that started the nodes
                   if any(e["e"] == "spawn" and e["module"] in STARTUP_NODES for e in rows)), [])
    nodes = {STARTUP_NODES[s["module"]]: pid for pid, s in spawns.items() if s["module"] in STARTUP_NODES}
    if "sim" not in nodes:
        return {"error": "no traced sim process"}
    launch = min(spawns[pid]["t_before"] or spawns[pid]["t"] for pid in nodes.values())

    def first(rows: list[dict], kind: str) -> dict | None:
        return next((e for e in rows if e["e"] == kind), None)

    sim_rows = events.get(nodes["sim"], [])
    clocks = [e for e in sim_rows if e["e"] == "clock"]
    if not clocks:
        return {"error": "the sim published no /clock"}
    step0 = clocks[0]["t"]
    figures: dict = {"launch_to_step0_s": round(step0 - launch, 3),
                     "launch_to_step1_s": round(clocks[1]["t"] - launch, 3) if len(clocks) > 1 else None}
    start = first(parent, "start")
    if start is not None:
        figures["run_py_start_to_launch_s"] = round(launch - start["t"], 3)
        figures["run_py_cpu_to_launch_s"] = round(
            max((e["c"] for e in parent if e["t"] <= launch), default=0.0) - start["c"], 3)
    per_node: dict[str, dict] = {}
    for name, pid in sorted(nodes.items()):
        rows = events.get(pid, [])
        begin, init = first(rows, "start"), first(rows, "rclpy_init")
        entities = [e for e in rows if e["e"] == "entity" and e["t"] <= step0]
        if begin is None or init is None or not entities:
            per_node[name] = {"error": "incomplete trace"}
            continue
        ready = entities[-1]
        kernels_before = [e for e in rows if e["e"] == "kernel" and e["t"] <= step0]
        kernels_after = [e for e in rows if e["e"] == "kernel" and step0 < e["t"] <= (clocks[-1]["t"])]
        pe_gate, pe_done = first(rows, "pe_gate"), first(rows, "pe_gate_done")
        spawn = spawns[pid]
        per_node[name] = {
            "launched_at_s": round((spawn["t_before"] or spawn["t"]) - launch, 3),
            "python_start_s": round(begin["t"] - (spawn["t_before"] or spawn["t"]), 3),
            "imports_s": round(init["t"] - begin["t"], 3), "imports_cpu_s": round(init["c"] - begin["c"], 3),
            "build_s": round(ready["t"] - init["t"], 3), "build_cpu_s": round(ready["c"] - init["c"], 3),
            "kernel_loading_s": round(sum(e["s"] for e in kernels_before), 3),
            "kernel_loading_cpu_s": round(sum(e["cpu"] for e in kernels_before), 3),
            "kernels_loaded": len(kernels_before),
            "kernel_loading_after_step0_s": round(sum(e["s"] for e in kernels_after), 3),
            "parameter_events_wait_s": round(pe_done["t"] - pe_gate["t"], 3) if pe_gate and pe_done else None,
            "ready_at_s": round(ready["t"] - launch, 3), "cpu_at_ready_s": round(ready["c"], 3),
        }
    complete = {n: f for n, f in per_node.items() if "error" not in f}
    figures["nodes"] = per_node
    if complete:
        last = max(complete, key=lambda n: complete[n]["ready_at_s"])
        node = complete[last]
        gate = first(sim_rows, "gate")
        gate_done = first(sim_rows, "gate_done")
        passed = gate_done["t"] if gate_done is not None and gate_done["t"] <= step0 else step0
        figures["critical_path"] = {
            "last_ready_node": last,
            "launched_at_s": node["launched_at_s"], "python_start_s": node["python_start_s"],
            "imports_s": node["imports_s"],
            "kernel_loading_s": node["kernel_loading_s"],
            "parameter_events_wait_s": node["parameter_events_wait_s"] or 0.0,
            "build_other_s": round(
                node["build_s"] - node["kernel_loading_s"] - (node["parameter_events_wait_s"] or 0.0), 3),
            "discovery_s": round(passed - launch - node["ready_at_s"], 3),
            "after_gate_s": round(step0 - passed, 3),
        }
        sim_ready = complete.get("sim", {}).get("ready_at_s")
        figures["sim_subscriber_gate_s"] = (round(passed - (gate["t"] if gate else launch + sim_ready), 3)
                                            if sim_ready is not None else None)
        figures["cpu_s_all_nodes_at_ready"] = round(sum(f["cpu_at_ready_s"] for f in complete.values()), 3)
    return figures


def traced_run(command: list[str], trace_root: Path) -> tuple[subprocess.CompletedProcess[str], float, dict]:
    """Run ``command`` (a run.py invocation) with the start-up tracer; (result, wall seconds, breakdown)."""
    trace_dir = trace_root / f"trace_{len(list(trace_root.glob('trace_*')))}"
    trace_dir.mkdir(parents=True)
    site = trace_root / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(STARTUP_TRACER)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(site), env.get("PYTHONPATH")]))
    env["EA_STARTUP_TRACE_DIR"] = str(trace_dir)
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    return done, wall, startup_breakdown(trace_dir)


def _median_figures(runs: list[dict]) -> dict:
    """Per-key medians of the numeric leaves of ``runs`` (same structure)."""
    out: dict = {}
    for key in runs[0]:
        values = [r.get(key) for r in runs]
        if all(isinstance(v, dict) for v in values):
            out[key] = _median_figures(values)  # type: ignore[arg-type]
        elif all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            out[key] = round(statistics.median(v for v in values if v is not None), 3)
        else:
            out[key] = values[0]
    return out


def startup_figures(repeats: int, domain_id: int, duration_s: float = 0.2) -> dict:
    """Start-up of the graph, run as a user runs it (``run.py --duration D --no-score``), ``repeats`` times: from
    launching the nodes to step 0 and its breakdown (:func:`startup_breakdown`), medians and every run's total."""
    from ea_bringup.warmup import ensure_warm

    ensure_warm()  # a cold kernel cache is a one-off minute, not start-up
    root = Path(tempfile.mkdtemp(prefix="ea_bench_startup_"))
    runs, totals, loads, failures = [], [], [], []
    try:
        for repeat in range(repeats):
            loads.append(load())
            command = [RUN_PY, "--duration", f"{duration_s:g}", "--no-score", "--quiet", "--out",
                       str(root / f"run{repeat}"), "--domain-id", str(domain_id)]
            done, wall, figures = traced_run(command, root)
            if done.returncode != 0 or "error" in figures:
                failures.append({"exit_code": done.returncode, "trace": figures.get("error", "complete"),
                                 "stderr_tail": done.stderr[-300:]})
                continue
            figures["run_py_wall_s"] = round(wall, 3)
            runs.append(figures)
            totals.append(figures["launch_to_step0_s"])
    finally:
        shutil.rmtree(root, ignore_errors=True)
    result: dict = {"command": f"./scripts/run.py --duration {duration_s:g} --no-score --quiet", "flights": repeats,
                    "launch_to_step0_s_each": totals, "load_before_each": loads}
    if failures:
        result["failures"] = failures
    if runs:
        result["median"] = _median_figures(runs)
    return result


#: Real-time settings bench.py flies: the paper's rates (the default: physics, IMU, attitude, estimation and control
#: at 1 kHz) and the lighter documented setting (control and estimation at 100 Hz, IMU and attitude at 200 Hz).
REAL_TIME_SETTINGS: dict[str, str] = {
    "default": "",
    "light": "--control-period-steps 10 -p sensors.imu.rate_hz:=200 -p sensors.attitude.rate_hz:=200",
}
RUN_PY = str(Path(__file__).resolve().parent / "run.py")


def _score_of(done: subprocess.CompletedProcess[str]) -> dict:
    try:
        score: dict = json.loads(done.stdout)
        return score
    except json.JSONDecodeError:
        return {}


def real_time_figures(setting: str, duration_s: float, domain_id: int, switch_at_s: float | None = None) -> dict:
    """One real-time flight of the README command at ``setting`` (REAL_TIME_SETTINGS), measured from its score and
    latency trace, beside the lockstep flight of the same configuration and seed (core backend: bit-identical to
    the lockstep graph). ``switch_at_s``: fly baseline and switch to EA with ./scripts/set_mode.py at that
    simulated time (the README's live switch)."""
    extra = REAL_TIME_SETTINGS[setting].split()
    mode = ["--mode", "baseline"] if switch_at_s is not None else []
    out = Path(tempfile.mkdtemp(prefix="ea_bench_rt_"))
    run_dir = out / "run"
    command = [RUN_PY, "--real-time", *extra, *mode, "--duration", f"{duration_s:g}", "--quiet", "--json",
               "--out", str(run_dir), "--domain-id", str(domain_id)]
    switched = None
    try:
        load_before = load()
        start = time.perf_counter()
        flight = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if switch_at_s is not None:
            from ea_bringup.graph import read_progress

            while flight.poll() is None:
                progress = read_progress(run_dir / "progress")
                if progress is not None and progress.sim_s >= switch_at_s:
                    switched = subprocess.run([str(Path(RUN_PY).parent / "set_mode.py"), "ea", "--domain-id",
                                               str(domain_id)], capture_output=True, text=True)
                    break
                time.sleep(0.05)
        stdout, stderr = flight.communicate()
        wall = time.perf_counter() - start
        done = subprocess.CompletedProcess(command, flight.returncode, stdout, stderr)
        score = _score_of(done)
        lockstep = {} if switch_at_s is not None else _score_of(subprocess.run(
            [RUN_PY, "--backend", "core", *extra, *mode, "--duration", f"{duration_s:g}", "--quiet", "--json",
             "--out", str(out / "core")], capture_output=True, text=True))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    late, control_steps = score.get("late_steps"), score.get("control_steps")
    period_steps = 10 if "--control-period-steps 10" in REAL_TIME_SETTINGS[setting] else 1
    trk, trk_lockstep = score.get("trk_pos_rmse_m"), lockstep.get("trk_pos_rmse_m")
    figures = {
        "command": " ".join(["./scripts/run.py", *command[1:command.index("--quiet")]]),
        "exit_code": done.returncode, "wall_s": round(wall, 2), "load_before": load_before,
        "control_period_s": period_steps * 0.001, "control_steps": control_steps, "late_steps": late,
        "late_fraction": round(late / control_steps, 6) if late is not None and control_steps else None,
        "skipped_control_steps": score.get("skipped_control_steps"), "p99_lag_s": score.get("p99_lag_s"),
        "max_lag_s": score.get("max_lag_s"), "stopped": score.get("stopped"),
        "trk_pos_rmse_m": trk, "trk_pos_rmse_lockstep_m": trk_lockstep,
        "trk_over_lockstep": round(trk / trk_lockstep, 3) if trk and trk_lockstep else None,
        "stderr_tail": done.stderr[-400:] if done.returncode else "",
    }
    if switch_at_s is not None:
        figures["switch_requested_at_s"] = switch_at_s
        figures["set_mode"] = (switched.stdout.strip()[-200:] if switched is not None else "not reached")
        figures["segments"] = [{k: seg.get(k) for k in ("mode", "from_s", "to_s", "trk_pos_rmse_m")}
                               for seg in score.get("segments", [])]
    return figures


def speed_table(result: dict, command: str) -> str:
    """The README's speed table from one bench run: each figure beside the issue's goal, ratios of the same run."""
    from ea_bag.provenance import stamp

    def load_text(values: list[float] | None) -> str:
        return "n/a" if not values else " / ".join(f"{v:.2f}" for v in values)

    rows: list[tuple[str, str, str]] = []
    core = result.get("core", {})
    if "core_over_rotorpy" in result:
        rows.append(("ROS-free closed loop (dt = 1 ms, EKF in the loop) / RotorPy 3.0.0 Multirotor + SE3Control",
                     "≥ 20×", f"**{result['core_over_rotorpy']}×** ({core['steps_per_s']:,.0f} vs "
                     f"{result['rotorpy_steps_per_s']:,.0f} steps/s; per step: plant + sensors "
                     f"{core['plant_and_sensors_us']} µs, EKF {core['ekf_us']} µs, "
                     f"reference {core['reference_us']} µs, controller {core['controller_us']} µs)"))
    recording = result.get("recording")
    if recording:
        rows.append((f"core flight recording its bag / no recording ({recording['simulated_s_each']:g} s flights, "
                     "alternate)", "≤ 2×",
                     f"**{recording['bag_slowdown']}×** ({recording['steps_per_s_with_bag']:,.0f} vs "
                     f"{recording['steps_per_s_without_recording']:,.0f} steps/s; record.zip "
                     f"{recording['record_zip_slowdown']}×: it saves "
                     f"{recording['record_zip_saves_bytes'] / 1e6:.1f} MB "
                     f"({recording['bag_bytes'] / 1e6:.1f} vs {recording['record_zip_bytes'] / 1e6:.1f} MB) and "
                     f"{recording['record_zip_saves_s']:.2f} s per flight; scoring {recording['score_bag_s']} s vs "
                     f"{recording['score_record_zip_s']} s)"))
    paradigms = result.get("paradigms")
    if paradigms:
        kinds = [k for k in PARADIGMS if k in paradigms]
        cells = "; ".join(f"{k} {paradigms[k]['steps_per_s']:,.0f} steps/s"
                          + (f" ({paradigms[k]['over_rotorpy']}× RotorPy)" if "over_rotorpy" in paradigms[k] else "")
                          + f", estimator {paradigms[k]['estimator_us']} µs, controller "
                            f"{paradigms[k]['controller_us']} µs" for k in kinds)
        rows.append(("ROS-free closed loop per filter and law (estimator.kind, disturbance states, controller.law, "
                     "awareness; µs per step)", "ukf ≥ 10× RotorPy", cells))
        wall = paradigms.get("graph_wall_per_simulated_s")
        if wall:
            rows.append(("lockstep graph wall per simulated second, ukf / ekf (alternate flights, "
                         f"{wall['simulated_s_each']:g} s each)", "≤ 1.3×",
                         f"**{wall['ukf_over_ekf']}×** (ukf {', '.join(map(str, wall['ukf']))} s; ekf "
                         f"{', '.join(map(str, wall['ekf']))} s)"))
    derivation = result.get("derivation")
    if derivation:
        rows.append((f"a bag's derived topics at the end of a flight ({derivation['simulated_s']:g} s, "
                     f"{derivation['source_messages']:,} source messages): bulk / per-message, µs per source "
                     "message", "≥ 10×",
                     f"**{derivation['speedup']}×** ({derivation['bulk_us_per_source_message']} vs "
                     f"{derivation['per_message_us_per_source_message']} µs wall; CPU "
                     f"{derivation['bulk_cpu_us_per_source_message']} vs "
                     f"{derivation['per_message_cpu_us_per_source_message']} µs, {derivation['speedup_cpu']}×; "
                     f"same file: {derivation['same_file']}; load before "
                     + "; ".join(load_text(v) for v in derivation["load_before_each"]) + ")"))
    codec = result.get("codec")
    if codec:
        cells = "; ".join(f"{topic} {figures['encode_us']} vs {figures['rclpy_serialize_us']} µs"
                          for topic, figures in codec.items() if isinstance(figures, dict))
        rows.append(("CDR encode per message: ea_bag codec vs `rclpy.serialization.serialize_message`", "—", cells))
    graph = result.get("graph")
    if graph:
        rows.append(("lockstep graph step time / floor (bench floor mode, alternate flights)", "≤ 1.5×",
                     f"**{graph['graph_over_floor']}×** ({min(graph['graph_us_per_step']):,.0f}–"
                     f"{max(graph['graph_us_per_step']):,.0f} vs {min(graph['floor_us_per_step']):,.0f}–"
                     f"{max(graph['floor_us_per_step']):,.0f} µs per step, {graph['flights_each']} × "
                     f"{graph['simulated_s_each']:g} s each; bag {graph['bag_mb_per_simulated_minute']} MB per "
                     "simulated minute)"))
    for key, goal in (("real_time_default", "p99 ≤ 2 control periods, ≤ 1 % late, no divergence, trk ≤ 1.5× lockstep"),
                      ("real_time_light", "≤ 0.1 % late"),
                      ("real_time_switch", "completes, two segments, no divergence")):
        rt = result.get(key)
        if not rt:
            continue
        if rt.get("late_fraction") is None or rt.get("max_lag_s") is None:
            rows.append((f"`{rt['command']}`", goal, f"exit {rt['exit_code']}"))
            continue
        period_ms = 1e3 * rt["control_period_s"]
        text = (f"**{rt['late_steps']} of {rt['control_steps']} late ({100 * rt['late_fraction']:.2f} %)**, "
                f"{rt['skipped_control_steps']} skipped, command latency p99 {1e3 * rt['p99_lag_s']:.1f} ms "
                f"({rt['p99_lag_s'] * 1e3 / period_ms:.1f} periods of {period_ms:.0f} ms), largest "
                f"{1e3 * rt['max_lag_s']:.1f} ms; trk {rt['trk_pos_rmse_m']:.3f} m"
                + (f" vs lockstep {rt['trk_pos_rmse_lockstep_m']:.3f} m ({rt['trk_over_lockstep']}×); "
                   if rt.get("trk_pos_rmse_lockstep_m") else "; ") +
                f"{'stopped: ' + str(rt['stopped']) if rt['stopped'] else 'no divergence'}; exit {rt['exit_code']}, "
                f"{rt['wall_s']:.1f} s wall; load before {load_text(rt.get('load_before'))}")
        if "segments" in rt:
            text += "; segments " + ", ".join(f"{seg['mode']} {seg['from_s']:.2f}–{seg['to_s']:.2f} s "
                                              f"(trk {seg['trk_pos_rmse_m']:.3f} m)" for seg in rt["segments"])
        rows.append((f"`{rt['command']}`", goal, text))
    scoring = result.get("scoring")
    if scoring:
        rows.append(("score a 20 s recording (in process)", "—", f"{scoring['score_graph_20s_s']} s (graph bag), "
                     f"{scoring['score_core_20s_s']} s (core record)"))
        rows.append(("`./scripts/score.py` on a 20 s recording, whole process", "≤ 1 s",
                     f"**{scoring['score_py_graph_20s_process_s']} s** (graph bag), "
                     f"{scoring['score_py_core_20s_process_s']} s (core record)"))
    main_command = result.get("main_command")
    if main_command:
        step0 = main_command.get("launch_to_step0_s")
        rows.append((f"README main command `{main_command['command']}` after set-up (20 s flight, scored)", "≤ 45 s",
                     f"**{main_command['wall_s']:.1f} s** (exit {main_command['exit_code']}; "
                     f"{main_command['wall_over_simulated']} s wall per simulated s"
                     + (f"; run.py start → nodes launched {main_command['run_py_start_to_launch_s']:.2f} s, "
                        f"launched → step 0 {step0:.2f} s" if step0 is not None else "")
                     + f"; load before {load_text(main_command.get('load_before'))})"))
    startup = result.get("startup")
    if startup and startup.get("median"):
        median = startup["median"]
        path = median.get("critical_path", {})
        each = ", ".join(f"{v:.2f}" for v in startup["launch_to_step0_s_each"])
        rows.append(("start-up: launching the nodes → simulation step 0 (`run.py --duration 0.2`, median of "
                     f"{len(startup['launch_to_step0_s_each'])})", "≤ 3 s",
                     f"**{median['launch_to_step0_s']:.2f} s** ({each}; step 1 at "
                     f"{median.get('launch_to_step1_s') or float('nan'):.2f} s); last node up: "
                     f"{path.get('last_ready_node')} — python {path.get('python_start_s', 0):.2f} s, imports "
                     f"{path.get('imports_s', 0):.2f} s, kernel loading {path.get('kernel_loading_s', 0):.2f} s, "
                     f"/parameter_events wait {path.get('parameter_events_wait_s', 0):.2f} s, rest of its build "
                     f"{path.get('build_other_s', 0):.2f} s; then discovery {path.get('discovery_s', 0):.2f} s and "
                     f"{path.get('after_gate_s', 0):.2f} s from the sim's gate to step 0; CPU of the five nodes "
                     f"until ready {median.get('cpu_s_all_nodes_at_ready', 0):.2f} s; load before "
                     + "; ".join(load_text(v) for v in startup["load_before_each"])))
    lines = [stamp(command), "",
             f"Machine: {result['cpus']} CPUs ({result['machine']}), Python {result['python']}, "
             f"numpy {result['numpy']}; "
             f"load average (1/5/15 min) before {load_text(result.get('load_before'))}, after "
             f"{load_text(result.get('load_after'))}.", ""]
    lines += ["| figure | goal | this run |", "|---|---|---|", *(f"| {a} | {b} | {c} |" for a, b, c in rows)]
    return "\n".join(lines) + "\n"


#: The figures --only selects from (each still subject to its own flag: --graph-repeats 0, --no-scoring, ...).
FIGURES = ("core", "recording", "codec", "graph", "scoring", "main_command", "startup", "real_time", "extra",
           "paradigms", "derivation")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="paper_text")
    parser.add_argument("--mode", default="ea", choices=("baseline", "ea"))
    parser.add_argument("--steps", type=int, default=20000, help="steps of the core measurements")
    parser.add_argument("--rotorpy-python", default=None, metavar="PATH",
                        help="a python with rotorpy==3.0.0 installed (a separate venv): RotorPy's figure")
    parser.add_argument("--graph-repeats", type=int, default=3, help="graph and floor flights each (0 = skip)")
    parser.add_argument("--recording-repeats", type=int, default=3, metavar="N",
                        help="core flights of --steps steps each without recording, with record.zip, with the bag")
    parser.add_argument("--graph-duration", type=float, default=5.0, help="simulated seconds per graph flight")
    parser.add_argument("--no-scoring", action="store_true", help="skip the scoring figures")
    parser.add_argument("--no-main-command", action="store_true", help="skip timing the README's main command")
    parser.add_argument("--startup-repeats", type=int, default=3, metavar="N",
                        help="short flights whose start-up (launching the nodes to step 0) is traced (0 = skip)")
    parser.add_argument("--only", default=None, metavar="NAMES",
                        help=f"comma list: run only these figures ({', '.join(FIGURES)}); the other flags still apply")
    parser.add_argument("--real-time-s", type=float, default=0.0, metavar="S",
                        help="also fly S simulated seconds in real time at the default rates and at the light "
                             "setting, and the 12 s live switch (0 = skip)")
    parser.add_argument("--no-extra", action="store_true", help="skip the bag and Foxglove figures (bench_extra.py)")
    parser.add_argument("--domain-id", type=int, default=95)
    parser.add_argument("--markdown", default=None, metavar="PATH",
                        help="also write the figures as a Markdown table (stamped with command and revision)")
    args = parser.parse_args(argv)
    only = set(FIGURES) if args.only is None else {n.strip() for n in args.only.split(",") if n.strip()}
    unknown = sorted(only - set(FIGURES))
    if unknown:
        parser.error(f"--only: unknown figure(s) {', '.join(unknown)}; known: {', '.join(FIGURES)}")

    import numpy as np

    result: dict = {"load_before": load(), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "machine": platform.machine(), "preset": args.preset, "mode": args.mode}
    if "core" in only:
        core = core_figures(args.preset, args.mode, args.steps)
        result["core"] = core
        if args.rotorpy_python:
            rotorpy = rotorpy_figure(args.rotorpy_python, min(args.steps, 5000))
            if rotorpy is not None:
                result["rotorpy_steps_per_s"] = round(rotorpy, 1)
                result["core_over_rotorpy"] = round(core["steps_per_s"] / rotorpy, 1)
    if "paradigms" in only:
        rotorpy_rate = result.get("rotorpy_steps_per_s")
        if rotorpy_rate is None and args.rotorpy_python:
            rotorpy_rate = rotorpy_figure(args.rotorpy_python, min(args.steps, 5000))
            if rotorpy_rate is not None:
                result["rotorpy_steps_per_s"] = round(rotorpy_rate, 1)
        result["paradigms"] = paradigm_figures(args.preset, args.mode, args.steps, rotorpy_rate, args.graph_repeats,
                                               args.graph_duration, args.domain_id + 50)
    if "recording" in only:
        result["recording"] = recording_figures(args.preset, args.mode, args.steps, args.recording_repeats)
    if "codec" in only:
        result["codec"] = codec_figures(min(args.steps, 20000))
    if "derivation" in only:
        result["derivation"] = derivation_figures(args.preset, args.mode, args.steps, args.recording_repeats)
    if args.graph_repeats > 0 and "graph" in only:
        result["graph"] = graph_figures(args.preset, args.mode, args.graph_duration, args.graph_repeats,
                                        args.domain_id)
    if not args.no_scoring and "scoring" in only:
        result["scoring"] = scoring_figures(args.preset, args.domain_id + 10)
    if not args.no_main_command and "main_command" in only:
        result["main_command"] = main_command_figures(args.domain_id + 20)
    if args.startup_repeats > 0 and "startup" in only:
        result["startup"] = startup_figures(args.startup_repeats, args.domain_id + 25)
    if args.real_time_s > 0 and "real_time" in only:
        result["real_time_default"] = real_time_figures("default", args.real_time_s, args.domain_id + 30)
        result["real_time_light"] = real_time_figures("light", args.real_time_s, args.domain_id + 31)
        result["real_time_switch"] = real_time_figures("default", 12.0, args.domain_id + 32, switch_at_s=7.0)
    if not args.no_extra and "extra" in only:
        from bench_extra import extra_figures

        result["extra"] = extra_figures(args.domain_id + 40)
    result["load_after"] = load()
    print(json.dumps(result, indent=2))
    if args.markdown:
        command = " ".join(["./scripts/bench.py", *argv])
        Path(args.markdown).write_text(speed_table(result, command))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
