#!/usr/bin/env python3
"""PNGs of one or more recorded flights: 3-D trajectory (reference dashed black, truth, estimate),
error norms over time (estimation ‖x̃‖ and perceived tracking ‖ε̂‖ for position, velocity, attitude,
rates), the four inputs with their limits, and the EA diagnostics (det Σ̄, ‖Δ(η)‖, mode). Several
bags overlay with consistent colours (baseline brown, EA green); mode switches and fault windows
are shaded.

Example:  ./scripts/plot.py runs/A runs/B --out figures/
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bags", nargs="+", type=Path, help="run directories or bag directories")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default: <first run>/figures)")
    args = parser.parse_args(argv)

    from ea_bringup.graph_record import record_from_bag
    from ea_bringup.plotting import LabelledFlight, fault_windows, plot_all
    from ea_bringup.scoring import ScoreError, config_from_bag, resolve_bag_dir

    flights = []
    for path in args.bags:
        try:
            bag = resolve_bag_dir(path)
            config, _ = config_from_bag(bag)
        except ScoreError as err:
            print(f"plot.py: {err}", file=sys.stderr)
            return 2
        record = record_from_bag(bag, config)
        label = f"{path.name} ({config.controller.mode})"
        flights.append(LabelledFlight(label, record, config.vehicle, fault_windows(config)))
    out = args.out or (resolve_bag_dir(args.bags[0]).parent / "figures")
    for png in plot_all(flights, out):
        print(png)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
