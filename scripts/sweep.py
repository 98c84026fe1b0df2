#!/usr/bin/env python3
"""Reproduce the paper's time-domain experiments (Table t:err_1, fig:EA_aware_1, fig:EA_2) with seeds and
confidence intervals; resumable; writes results/ and docs/results.md.

Default sweep: periods 46.3, 30, 20, 15, 10 s, one lemniscate cycle each; presets paper_text, paper_code,
paper_code_literal; both modes; 20 seeds; the awareness maneuver at 2, 5, 8 m/s. Flights run on the
ROS-free loop (bit-identical to the node graph, tested) in local worker processes; --graph-check N
re-flies N of them through the node graph and asserts every score field equal; --backend graph flies
everything through the graph; --scheduler ADDRESS runs the jobs on a Dask distributed cluster.
Re-running the same command resumes (complete runs are kept); --rescore scores every complete run again
from its recording; --pages-only flies nothing and rebuilds the page, its figures and the aggregate CSVs
from the committed per-run CSV (results/runs.csv). --study paper-length flies 10 cycles of T = 20 s and
10 s (paper_code_literal, paper_text) into results/paper_length and docs/paper_length.md.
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

from ea_analysis.prose import BlockError  # noqa: E402
from ea_analysis.rebuild import Printer  # noqa: E402
from ea_analysis.sweep_page import SweepPageOptions, rebuild_pages, study_page_options  # noqa: E402
from ea_flight.flight_config import preset_path  # noqa: E402
from ea_model.config import ConfigError  # noqa: E402


def floats(text: str) -> tuple[float, ...]:
    """'46.3,30' → (46.3, 30.0); empty items skipped."""
    return tuple(float(v) for v in text.split(",") if v.strip())


def names(text: str) -> tuple[str, ...]:
    """'a, b' → ('a', 'b'); empty items skipped."""
    return tuple(v.strip() for v in text.split(",") if v.strip())


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The command line (see --help)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--periods", default="46.3,30,20,15,10", help="lemniscate periods [s]")
    parser.add_argument("--presets", default="paper_text,paper_code,paper_code_literal")
    parser.add_argument("--modes", default="baseline,ea")
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 per configuration (default 20)")
    parser.add_argument("--cycles", type=float, default=1.0, help="lemniscate cycles per flight (default 1)")
    parser.add_argument("--awareness", default="2,5,8", help="lateral-step velocities [m/s] ('' = skip)")
    parser.add_argument("--awareness-duration", type=float, default=8.0, help="lateral-step flight length [s]")
    parser.add_argument("--backend", choices=("core", "graph"), default="core",
                        help="core: the ROS-free loop (default); graph: every flight through the node graph")
    parser.add_argument("--graph-check", type=int, default=2, metavar="N",
                        help="re-fly N core flights through the graph and compare their scores (default 2; 0 = off)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="local worker processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run the jobs on a Dask distributed cluster (e.g. tcp://host:8786); the cluster's "
                             "workers need the project installed and --out on a shared file system")
    parser.add_argument("--domain-base", type=int, default=70, help="first ROS_DOMAIN_ID of the graph flights")
    parser.add_argument("--study", choices=("paper-length",), default=None,
                        help="a named study instead of the default sweep")
    parser.add_argument("--out", type=Path, default=None, help="results directory (default results/ or the study's)")
    parser.add_argument("--page", type=Path, default=None, help="generated page (default docs/results.md)")
    parser.add_argument("--dry-run", action="store_true", help="list the jobs and the simulated time, fly nothing")
    parser.add_argument("--rescore", action="store_true",
                        help="score every complete run again from its recording; fly only what is missing")
    parser.add_argument("--readme", type=Path, default=None, metavar="PATH",
                        help="the README whose generated block of this page to rewrite (default: the repository's "
                             "README.md when the page is the default one, else none)")
    parser.add_argument("--pages-only", action="store_true",
                        help="fly nothing: rebuild the page, its figures and the aggregate CSVs from the per-run CSV "
                             "(<out>/runs.csv, or --runs-csv)")
    parser.add_argument("--runs-csv", type=Path, default=None, metavar="PATH",
                        help="with --pages-only: the per-run CSV to rebuild from (default <out>/runs.csv)")
    args = parser.parse_args(argv)
    if args.runs_csv is not None and not args.pages_only:
        parser.error("--runs-csv is read by --pages-only only")
    return args


def default_paths(args: argparse.Namespace) -> tuple[Path, Path, Path | None]:
    """(results directory, page, README) of the command line: the study's defaults unless given."""
    study = args.study or ""
    out = args.out or ROOT / "results" / ("paper_length" if study else "")
    page = args.page or ROOT / "docs" / ("paper_length.md" if study else "results.md")
    return out, page, args.readme or (ROOT / "README.md" if args.page is None else None)


def page_options(args: argparse.Namespace) -> SweepPageOptions:
    """The page's options of the command line (a named study's when --study is given)."""
    out, page, readme = default_paths(args)
    options = SweepPageOptions(out=out, page=page, periods=floats(args.periods), presets=names(args.presets),
                               modes=names(args.modes), awareness=floats(args.awareness), backend=args.backend,
                               readme=readme)
    return study_page_options(args.study, options) if args.study else options


def fly(args: argparse.Namespace, command: str, say: Printer) -> int:
    """Fly the sweep of the command line (ea_experiments.sweep_report.run_sweep); its exit code."""
    from ea_experiments.sweep_report import SweepOptions, run_sweep, study_options  # flies: not for --pages-only

    out, page, readme = default_paths(args)
    options = SweepOptions(
        out=out, page=page, periods=floats(args.periods), presets=names(args.presets), modes=names(args.modes),
        seeds=args.seeds, cycles=args.cycles, awareness=floats(args.awareness),
        awareness_duration_s=args.awareness_duration, backend=args.backend, workers=args.jobs,
        scheduler=args.scheduler, domain_base=args.domain_base, graph_check=args.graph_check, rescore=args.rescore,
        dry_run=args.dry_run, readme=readme)
    return run_sweep(study_options(args.study, options) if args.study else options, command, say)


def main(argv: list[str]) -> int:
    """Fly the sweep, or (--pages-only) rebuild its page from the per-run CSV; the exit code."""
    args = parse_args(argv)
    options = page_options(args)
    try:
        for preset in options.presets:
            preset_path(preset)  # refuse an unknown preset before anything flies
    except ConfigError as err:
        print(f"sweep.py: {err}", file=sys.stderr)
        return 2
    command = "./scripts/sweep.py" + ("" if not argv else " " + shlex.join(argv))

    def say(text: str) -> None:
        print(text, flush=True)

    try:
        if args.pages_only:
            return rebuild_pages(options, command, args.runs_csv, say)
        return fly(args, command, say)
    except BlockError as err:
        print(f"sweep.py: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
