#!/usr/bin/env python3
"""The public code's own EA effect: the literal preset noise-free (T = 20 s one cycle, T = 10 s five cycles, both
modes, ROS-free loop) beside the code run in GNU Octave, and with noise from the committed sweeps.

Writes results/public_code.csv and docs/public_code.md (stamped with this command and the git revision);
--pages-only flies nothing and rebuilds the page from the committed CSV (--csv).

  ./scripts/public_code.py
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ROOT, ensure_environment

ensure_environment()

from ea_analysis.public_code_page import NoiseFreeRow, rebuild_page, write_page  # noqa: E402


def fly() -> list[NoiseFreeRow]:
    """The noise-free flights (ea_experiments.public_code.fly_noise_free)."""
    from ea_experiments.public_code import fly_noise_free  # flies: not for --pages-only

    return fly_noise_free()


def main(argv: list[str]) -> int:
    """Fly the noise-free cases and write the page and its CSV, or (--pages-only) the page from the CSV."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--page", type=Path, default=ROOT / "docs" / "public_code.md")
    parser.add_argument("--csv", type=Path, default=ROOT / "results" / "public_code.csv")
    parser.add_argument("--pages-only", action="store_true",
                        help="fly nothing: rebuild the page from the CSV of the noise-free flights (--csv)")
    args = parser.parse_args(argv)
    command = "./scripts/public_code.py" + ("" if not argv else " " + shlex.join(argv))
    if args.pages_only:
        rows = rebuild_page(command, args.page, args.csv, ROOT / "results")
        if rows is None:
            print(f"public_code.py: --pages-only needs {args.csv}, which does not exist (fly the cases first)",
                  file=sys.stderr)
            return 2
        print(f"rebuilt {args.page} from {args.csv}, flying nothing")
        return 0
    rows = fly()
    write_page(rows, command, args.page, args.csv, ROOT / "results")
    for row in rows:
        print(f"T = {row.period_s:g} s x {row.cycles}: baseline {row.baseline_trk_m:.5f} m, EA {row.ea_trk_m:.5f} m, "
              f"EA effect {row.ea_effect_percent:+.2f} %")
    print(f"wrote {args.page} and {args.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
