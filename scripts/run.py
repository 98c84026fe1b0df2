#!/usr/bin/env python3
"""Fly the estimation-aware stack through the ROS 2 node graph and print the RMSE summary.

Starts ea_sim, ea_estimator, ea_reference, ea_controller and the recorder as separate processes
(lockstep by default), records runs/<timestamp>_<mode>/bag (rosbag2 MCAP), then scores the bag.
The first call sets up the project's virtual environment.

Examples:
  ./scripts/run.py --mode ea --period 20 --cycles 1
  ./scripts/run.py --mode baseline --preset paper_code --duration 5 --seed 3 --domain-id 57
  ./scripts/run.py --nodes estimator,recorder --duration 5 ...   # a graph without the plant (replay)
  ./scripts/run.py --backend core ...                            # the ROS-free loop, one process
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

#: Largest ROS_DOMAIN_ID Fast DDS accepts with the default port base (7400 + 250 id + offsets ≤ 65535).
MAX_DOMAIN_ID = 232
NODE_NAMES = ("sim", "estimator", "reference", "controller", "recorder")
SUMMARY_KEYS = ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg",
                "perceived_trk_pos_rmse_m", "saturation_fraction")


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
    parser.add_argument("--out", type=Path, default=None, help="run directory (default runs/<timestamp>_<mode>)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of this run (default: env or 42)")
    parser.add_argument("--real-time", action="store_true", help="pace the sim to the wall clock (zero-order hold)")
    parser.add_argument("--nodes", default=",".join(NODE_NAMES),
                        help=f"comma list of nodes to start (default all: {','.join(NODE_NAMES)})")
    parser.add_argument("--backend", choices=("graph", "core"), default="graph",
                        help="graph: the ROS 2 node graph (default); core: the ROS-free loop in one process")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--no-score", action="store_true",
                        help="graph: do not read the bag back (print bag path and message counts only)")
    parser.add_argument("--fault", dest="faults", action="append", default=[], metavar="KIND:START-END[:ARG]",
                        help="sensor fault (repeatable; appended to sim.faults): position_outage, imu_dropout, "
                             "attitude_dropout, position_outlier:S-E:METRES, noise_scale:S-E:FACTOR, "
                             "sensor_delay:S-E:SECONDS:SENSOR (see ea_sim/faults.py)")
    parser.add_argument("-p", dest="overrides", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter override, e.g. -p controller.virtual_input:=lqr")
    return parser.parse_args(argv)


def overrides_from_args(args: argparse.Namespace) -> dict[str, object]:
    """The parameter overrides the flags ask for (``-p`` names may carry a node prefix)."""
    from ea_bringup.loop_config import parse_override

    overrides: dict[str, object] = {}
    for text in args.overrides:
        name, value = parse_override(text)
        node, _, rest = name.partition(".")
        overrides[rest if node.startswith("ea_") and rest else name] = value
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
    if args.faults:
        earlier = overrides.get("sim.faults", "")
        earlier = ",".join(earlier) if isinstance(earlier, list | tuple) else str(earlier or "")
        overrides["sim.faults"] = ",".join(filter(None, [earlier, *args.faults]))
    return overrides


def print_summary(summary: dict, stopped: str) -> None:
    period = summary.get("period_s")
    period_text = f"T {period:.2f} s  " if period else ""
    print(f"preset {summary['preset']}  mode {summary['mode']}  seed {summary['seed']}  {period_text}"
          f"mean speed {summary['mean_speed_mps']:.2f} m/s  max speed {summary['max_speed_mps']:.2f} m/s")
    print(f"{'quantity':32s} value")
    for key in SUMMARY_KEYS:
        print(f"{key:32s} {summary[key]:.4g}")
    if summary.get("late_steps") is not None:
        print(f"{'late_steps (command held)':32s} {summary['late_steps']}")
    if stopped:
        print(f"STOPPED: {stopped}")


def stop_reason(bag_dir: Path) -> str:
    """The reason the sim gave in its final manifest for stopping early ('' = ran to the end)."""
    from ea_bringup.bag import read_bag

    final = None
    for topic, _type, _t, message in read_bag(bag_dir):
        if topic == "/sim/step":
            final = message
    if final is None or not final.status:
        return ""
    return {kv.key: kv.value for kv in final.status[0].values}.get("reason", "")


def print_partial_bag(bag_dir: Path) -> None:
    """After a failed run: what the bag holds (to stderr) and how to score or repair it."""
    from ea_bringup.bag import BagError, bag_is_complete, topic_message_counts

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


def main(argv: list[str]) -> int:
    # Ctrl-C must always stop the flight, even when a parent started us with SIGINT ignored
    # (background jobs of non-interactive shells): the graph then stops every child by PID.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    from ea_bringup.closed_loop import run_closed_loop, summarize
    from ea_bringup.loop_config import flight_config
    from ea_model.config import ConfigError
    from ea_reference.reference import reference_summary

    args = parse_args(argv)
    nodes = tuple(n.strip() for n in args.nodes.split(",") if n.strip())
    unknown = [n for n in nodes if n not in NODE_NAMES]
    if unknown:
        print(f"run.py: --nodes: unknown node(s) {', '.join(unknown)}; known: {', '.join(NODE_NAMES)}",
              file=sys.stderr)
        return 2
    try:
        overrides = overrides_from_args(args)
        config = flight_config(args.preset, overrides)
        reference = reference_summary(config.reference)
        if args.cycles is not None:
            if not reference.get("period_s"):
                raise ConfigError(f"--cycles needs a periodic reference; '{config.reference.kind}' has none")
            duration = args.cycles * reference["period_s"]
        else:
            duration = args.duration if args.duration is not None else config.plant.duration_s
        if not duration > 0:
            raise ConfigError(f"flight duration {duration!r} s must be > 0")
    except ConfigError as err:
        print(f"run.py: {err}", file=sys.stderr)
        return 2
    head = {"preset": config.preset, "seed": config.settings.seed, "mode": config.controller.mode, **reference}

    if args.backend == "core":
        record = run_closed_loop(config, duration)
        summary = {**head, **summarize(record)}
        stopped = record.stopped_reason
    else:
        from ea_bringup.bag import topic_message_counts
        from ea_bringup.graph import GraphError, OutputDirError, default_out_dir, run_graph
        from ea_bringup.graph_record import record_from_bag

        domain_id = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "42"))
        if not 0 <= domain_id <= MAX_DOMAIN_ID:
            source = "--domain-id" if args.domain_id is not None else "$ROS_DOMAIN_ID"
            print(f"run.py: {source} {domain_id} is out of range; allowed [0, {MAX_DOMAIN_ID}] (Fast DDS: the "
                  f"port 7400 + 250 * id would pass 65535)", file=sys.stderr)
            return 2
        out = args.out or default_out_dir(config.controller.mode)
        start = time.monotonic()
        try:
            bag_dir = run_graph(args.preset, overrides, duration, out, domain_id, real_time=args.real_time,
                                nodes=nodes)
        except OutputDirError as err:  # refused before any node started
            print(f"run.py: {err}", file=sys.stderr)
            return 2
        except GraphError as err:
            print(f"run.py: {err}", file=sys.stderr)
            print_partial_bag(out / "bag")
            return 1
        except KeyboardInterrupt:
            print("run.py: interrupted; every node was stopped", file=sys.stderr)
            return 130
        wall = time.monotonic() - start
        counts = topic_message_counts(bag_dir)
        if "sim" not in nodes or args.no_score:
            print(json.dumps({"bag": str(bag_dir), "wall_s": wall, "message_counts": counts}, indent=2))
            return 0
        record = record_from_bag(bag_dir, config)
        stopped = stop_reason(bag_dir)
        summary = {**head, **summarize(record), "bag": str(bag_dir), "wall_s": round(wall, 2),
                   "real_time_factor": round(duration / wall, 3), "message_counts": counts}
        if args.real_time:
            import re

            late = re.search(r"late steps (\d+) of (\d+)", (Path(out) / "logs" / "sim.log").read_text())
            summary["late_steps"] = int(late.group(1)) if late else None
        if not args.json:
            print(f"bag {bag_dir}  ({wall:.1f} s wall for {duration:g} s simulated)")
            print(f"{'topic':32s} messages")
            for topic, n in sorted(counts.items()):
                print(f"{topic:32s} {n}")
    if args.backend == "graph":
        summary.pop("mean_nees", None)  # the bag carries no ground-truth covariance pairing
    if args.json:
        print(json.dumps({**summary, **({"stopped": stopped} if stopped else {})}, indent=2))
    else:
        print_summary(summary, stopped)
    return 1 if stopped else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
