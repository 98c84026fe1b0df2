#!/usr/bin/env python3
"""Fly the estimation-aware stack and print the paper-style RMSE summary.

Until the node graph lands this runs the ROS-free closed loop (plant → sensors → EKF → reference →
INDI/EA controller) in one process. The first call sets up the project's virtual environment.

Example:  ./scripts/run.py --mode ea --period 20 --cycles 1
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()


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
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("-p", dest="overrides", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter override, e.g. -p controller.virtual_input:=lqr (node prefix optional)")
    return parser.parse_args(argv)


def main(argv: list[str]) -> int:
    from ea_bringup.closed_loop import run_closed_loop, summarize
    from ea_bringup.loop_config import flight_config
    from ea_model.config import ConfigError
    from ea_reference.reference import reference_summary

    args = parse_args(argv)
    overrides: dict[str, object] = {}
    try:
        from ea_bringup.loop_config import parse_override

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
        print(f"run.py: {err}", file=sys.stderr)
        return 2
    record = run_closed_loop(config, duration)
    summary = {"preset": config.preset, "seed": config.settings.seed, "mode": config.controller.mode,
               **summary_ref, **summarize(record)}
    if record.stopped_reason:
        summary["stopped"] = record.stopped_reason
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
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
