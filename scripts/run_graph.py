#!/usr/bin/env python3
"""Fly the estimation-aware stack through the ROS 2 node graph and print the RMSE summary.

Same flags as scripts/run.py, plus --out, --domain-id and --real-time. The nodes (ea_sim,
ea_estimator, ea_reference, ea_controller, ea_recorder) run as separate processes in lockstep; the
bag is read back to print the per-topic message counts and the paper-style summary.

Example:  ./scripts/run_graph.py --mode ea --duration 2 --domain-id 101
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

import run as run_script  # noqa: E402 - after the environment is set up


def parse_args(argv: list[str]):
    import argparse

    base = run_script.parse_args  # reuse run.py's flags, then add the graph's own
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--out", type=Path, default=None, help="output dir (default runs/<timestamp>_<mode>)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID)")
    parser.add_argument("--real-time", action="store_true", help="pace the sim to the wall clock")
    graph_args, rest = parser.parse_known_args(argv)
    if "-h" in rest or "--help" in rest:
        print(__doc__)
        print("graph flags: --out DIR, --domain-id N, --real-time; run.py flags:")
    args = base(rest)
    for key, value in vars(graph_args).items():
        setattr(args, key, value)
    return args


def main(argv: list[str]) -> int:
    import os
    import time

    from ea_bringup.bag import topic_message_counts
    from ea_bringup.closed_loop import summarize
    from ea_bringup.graph import GraphError, default_out_dir, run_graph
    from ea_bringup.graph_record import record_from_bag
    from ea_bringup.loop_config import flight_config, parse_override
    from ea_model.config import ConfigError
    from ea_reference.reference import reference_summary

    args = parse_args(argv)
    overrides: dict[str, object] = {}
    try:
        for text in args.overrides:
            name, value = parse_override(text)
            overrides[name.split(".", 1)[1] if name.startswith("ea_") else name] = value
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
        config = flight_config(args.preset, overrides)
        summary_ref = reference_summary(config.reference)
        if args.cycles is not None:
            duration = args.cycles * summary_ref["period_s"]
        else:
            duration = args.duration if args.duration is not None else config.plant.duration_s
    except ConfigError as err:
        print(f"run_graph.py: {err}", file=sys.stderr)
        return 2
    domain_id = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "42"))
    out = args.out or default_out_dir(config.controller.mode)
    start = time.monotonic()
    try:
        bag_dir = run_graph(args.preset, overrides, duration, out, domain_id, real_time=args.real_time)
    except GraphError as err:
        print(f"run_graph.py: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("run_graph.py: interrupted; every node stopped", file=sys.stderr)
        return 130
    wall = time.monotonic() - start
    counts = topic_message_counts(bag_dir)
    record = record_from_bag(bag_dir, config)
    from ea_bringup.bag import read_bag

    final = [m for topic, _type, _t, m in read_bag(bag_dir) if topic == "/sim/step"][-1]
    record.stopped_reason = {kv.key: kv.value for kv in final.status[0].values}.get("reason", "")
    summary = {"preset": config.preset, "seed": config.settings.seed, "mode": config.controller.mode,
               **summary_ref, **summarize(record), "bag": str(bag_dir), "wall_s": wall, "message_counts": counts}
    if args.json:
        if record.stopped_reason:
            summary["stopped"] = record.stopped_reason
        print(json.dumps(summary, indent=2))
        return 1 if record.stopped_reason else 0
    print(f"bag {bag_dir}  ({wall:.1f} s wall for {duration:g} s simulated)")
    print(f"{'topic':32s} messages")
    for topic, n in sorted(counts.items()):
        print(f"{topic:32s} {n}")
    print(f"preset {summary['preset']}  mode {summary['mode']}  seed {summary['seed']}  "
          f"T {summary['period_s']:.2f} s  mean speed {summary['mean_speed_mps']:.2f} m/s")
    print(f"{'quantity':32s} value")
    for key in ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_yaw_rmse_deg",
                "perceived_trk_pos_rmse_m", "saturation_fraction", "mean_nees"):
        print(f"{key:32s} {summary[key]:.4g}")
    if record.stopped_reason:
        print(f"STOPPED: {record.stopped_reason}")
    return 1 if record.stopped_reason else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
