#!/usr/bin/env python3
"""Replay a recorded graph run into the estimator (no plant) and compare the re-estimated /odom.

  ./scripts/replay.py RUN_OR_BAG [--topics /imu /position /velocity /cmd] [--domain-id N] [--out DIR]
                      [-p NAME:=VALUE ...] [--lookahead N]

RUN_OR_BAG is a run dir (with bag/) or a bag dir. Starts ea_estimator and ea_recorder (graph.py)
with the recorded run's parameters (the params file stored in the bag; -p name:=value overrides some,
e.g. estimator tuning, exactly like run.py's -p; --set is an alias), plus ea_replay, which
republishes /clock and the recorded --topics (names with or without the leading slash; /cmd is
required) bit for bit, each at the step the sim delivered it, paced on /odom, then a done manifest
on /sim/step. Leaving a sample topic out disables its sensors in the replayed configuration
(leaving out /imu disables gyro, accelerometer and AHRS attitude), so the estimator runs without
them. Writes a NEW bag (DIR/bag) and prints the per-stamp comparison of recorded vs re-estimated
/odom: steps compared, max |difference| (state and covariances) and how many payloads are
bit-identical. Exit 0 on success; 2 when the configuration or the request is
refused before any node starts (an unknown parameter, named with the nearest valid names; an invalid
value; a topic or a recording it cannot replay); 1 on any other error or when the stamps differ.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

if TYPE_CHECKING:
    import argparse


def parse_args(argv: list[str]) -> argparse.Namespace:
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="recorded run dir (with bag/) or bag dir")
    parser.add_argument("--topics", nargs="+", default=["/imu", "/position", "/velocity", "/cmd"],
                        help="recorded topics to republish (default: /imu /position /velocity /cmd)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID)")
    parser.add_argument("--out", type=Path, default=None, help="output dir (default runs/<timestamp>_replay)")
    parser.add_argument("-p", "--set", dest="overrides", action="append", default=[], metavar="NAME:=VALUE",
                        help="override a recorded parameter, as run.py's -p (repeatable; --set is an alias)")
    parser.add_argument("--lookahead", type=int, default=1, help="steps sent ahead of /odom (default 1: lockstep)")
    return parser.parse_args(argv)


def main(argv: list[str]) -> int:
    import os
    import time

    from ea_analysis.recording import RecordingError
    from ea_bringup.graph import GraphError, default_out_dir
    from ea_bringup.replay import ReplayError, run_replay
    from ea_model.config import ConfigError

    args = parse_args(argv)
    domain_id = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "42"))
    out = args.out or default_out_dir("replay")
    start = time.monotonic()
    try:
        new_bag, diff = run_replay(args.source, out, domain_id, list(args.topics), args.overrides, args.lookahead)
    except (ConfigError, ReplayError) as err:  # refused before any node started
        print(f"replay.py: {err}", file=sys.stderr)
        return 2
    except (GraphError, ValueError, RecordingError, FileNotFoundError) as err:
        print(f"replay.py: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("replay.py: interrupted; every node stopped", file=sys.stderr)
        return 130
    print(f"bag {new_bag}  ({time.monotonic() - start:.1f} s wall)")
    print(f"/odom steps compared {diff.steps}  max |recorded - re-estimated| {diff.max_abs_diff:.3g}  "
          f"bit-identical payloads {diff.identical_payloads}/{diff.steps}")
    if diff.only_recorded or diff.only_replayed:
        print(f"stamps only in the recorded bag: {len(diff.only_recorded)}, only in the new one: "
              f"{len(diff.only_replayed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
