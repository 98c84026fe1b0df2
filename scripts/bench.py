#!/usr/bin/env python3
"""Speed figures of the stack as JSON, every one a ratio to something measured in the same run; asserts nothing.

* core: steps per second of the ROS-free closed loop at dt = 1 ms (plant + sensors, EKF, reference,
  INDI/EA), its cost split per component (µs per step), and, with --rotorpy-python PATH (a python
  with rotorpy 3.0.0 installed; never a dependency of this project), RotorPy's Multirotor + SE3Control
  at dt = 1 ms measured right after: the ratio core / RotorPy.
* graph: the lockstep node graph's wall time per step against its floor — the same processes, topics,
  message types and QoS with the computation removed (bench floor mode: every node publishes fixed
  payloads with the step's stamp instead of simulating, estimating and controlling) — flown in the same
  run, alternately.
* scoring: seconds to score a 20 s graph bag and a 20 s core record.
* main command: wall seconds of the README's main command (``./scripts/run.py --mode ea --period 20
  --cycles 1``: a 20 s graph flight, scored), after set-up, as a subprocess.
* real time (``--real-time-s S``): real-time flights of S simulated seconds at the default (paper's) rates and
  at the lighter setting (:data:`REAL_TIME_SETTINGS`), and the README's live switch (12 s, baseline → EA at
  7 s): late and skipped control steps, command latency p99 and largest, tracking RMSE against the lockstep
  flight of the same seed, the machine's load before each.
* bag writing/reading and the Foxglove bridge's cost to a publisher (``bench_extra.py``).
* the machine's load average before and after.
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
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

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


def core_figures(preset: str, mode: str, steps: int) -> dict:
    """Steps/s of the ROS-free loop and µs per step per component (the loop of ea_bringup.closed_loop, timed)."""
    from ea_bringup.closed_loop import build_components, run_closed_loop
    from ea_flight.flight_config import flight_config, with_duration

    config = with_duration(flight_config(preset, {"controller.mode": mode}), steps * 0.001)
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
    """Seconds to score a 20 s core record and a 20 s graph bag (flown here once each)."""
    from ea_analysis.scoring import score_recording
    from ea_bringup.flight import fly
    from ea_flight.flight_config import flight_config

    config = flight_config(preset)
    out = Path(tempfile.mkdtemp(prefix="ea_bench_score_"))
    try:
        figures = {}
        for backend in ("core", "graph"):
            result = fly(config, 20.0, backend, out / backend, domain_id=domain_id)
            assert result.recording is not None
            start = time.perf_counter()
            score_recording(result.recording)
            figures[f"score_{backend}_20s_s"] = round(time.perf_counter() - start, 3)
        return figures
    finally:
        shutil.rmtree(out, ignore_errors=True)


def main_command_figures(domain_id: int) -> dict:
    """Wall seconds of the README's main command (set-up done), run as a user runs it."""
    out = Path(tempfile.mkdtemp(prefix="ea_bench_main_"))
    command = [str(Path(__file__).resolve().parent / "run.py"), "--mode", "ea", "--period", "20", "--cycles", "1",
               "--quiet", "--out", str(out / "run"), "--domain-id", str(domain_id)]
    try:
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        wall = time.perf_counter() - start
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return {"command": "./scripts/run.py --mode ea --period 20 --cycles 1", "exit_code": done.returncode,
            "wall_s": round(wall, 2), "wall_over_simulated": round(wall / 20.0, 3)}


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
        rows.append(("score a 20 s recording", "≤ 2 s", f"**{scoring['score_graph_20s_s']} s** (graph bag), "
                     f"{scoring['score_core_20s_s']} s (core record)"))
    main_command = result.get("main_command")
    if main_command:
        rows.append((f"README main command `{main_command['command']}` after set-up (20 s flight, scored)", "≤ 45 s",
                     f"**{main_command['wall_s']:.1f} s** (exit {main_command['exit_code']}; "
                     f"{main_command['wall_over_simulated']} s wall per simulated s)"))
    lines = [stamp(command), "",
             f"Machine: {result['cpus']} CPUs ({result['machine']}), Python {result['python']}, "
             f"numpy {result['numpy']}; "
             f"load average (1/5/15 min) before {load_text(result.get('load_before'))}, after "
             f"{load_text(result.get('load_after'))}.", ""]
    lines += ["| figure | goal | this run |", "|---|---|---|", *(f"| {a} | {b} | {c} |" for a, b, c in rows)]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="paper_text")
    parser.add_argument("--mode", default="ea", choices=("baseline", "ea"))
    parser.add_argument("--steps", type=int, default=20000, help="steps of the core measurements")
    parser.add_argument("--rotorpy-python", default=None, metavar="PATH",
                        help="a python with rotorpy==3.0.0 installed (a separate venv): RotorPy's figure")
    parser.add_argument("--graph-repeats", type=int, default=3, help="graph and floor flights each (0 = skip)")
    parser.add_argument("--graph-duration", type=float, default=5.0, help="simulated seconds per graph flight")
    parser.add_argument("--no-scoring", action="store_true", help="skip the scoring figures")
    parser.add_argument("--no-main-command", action="store_true", help="skip timing the README's main command")
    parser.add_argument("--real-time-s", type=float, default=0.0, metavar="S",
                        help="also fly S simulated seconds in real time at the default rates and at the light "
                             "setting, and the 12 s live switch (0 = skip)")
    parser.add_argument("--no-extra", action="store_true", help="skip the bag and Foxglove figures (bench_extra.py)")
    parser.add_argument("--domain-id", type=int, default=95)
    parser.add_argument("--markdown", default=None, metavar="PATH",
                        help="also write the figures as a Markdown table (stamped with command and revision)")
    args = parser.parse_args(argv)

    import numpy as np

    result: dict = {"load_before": load(), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__, "machine": platform.machine(), "preset": args.preset, "mode": args.mode}
    core = core_figures(args.preset, args.mode, args.steps)
    result["core"] = core
    if args.rotorpy_python:
        rotorpy = rotorpy_figure(args.rotorpy_python, min(args.steps, 5000))
        if rotorpy is not None:
            result["rotorpy_steps_per_s"] = round(rotorpy, 1)
            result["core_over_rotorpy"] = round(core["steps_per_s"] / rotorpy, 1)
    if args.graph_repeats > 0:
        result["graph"] = graph_figures(args.preset, args.mode, args.graph_duration, args.graph_repeats,
                                        args.domain_id)
    if not args.no_scoring:
        result["scoring"] = scoring_figures(args.preset, args.domain_id + 10)
    if not args.no_main_command:
        result["main_command"] = main_command_figures(args.domain_id + 20)
    if args.real_time_s > 0:
        result["real_time_default"] = real_time_figures("default", args.real_time_s, args.domain_id + 30)
        result["real_time_light"] = real_time_figures("light", args.real_time_s, args.domain_id + 31)
        result["real_time_switch"] = real_time_figures("default", 12.0, args.domain_id + 32, switch_at_s=7.0)
    if not args.no_extra:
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
