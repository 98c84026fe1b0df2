#!/usr/bin/env python3
"""PNGs of one or more recorded flights: 3-D trajectory (reference dashed black, truth, estimate),
error norms over time (estimation ‖x̃‖ and perceived tracking ‖ε̂‖ for position, velocity, attitude,
rates), the four inputs with their limits, and the EA diagnostics (det Σ̄, ‖Δ(η)‖, mode). Several
recordings overlay with consistent colours (baseline brown, EA green); mode switches and fault
windows are shaded. A recording is a run directory, a bag directory (graph runs) or a record file
(core runs).

Example:  ./scripts/plot.py runs/A runs/B --out figures/
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

from ea_analysis.plotting import plot_recordings  # noqa: E402
from ea_analysis.recording import RecordingError  # noqa: E402
from ea_model.config import ConfigError  # noqa: E402


def main(argv: list[str]) -> int:
    """Draw the figures (ea_analysis.plotting.plot_recordings); exit 2 when a path is not a usable recording."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("recordings", nargs="+", type=Path, help="run directories, bag directories or record files")
    parser.add_argument("--out", type=Path, default=None, help="output directory (default: <first run>/figures)")
    args = parser.parse_args(argv)
    try:
        pngs = plot_recordings(args.recordings, args.out)
    except (RecordingError, ConfigError) as err:
        print(f"plot.py: {err}", file=sys.stderr)
        return 2
    for png in pngs:
        print(png)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
