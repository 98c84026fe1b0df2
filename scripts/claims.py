#!/usr/bin/env python3
"""Every claim and figure of the paper examined (issue 20): docs/claims.md, its figures under docs/figures/claims/,
results/claims/{flights,fix_bins,verdicts}.csv, in one command.

Takes each claim in the paper's order, quotes it by its LaTeX label, and gives the experiment, the numbers with
their intervals and a verdict generated from the data (supported, partly supported, contradicted, inconclusive,
not testable here, not yet tested). It reads the committed sweeps (results/runs.csv, results/paper_length/),
docs/frequency.md and, when they exist, the paradigms study's results/paradigms/cells.csv and docs/paradigms.md,
and flies only what no committed run has (the position-fix rate sweep 10 → 1 Hz, per-step records for the cross
term, the tube, the control effort, the load factor and the figures: about 90 ROS-free flights, a few minutes on
two workers; re-running resumes, complete runs are kept under results/claims/runs/).

--pages-only flies nothing: it rebuilds the page, its CSV-drawn figures and verdicts.csv from the committed
results/claims/flights.csv and fix_bins.csv (the figures drawn from records are kept as drawn).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ROOT, ensure_environment

ensure_environment()

from ea_analysis.claims_page import ClaimsPageOptions, rebuild_page  # noqa: E402


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The command line (see --help)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5,
                        help="seeds 0..N-1 per point of the fix-rate sweep, the effort flights and the hover "
                             "(default 5; at least 3 for the paired bootstrap intervals)")
    parser.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "claims", help="the claims' results directory")
    parser.add_argument("--page", type=Path, default=ROOT / "docs" / "claims.md", help="the generated page")
    parser.add_argument("--results", type=Path, default=ROOT / "results",
                        help="the committed results the verdicts read (runs.csv, paper_length/, paradigms/)")
    parser.add_argument("--docs", type=Path, default=ROOT / "docs",
                        help="the generated pages the verdicts read (frequency.md, paradigms.md)")
    parser.add_argument("--readme", type=Path, default=None, metavar="PATH",
                        help="the README whose generated block 'claims' to rewrite when it has its markers (default: "
                             "the repository's README.md when the page is the default one)")
    parser.add_argument("--dry-run", action="store_true", help="print the flight count, fly nothing")
    parser.add_argument("--pages-only", action="store_true",
                        help="fly nothing: rebuild the page, its CSV figures and verdicts.csv from <out>/flights.csv")
    args = parser.parse_args(argv)
    if args.seeds < 3:
        parser.error(f"--seeds {args.seeds}: the paired bootstrap intervals need at least 3 seeds")
    if args.workers < 1:
        parser.error(f"--workers {args.workers}: at least 1")
    return args


def main(argv: list[str]) -> int:
    """Fly what is missing and write the page, or (--pages-only) rebuild it from the CSVs; the exit code."""
    args = parse_args(argv)
    command = "./scripts/claims.py" + ("" if not argv else " " + shlex.join(argv))
    readme = args.readme or (ROOT / "README.md" if args.page == ROOT / "docs" / "claims.md" else None)
    options = ClaimsPageOptions(out=args.out, page=args.page, results=args.results, docs=args.docs, readme=readme)

    def say(text: str) -> None:
        print(text, flush=True)

    if args.pages_only:
        return rebuild_page(options, command, say)
    from ea_experiments.claims_flights import ClaimsOptions, run_claims  # flies: not for --pages-only

    return run_claims(ClaimsOptions(page=options, seeds=args.seeds, workers=args.workers, dry_run=args.dry_run),
                      command, say)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
