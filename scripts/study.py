#!/usr/bin/env python3
"""Two studies. --study indi (the default), the INDI study (issue 13): xdot source × {matched model, each model
mismatch at ±20 %, a constant force and a constant torque disturbance} × {baseline, EA} × seeds, one lemniscate
cycle each; paired intervals for EA vs baseline and for each source vs model; results under --out, the page at
--page with figures.

Flights run on the ROS-free loop in local worker processes (or on a Dask cluster with --scheduler).
Re-running the same command resumes (complete runs are kept; where the recordings are absent, as on a
fresh clone, the committed runs.csv rows of the flights they name); --rescore scores every complete run
again from its recording (and flies the flights kept only as rows); --dry-run prints the flight count and
an ETA and flies nothing; --pages-only flies nothing and rebuilds the page, its figures and the aggregate
CSVs from the committed per-run CSV (results/indi/runs.csv).

--study paradigms (issue 19): estimator.kind {ekf, ukf, iekf} x controller.law {indi, geometric} x
controller.awareness {additive, parametric} x {baseline, EA} on paper_text at T = 20, 15, 10 s (one cycle) and
10 cycles at T = 10 s for {ekf, ukf} x indi x additive; EA's effect in the paper's form and per seed, Holm, TOST;
--graph-check N flights re-flown through the node graph; results under results/paradigms, the page
docs/paradigms.md. --kinds/--laws/--awareness/--periods/--no-long fly a part of it.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ROOT, ensure_environment

ensure_environment()

from ea_analysis.indi_page import IndiPageOptions, rebuild_pages  # noqa: E402
from ea_analysis.prose import BlockError  # noqa: E402
from ea_analysis.rebuild import Printer  # noqa: E402


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The command line (see --help)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", choices=("indi", "paradigms"), default="indi", help="which study (default indi)")
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 per cell and mode (default 20)")
    parser.add_argument("--cycles", type=float, default=1.0, help="lemniscate cycles per flight (default 1)")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "indi", help="results directory")
    parser.add_argument("--page", type=Path, default=None, help="generated page (default docs/indi.md)")
    parser.add_argument("--readme", type=Path, default=None, metavar="PATH",
                        help="the README whose generated block of this page to rewrite (default: the repository's "
                             "README.md when the page is the default one, else none)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local worker processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run the flights on a Dask distributed cluster (e.g. tcp://host:8786); its workers "
                             "need the project installed and --out on a shared file system")
    parser.add_argument("--dry-run", action="store_true", help="print the flight count and an ETA, fly nothing")
    parser.add_argument("--rescore", action="store_true",
                        help="score every complete run again from its recording; fly only what is missing")
    parser.add_argument("--pages-only", action="store_true",
                        help="fly nothing: rebuild the page, its figures, cells.csv and vs_model.csv from the "
                             "per-run CSV (<out>/runs.csv, or --runs-csv)")
    parser.add_argument("--runs-csv", type=Path, default=None, metavar="PATH",
                        help="with --pages-only: the per-run CSV to rebuild from (default <out>/runs.csv)")
    paradigms = parser.add_argument_group("--study paradigms")
    paradigms.add_argument("--kinds", nargs="+", default=None, metavar="KIND", help="estimator kinds (default all)")
    paradigms.add_argument("--laws", nargs="+", default=None, metavar="LAW", help="control laws (default all)")
    paradigms.add_argument("--awareness", nargs="+", default=None, metavar="KIND",
                           help="awareness kinds (default all)")
    paradigms.add_argument("--periods", nargs="+", type=float, default=None, metavar="T",
                           help="lemniscate periods [s] of the one-cycle cells (default 20 15 10)")
    paradigms.add_argument("--no-long", action="store_true", help="leave out the 10-cycle cells at T = 10 s")
    paradigms.add_argument("--graph-check", type=int, default=3, metavar="N",
                           help="re-fly N flights through the node graph and compare scores (default 3; 0: none)")
    paradigms.add_argument("--domain-id", type=int, default=118, help="ROS domain of the graph check (default 118)")
    args = parser.parse_args(argv)
    if args.study == "indi" and any(getattr(args, name) not in (None, False) for name in
                                    ("kinds", "laws", "awareness", "periods", "no_long")):
        parser.error("--kinds/--laws/--awareness/--periods/--no-long are options of --study paradigms")
    if args.study == "paradigms":
        from ea_analysis.paradigm_cells import AWARENESS, KINDS, LAWS  # the study's vocabulary: only for it

        for name, allowed in (("kinds", KINDS), ("laws", LAWS), ("awareness", AWARENESS)):
            bad = [v for v in getattr(args, name) or () if v not in allowed]
            if bad:
                parser.error(f"--{name} {' '.join(bad)}: allowed values: {', '.join(allowed)}")
        if args.seeds < 3:
            parser.error(f"--seeds {args.seeds}: the paired bootstrap intervals need at least 3 seeds")
    if args.runs_csv is not None and not args.pages_only:
        parser.error("--runs-csv is read by --pages-only only")
    if args.seeds < 2:
        parser.error(f"--seeds {args.seeds}: the paired intervals need at least 2 seeds")
    return args


def default_paths(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """(page, README) of the command line: docs/indi.md and the repository's README unless given."""
    return args.page or ROOT / "docs" / "indi.md", args.readme or (ROOT / "README.md" if args.page is None else None)


