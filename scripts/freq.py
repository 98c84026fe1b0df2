#!/usr/bin/env python3
"""Frozen-time frequency-domain analysis at coordinated-turn trims; writes docs/frequency.md + figures.

Example:  ./scripts/freq.py --presets paper_text,paper_code --laws lqr,flatness
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

import argparse  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402

from ea_analysis.frequency import DEFAULT_TURN_RATE  # noqa: E402
from ea_analysis.frequency_page import write_frequency_page  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The command line (see --help)."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--velocities", help="comma list [m/s] (default: linspace(2, 16, 15) + 2, 6.67, 11.3, 16)")
    p.add_argument("--presets", default="paper_text,paper_code")
    p.add_argument("--laws", default="lqr,flatness")
    p.add_argument("--turn-rate", type=float, default=None, help="turn rate Ω [rad/s] (default 0.3)")
    p.add_argument("--out", default=str(ROOT / "docs"), help="output directory of frequency.md")
    p.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    return p.parse_args(argv)


def main(argv: list[str]) -> int:
    """Write the page (ea_analysis.frequency_page.write_frequency_page); optionally print its table as JSON."""
    args = parse_args(argv)
    command = "./scripts/freq.py" + (" " + shlex.join(argv) if argv else "")
    result = write_frequency_page(
        args.out, command, presets=args.presets.split(","), laws=args.laws.split(","),
        velocities=[float(v) for v in args.velocities.split(",")] if args.velocities else None,
        turn_rate=DEFAULT_TURN_RATE if args.turn_rate is None else args.turn_rate)
    if args.json:
        print(json.dumps(result.table, indent=1, default=float))
    print(f"wrote {result.page} in {result.elapsed_s:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
