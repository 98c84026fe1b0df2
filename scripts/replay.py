#!/usr/bin/env python3
"""Replay a recorded graph run into the estimator (no plant) and compare the re-estimated /odom.

  ./scripts/replay.py RUN_OR_BAG [--topics /imu /position /velocity /cmd] [--domain-id N] [--out DIR]
                      [--set NAME:=VALUE ...] [--lookahead N]

RUN_OR_BAG is a run dir (with bag/) or a bag dir. Starts ea_estimator and ea_recorder (graph.py)
with the recorded run's parameters (the params file stored in the bag; --set overrides some, e.g.
estimator tuning), plus ea_replay, which republishes the recorded --topics (and always /clock and
the /sim/step manifests, which the estimator's protocol needs) step by step in stamp order, paced
on /odom. Leaving a sample topic out removes it from the manifests (the estimator runs without that
sensor). Writes a NEW bag (DIR/bag) and prints the max |recorded - re-estimated /odom| (state and
covariances) and how many /odom payloads are bit-identical. Exit 0 on success.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()


def parse_args(argv: list[str]):
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="recorded run dir (with bag/) or bag dir")
    parser.add_argument("--topics", nargs="+", default=["/imu", "/position", "/velocity", "/cmd"],
                        help="recorded topics to republish (default: /imu /position /velocity /cmd)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID)")
    parser.add_argument("--out", type=Path, default=None, help="output dir (default runs/<timestamp>_replay)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="NAME:=VALUE",
                        help="override a recorded parameter (repeatable)")
    parser.add_argument("--lookahead", type=int, default=1, help="steps sent ahead of /odom (default 1: lockstep)")
    return parser.parse_args(argv)


def replay(source: Path, out: Path, domain_id: int, topics: list[str], overrides: list[str] = (),
           lookahead: int = 1) -> tuple[Path, dict]:
    """Run the replay; return (new bag dir, odom_difference(recorded, new))."""
    from ea_bringup.graph import _ros_list, run_graph
    from ea_bringup.graph_record import odom_difference, resolve_run
    from ea_bringup.replay_node import REPLAYABLE

    unknown = [t for t in topics if t not in REPLAYABLE]
    if unknown:
        raise ValueError(f"cannot replay {unknown}; replayable: {', '.join(REPLAYABLE)}")
    bag_dir, params_text = resolve_run(source)
    out.mkdir(parents=True, exist_ok=True)
    recorded_params = out / "recorded_params.yaml"
    recorded_params.write_text(params_text)
    new_bag = run_graph(
        str(recorded_params), list(overrides), None, out, domain_id, nodes=("estimator", "recorder", "replay"),
        node_parameters={"replay": [f"source_bag:={bag_dir.resolve()}", f"topics:={_ros_list(topics)}",
                                    f"lookahead:={int(lookahead)}"]},
        recorder_wait=["/clock", "/sim/step", *topics, "/odom"])
    return new_bag, odom_difference(bag_dir, new_bag)


def main(argv: list[str]) -> int:
    import os
    import time

    from ea_bringup.graph import GraphError, default_out_dir

    args = parse_args(argv)
    domain_id = args.domain_id if args.domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "42"))
    out = args.out or default_out_dir("replay")
    start = time.monotonic()
    try:
        new_bag, diff = replay(args.source, out, domain_id, list(args.topics), args.overrides, args.lookahead)
    except (GraphError, ValueError, FileNotFoundError) as err:
        print(f"replay.py: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("replay.py: interrupted; every node stopped", file=sys.stderr)
        return 130
    print(f"bag {new_bag}  ({time.monotonic() - start:.1f} s wall)")
    print(f"/odom steps compared {diff['steps']}  max |recorded - re-estimated| {diff['max_abs_diff']:.3g}  "
          f"bit-identical payloads {diff['identical_payloads']}/{diff['steps']}")
    if diff["only_recorded"] or diff["only_replayed"]:
        print(f"stamps only in the recorded bag: {len(diff['only_recorded'])}, only in the new one: "
              f"{len(diff['only_replayed'])}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