def fly(args: argparse.Namespace, command: str, say: Printer) -> int:
    """Run the study of the command line (ea_experiments.indi_study.run_study); its exit code."""
    from ea_experiments.indi_study import StudyOptions, run_study  # flies: not for --pages-only

    page, readme = default_paths(args)
    options = StudyOptions(out=args.out, page=page, seeds=args.seeds, cycles=args.cycles, workers=args.workers,
                           scheduler=args.scheduler, rescore=args.rescore, dry_run=args.dry_run, readme=readme)
    return run_study(options, command, say)


def paradigms(args: argparse.Namespace, command: str, say: Printer) -> int:
    """The paradigms study of the command line (or, --pages-only, its page from the committed runs.csv)."""
    from ea_analysis.paradigm_cells import AWARENESS, KINDS, LAWS, PERIODS_S, default_cells  # only for this study
    from ea_analysis.paradigm_page import PageOptions, rebuild_page  # only for this study

    out = args.out if args.out != ROOT / "results" / "indi" else ROOT / "results" / "paradigms"
    page = args.page or ROOT / "docs" / "paradigms.md"
    cells = default_cells(args.kinds or KINDS, args.laws or LAWS, args.awareness or AWARENESS,
                          args.periods or PERIODS_S, not args.no_long)
    if args.pages_only:
        return rebuild_page(PageOptions(out=out, page=page, cells=cells), command, say, args.runs_csv)
    from ea_experiments.paradigm_study import StudyOptions, run_study  # flies: not for --pages-only

    return run_study(StudyOptions(out=out, page=page, seeds=args.seeds, cells=cells, workers=args.workers,
                                  graph_check=args.graph_check, domain_id=args.domain_id, rescore=args.rescore,
                                  dry_run=args.dry_run), command, say)


def main(argv: list[str]) -> int:
    """Run the study, or (--pages-only) rebuild its page from the per-run CSV; the exit code."""
    args = parse_args(argv)
    command = "./scripts/study.py" + ("" if not argv else " " + shlex.join(argv))

    def say(text: str) -> None:
        print(text, flush=True)

    try:
        if args.study == "paradigms":
            return paradigms(args, command, say)
        if args.pages_only:
            page, readme = default_paths(args)
            return rebuild_pages(IndiPageOptions(out=args.out, page=page, readme=readme), command, args.runs_csv,
                                 say)
        return fly(args, command, say)
    except BlockError as err:
        print(f"study.py: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
