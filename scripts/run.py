#!/usr/bin/env python3
"""Fly the estimation-aware stack (through the ROS 2 node graph by default) and print the RMSE summary.

Starts ea_sim, ea_estimator, ea_reference, ea_controller and the recorder as separate processes
(lockstep by default), records runs/<timestamp>_<mode>/bag (rosbag2 MCAP), then scores the bag.
With --backend core the same flight runs as the ROS-free loop in this process and records the same
bag (runs/<timestamp>_<mode>/bag: the graph's topics, schemas and sim-clock log times; see ea_bringup.flight).
The first call sets up the project's virtual environment.

Examples:
  ./scripts/run.py --mode ea --period 20 --cycles 1
  ./scripts/run.py --mode baseline --preset paper_code --duration 5 --seed 3 --domain-id 57
  ./scripts/run.py --real-time --control-period-steps 10 -p sensors.imu.rate_hz:=200 \
      -p sensors.attitude.rate_hz:=200 --duration 60                       # paced to the wall clock
  ./scripts/run.py --backend core --period 10 --cycles 10                  # the ROS-free loop, one process
  ./scripts/run.py --namespace uav1 --domain-id 60                         # the whole graph under /uav1
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ea_bringup.flight import FlightResult
    from ea_ros.protocol import Progress

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

SUMMARY_KEYS = ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_horizontal_rmse_m", "trk_vertical_rmse_m",
                "trk_yaw_rmse_deg", "perceived_trk_pos_rmse_m", "saturation_fraction")
NODE_NAMES = ("sim", "estimator", "reference", "controller", "recorder")


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mode", choices=("baseline", "ea"), default=None, help="controller mode (default: preset)")
    parser.add_argument("--preset", default="paper_text", help="a params file in config/ (name or path)")
    timing = parser.add_mutually_exclusive_group()
    timing.add_argument("--period", type=float, help="lemniscate period T [s]")
    timing.add_argument("--speed", type=float, help="lemniscate mean speed [m/s] instead of --period")
    length = parser.add_mutually_exclusive_group()
    length.add_argument("--cycles", type=float, help="fly this many reference cycles")
    length.add_argument("--duration", type=float, help="fly this many simulated seconds")
    parser.add_argument("--reference", choices=("lemniscate", "hover", "lateral_step"), default=None)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None, help="run directory (default ./runs/<timestamp>_<mode>)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of this run (default: env or 42)")
    parser.add_argument("--namespace", default="", help="push every node and topic (clock included) under /NAME")
    parser.add_argument("--real-time", action="store_true",
                        help="pace the sim to the wall clock; a command acts from the step after it arrives")
    parser.add_argument("--control-period-steps", type=int, default=None, metavar="N",
                        help="control and estimation period in physics steps (physics stays at dt); sets "
                             "controller.period_steps and estimator.period_steps")
    parser.add_argument("--max-late-fraction", type=float, default=0.01, metavar="F",
                        help="real time: exit 1 when more than this fraction of control steps were late (default 0.01)")
    parser.add_argument("--nodes", default=",".join(NODE_NAMES),
                        help=f"comma list of nodes to start (default all: {','.join(NODE_NAMES)})")
    parser.add_argument("--backend", choices=("graph", "core"), default="graph",
                        help="graph: the ROS 2 node graph (default); core: the ROS-free loop in one process")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress line on stderr during the flight")
    parser.add_argument("--no-score", action="store_true",
                        help="do not read the recording back (print its path and the message counts only)")
    parser.add_argument("--allow-infeasible", action="store_true",
                        help="fly a reference that demands more than twice what the vehicle can give")
    parser.add_argument("--foxglove", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                        help="stream the flight live to the Foxglove app (WebSocket on 127.0.0.1:PORT, default 8765)")
    parser.add_argument("--foxglove-host", default="127.0.0.1", metavar="ADDRESS",
                        help="address the Foxglove server listens on (default 127.0.0.1; wider exposes the flight)")
    parser.add_argument("--fault", dest="faults", action="append", default=[], metavar="KIND:START-END[:ARG]",
                        help="sensor fault (repeatable; appended to sim.faults): position_outage, imu_dropout, "
                             "attitude_dropout, position_outlier:S-E:METRES, noise_scale:S-E:FACTOR, "
                             "sensor_delay:S-E:SECONDS:SENSOR (see ea_model/faults.py)")
    parser.add_argument("-p", dest="overrides", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter override, e.g. -p controller.virtual_input:=lqr")
    return parser.parse_args(argv)


def overrides_from_args(args: argparse.Namespace) -> dict[str, object]:
    """The parameter overrides the flags ask for (``-p`` names are schema names, without a node prefix)."""
    from ea_flight.flight_config import parse_override

    overrides: dict[str, object] = {}
    for text in args.overrides:
        name, value = parse_override(text)
        overrides[name] = value
    if args.mode:
        overrides["controller.mode"] = args.mode
    if args.reference:
        overrides["reference.kind"] = args.reference
    if args.period is not None:
        overrides["reference.period_s"] = args.period
        overrides["reference.mean_speed_mps"] = 0.0
    if args.speed is not None:
        overrides["reference.mean_speed_mps"] = args.speed
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.control_period_steps is not None:
        overrides["controller.period_steps"] = args.control_period_steps
        overrides["estimator.period_steps"] = args.control_period_steps
    if args.faults:
        earlier = overrides.get("sim.faults", "")
        earlier = ",".join(earlier) if isinstance(earlier, list | tuple) else str(earlier or "")
        overrides["sim.faults"] = ",".join(filter(None, [earlier, *args.faults]))
    return overrides


def print_summary(score: dict) -> None:
    period = score.get("period_s")
    period_text = f"T {period:.2f} s  " if period else ""
    print(f"preset {score['preset']}  mode {score['mode']}  seed {score['seed']}  {period_text}"
          f"mean speed {score['mean_speed_mps']:.2f} m/s  max speed {score['max_speed_mps']:.2f} m/s")
    print(f"{'quantity':32s} value")
    for key in SUMMARY_KEYS:
        value = score.get(key)
        print(f"{key:32s} {'-' if value is None else format(value, '.4g')}")
    if score.get("real_time"):
        print(f"{'late control steps':32s} {score['late_steps']} of {score['control_steps']}")
        print(f"{'skipped control steps':32s} {score.get('skipped_control_steps', 0)}")
        print(f"{'command latency p99 [ms]':32s} {1e3 * (score.get('p99_lag_s') or 0.0):.2f}")
        print(f"{'largest command latency [ms]':32s} {1e3 * score['max_lag_s']:.2f}")
    for warning in score.get("warnings", []):
        print(f"WARNING: {warning}")
    if score.get("stopped"):
        print(f"STOPPED: {score['stopped']}")


class ProgressLine:
    """Once per wall second on stderr: simulated time of total, real-time factor (simulated s per wall s), ETA and, in
    real time, how far behind the graph is (late and skipped control steps, command latency p99 and largest)."""

    def __init__(self, real_time: bool) -> None:
        self.real_time = real_time
        self.tty = sys.stderr.isatty()
        self.printed = False

    def __call__(self, progress: Progress) -> None:
        done = progress.step / progress.steps if progress.steps else 1.0
        steps_per_s = progress.step / progress.wall_s if progress.wall_s > 0 else 0.0
        eta = (progress.steps - progress.step) / steps_per_s if steps_per_s > 0 else float("inf")
        text = (f"flight {100 * done:5.1f} %  step {progress.step}/{progress.steps}  real-time factor "
                f"{progress.real_time_factor:.2f}  ETA {eta:.0f} s")
        if self.real_time:
            text += (f"  late {progress.late_steps}  skipped {progress.skipped_control_steps}  lag p99 "
                     f"{1e3 * progress.p99_lag_s:.1f} ms  largest {1e3 * progress.max_lag_s:.1f} ms")
        print(("\r" if self.tty else "") + text, end="" if self.tty else "\n", file=sys.stderr, flush=True)
        self.printed = True

    def close(self) -> None:
        if self.printed and self.tty:
            print(file=sys.stderr)


def main(argv: list[str]) -> int:
    from ea_bringup.feasibility import reference_demands
    from ea_bringup.flight import fly
    from ea_bringup.graph import MAX_DOMAIN_ID, GraphError, OutputDirError, default_out_dir
    from ea_flight.flight_config import flight_config, with_duration
    from ea_model.config import ConfigError
    from ea_ros.topics import Role

    args = parse_args(argv)
    roles = tuple(n.strip() for n in args.nodes.split(",") if n.strip())
    unknown = [n for n in roles if n not in NODE_NAMES]
    if unknown:
        print(f"run.py: --nodes: unknown node(s) {', '.join(unknown)}; known: {', '.join(NODE_NAMES)}",
              file=sys.stderr)
        return 2
    try:
        config = flight_config(args.preset, overrides_from_args(args))
        reference = config.reference_summary()
        if args.cycles is not None:
            if not reference.get("period_s"):
                raise ConfigError(f"--cycles needs a periodic reference; '{config.reference.kind}' has none")
            duration = args.cycles * reference["period_s"]
        else:
            duration = args.duration if args.duration is not None else config.plant.duration_s
        if not duration > 0:
            raise ConfigError(f"flight duration {duration!r} s must be > 0")
        if not 0.0 <= args.max_late_fraction <= 1.0:
            raise ConfigError(f"--max-late-fraction {args.max_late_fraction!r}: allowed [0, 1]")
        config = with_duration(config, duration)
    except ConfigError as err:
        print(f"run.py: {err}", file=sys.stderr)
        return 2
    demands = [d for d in reference_demands(config, duration) if d.infeasible]
    for demand in demands:
        print(f"run.py: warning: the reference asks more than the vehicle can give: {demand.text()}", file=sys.stderr)
    refused = [d for d in demands if d.refused]
    if refused and not args.allow_infeasible:
        print(f"run.py: refused: {refused[0].text()} — beyond twice what the vehicle can give; fly it anyway with "
              "--allow-infeasible", file=sys.stderr)
        return 2
    domain_id = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "42"))
    if args.backend == "graph" and not 0 <= domain_id <= MAX_DOMAIN_ID:
        source = "--domain-id" if args.domain_id is not None else "$ROS_DOMAIN_ID"
        print(f"run.py: {source} {domain_id} is out of range; allowed [0, {MAX_DOMAIN_ID}] (Fast DDS: the "
              f"port 7400 + 250 * id would pass 65535)", file=sys.stderr)
        return 2
    if args.backend == "core" and (args.real_time or args.namespace or args.foxglove is not None):
        print("run.py: --real-time, --namespace and --foxglove need the node graph (--backend graph)", file=sys.stderr)
        return 2
    # From here on Ctrl-C raises KeyboardInterrupt (until now _env's quiet handler exited 130: set-up, including
    # the kernels' first load, started nothing that needs stopping): it must always stop the flight, even when a
    # parent started us with SIGINT ignored (background jobs of non-interactive shells); the graph then stops
    # every child by PID.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    out = args.out or default_out_dir(config.controller.mode.value)
    progress = None if args.quiet else ProgressLine(args.real_time)
    if args.backend == "graph" and not args.quiet:
        namespace = f", namespace /{args.namespace}" if args.namespace else ""
        print(f"run.py: ROS_DOMAIN_ID {domain_id}, discovery LOCALHOST{namespace}: another rclpy process joins with "
              f"ROS_DOMAIN_ID={domain_id} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (source scripts/env.sh)",
              file=sys.stderr)
    bridge = None
    try:
        if args.foxglove is not None:
            from ea_bringup.foxglove_launch import start_bridge

            bridge = start_bridge(args.foxglove, args.foxglove_host, domain_id, args.namespace, out)
        result = fly(config, duration, args.backend, out, domain_id=domain_id, real_time=args.real_time,
                     namespace=args.namespace, roles=tuple(Role(r) for r in roles), progress=progress)
    except OutputDirError as err:  # refused before any node started
        print(f"run.py: {err}", file=sys.stderr)
        return 2
    except GraphError as err:
        if progress is not None:
            progress.close()
        print(f"run.py: {err}", file=sys.stderr)
        print_partial_bag(Path(out) / "bag")
        return 1
    except KeyboardInterrupt:
        print("\nrun.py: interrupted; every node was stopped", file=sys.stderr)
        return 130
    finally:
        if bridge is not None:
            bridge.stop()
    if progress is not None:
        progress.close()
    return report(args, result, duration)


def report(args: argparse.Namespace, result: FlightResult, duration: float) -> int:
    """Print what the flight recorded and its score; the exit code (1 for a stopped or too-late flight)."""
    from ea_analysis.scoring import score_record, score_recording
    from ea_bag import topic_message_counts

    recording = result.recording
    if args.no_score or (args.backend == "graph" and "sim" not in args.nodes):
        counts = topic_message_counts(recording) if recording is not None and recording.is_dir() else {}
        print(json.dumps({"recording": str(recording), "wall_s": round(result.wall_s, 2),
                          "message_counts": counts}, indent=2))
        return 0
    score: dict[str, Any]  # the ScoreRow and this run's wall time
    if recording is not None:
        score = dict(score_recording(recording))
    else:
        assert result.record is not None
        score = dict(score_record(result.record))
    wall = result.wall_s
    score["wall_s"] = round(wall, 2)
    score["real_time_factor"] = round(duration / wall, 3) if wall > 0 else None
    if args.json:
        print(json.dumps(score, indent=2, allow_nan=False))
    else:
        print(f"{args.backend}: {recording}  ({wall:.1f} s wall for {duration:g} s simulated)")
        counts = score.get("message_counts") or {}
        if counts:
            print(f"{'topic':32s} messages")
            for topic, n in sorted(counts.items()):
                print(f"{topic:32s} {n}")
        print_summary(score)
    if score.get("stopped"):
        return 1
    if score.get("real_time") and score.get("control_steps"):
        fraction = score["late_steps"] / score["control_steps"]
        if fraction > args.max_late_fraction:
            print(f"run.py: real time not kept: {score['late_steps']} of {score['control_steps']} control steps "
                  f"({100 * fraction:.2f} %) were late, above --max-late-fraction {args.max_late_fraction:g}; "
                  "a longer control period (--control-period-steps), lower sensor rates (-p sensors.imu.rate_hz:=200 "
                  "-p sensors.attitude.rate_hz:=200) or a less loaded machine keeps up",
                  file=sys.stderr)
            return 1
    return 0


def print_partial_bag(bag_dir: Path) -> None:
    """After a failed run: what the bag holds (to stderr) and how to score or repair it."""
    from ea_bag import BagError, bag_is_complete, topic_message_counts

    try:
        complete = bag_is_complete(bag_dir)
        counts = topic_message_counts(bag_dir)
    except (BagError, OSError):
        print(f"run.py: no bag was written ({bag_dir})", file=sys.stderr)
        return
    state = "closed" if complete else "INCOMPLETE (the recorder did not close it)"
    print(f"run.py: partial bag {bag_dir} {state}; messages up to the failure: "
          + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())), file=sys.stderr)
    hint = f"./scripts/score.py {bag_dir}" if complete else f"./scripts/repair.py {bag_dir}, then score.py"
    print(f"run.py: next: {hint}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
