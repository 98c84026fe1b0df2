#!/usr/bin/env python3
"""The public code's own EA effect: the literal preset noise-free (T = 20 s one cycle, T = 10 s five cycles, both
modes, ROS-free loop) beside the code run in GNU Octave, and with noise from the committed sweeps.

Writes results/public_code.csv and docs/public_code.md (stamped with this command and the git revision).

  ./scripts/public_code.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ensure_environment

ensure_environment()

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--page", type=Path, default=ROOT / "docs" / "public_code.md")
    parser.add_argument("--csv", type=Path, default=ROOT / "results" / "public_code.csv")
    args = parser.parse_args(argv)
    from ea_experiments.public_code import fly_noise_free, write_page

    rows = fly_noise_free()
    write_page(rows, " ".join(["./scripts/public_code.py", *argv]), args.page, args.csv, ROOT / "results")
    for row in rows:
        print(f"T = {row.period_s:g} s x {row.cycles}: baseline {row.baseline_trk_m:.5f} m, EA {row.ea_trk_m:.5f} m, "
              f"EA effect {row.ea_effect_percent:+.2f} %")
    print(f"wrote {args.page} and {args.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
