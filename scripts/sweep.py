#!/usr/bin/env python3
"""Reproduce the paper's time-domain experiments through the real node graph (Table t:err_1,
fig:EA_aware_1, fig:EA_2), with seeds and confidence intervals; resumable; writes results/ and
docs/results.md.

Every flight is `scripts/run.py` (five processes, lockstep, MCAP bag) on its own ROS domain; jobs
run in parallel (--jobs). Re-running the same command resumes: complete runs (with score.json) are
kept, incomplete ones are flown again.

Default sweep (sized to finish within an hour on a 2-core machine; see docs/results.md for the
statistical power this buys): periods 46.3, 30, 20, 15, 10 s; both modes; presets paper_text and
paper_code; 5 seeds; a quarter cycle per flight (--full: 10 cycles, as the paper);
awareness maneuver at 2, 5, 8 m/s.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _env import ROOT, ensure_environment

ensure_environment()

# Sized from measured throughput on this 2-core machine: 5 seeds x a quarter cycle of each period,
# both presets and modes, plus the awareness flights = 112 flights, 702 s simulated. Measured
# (2026-12-12, f62fd07): flying took 56 min of wall with 2 jobs; scoring, now topic-filtered and in
# its own processes, 4.6 min for all 112 bags (--rescore). The old in-thread scorer made it 76 min.
DEFAULT_SEEDS = 5
DEFAULT_CYCLES = 0.25


def parse_args(argv: list[str]) -> argparse.Namespace:
    import os

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--periods", default="46.3,30,20,15,10", help="lemniscate periods [s]")
    parser.add_argument("--presets", default="paper_text,paper_code")
    parser.add_argument("--modes", default="baseline,ea")
    parser.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, help="seeds 0..N-1 per configuration")
    parser.add_argument("--cycles", type=float, default=DEFAULT_CYCLES, help="lemniscate cycles per flight")
    parser.add_argument("--full", action="store_true", help="10 cycles per flight, as the paper averages")
    parser.add_argument("--awareness", default="2,5,8", help="lateral-step velocities [m/s] ('' = skip)")
    parser.add_argument("--awareness-duration", type=float, default=8.0, help="lateral-step flight length [s]")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="parallel flights")
    parser.add_argument("--domain-base", type=int, default=70, help="first ROS_DOMAIN_ID (one per job slot)")
    parser.add_argument("--out", type=Path, default=ROOT / "results", help="results directory")
    parser.add_argument("--page", type=Path, default=ROOT / "docs" / "results.md", help="generated page")
    parser.add_argument("--dry-run", action="store_true", help="list the jobs and the simulated time, fly nothing")
    parser.add_argument("--rescore", action="store_true",
                        help="score every complete run again from its bag (after a scoring change); fly only "
                             "what is missing")
    return parser.parse_args(argv)


def floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def main(argv: list[str]) -> int:
    import numpy as np
    from ea_bringup import sweep
    from ea_bringup.graph_record import record_from_bag
    from ea_bringup.loop_config import flight_config
    from ea_bringup.results_page import (
        awareness_figures,
        maneuver_demand,
        nees_per_run_figure,
        rmse_vs_speed_figure,
        write_page,
    )

    args = parse_args(argv)
    cycles = 10.0 if args.full else args.cycles
    presets = [p for p in args.presets.split(",") if p]
    modes = [m for m in args.modes.split(",") if m]
    for preset in presets:
        flight_config(preset)  # refuse an unknown preset before anything flies
    jobs = sweep.plan(presets, floats(args.periods), modes, list(range(args.seeds)), cycles,
                      floats(args.awareness), args.awareness_duration)
    simulated = sum(j.duration_s for j in jobs)
    print(f"sweep: {len(jobs)} flights, {simulated:.0f} s simulated, {args.jobs} parallel jobs", flush=True)
    if args.dry_run:
        for job in jobs:
            print(f"  {job.name}  {job.duration_s:g} s")
        return 0

    start = time.monotonic()

    def progress(done: int, total: int, eta_s: float, job: sweep.Job) -> None:
        width = 30
        filled = round(width * done / total)
        print(f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total}  elapsed {time.monotonic() - start:6.0f} s"
              f"  ETA {eta_s:6.0f} s  {job.name}", flush=True)

    rows = sweep.execute(jobs, args.out, args.jobs, args.domain_base, progress, args.rescore)
    rows.sort(key=lambda r: r["name"])
    sweep.write_csv(rows, args.out / "runs.csv")
    aggregates = sweep.aggregate(rows)
    sweep.write_csv(aggregates, args.out / "aggregate.csv")
    nees = sweep.nees_table(rows)
    sweep.write_csv(nees, args.out / "nees.csv")

    figure_dir = args.page.parent / "figures" / "results"
    figures: dict = {"rmse": rmse_vs_speed_figure(aggregates, figure_dir / "rmse_vs_speed.png"),
                     "nees": nees_per_run_figure(rows, figure_dir / "nees_per_run.png")}
    awareness, demands = {}, {}
    for row in rows:
        if row["reference"] == "lateral_step":
            run_dir = args.out / "runs" / row["name"]
            key = (row["preset"], row["value"], row["mode"])
            config = flight_config(str(run_dir / "params.yaml"))
            awareness[key] = record_from_bag(run_dir / "bag", config)
            demands[key] = maneuver_demand(config, row["planned_duration_s"])
    if awareness:
        figures["awareness"] = awareness_figures(awareness, figure_dir)
        figures["awareness_rows"] = [
            {**row, **demands[key], "det_drop": float(1.0 - np.nanmin(awareness[key].det_correlation))}
            for row in rows if row["reference"] == "lateral_step"
            for key in [(row["preset"], row["value"], row["mode"])]]
    command = "./scripts/sweep.py" + ("" if not argv else " " + shlex.join(argv))
    settings = {
        "periods [s]": args.periods, "presets": args.presets, "modes": args.modes, "seeds": args.seeds,
        "cycles per flight": cycles, "awareness velocities [m/s]": args.awareness or "none",
        "flights": len(jobs), "simulated time [s]": f"{simulated:.0f}",
        "wall time of this invocation [s]": f"{time.monotonic() - start:.0f} (resumed runs cost nothing)",
        "parallel jobs": args.jobs,
        "flights flown at git revision(s)": ", ".join(sorted({str(r.get("git_revision", "unrecorded")) for r in rows})),
    }
    write_page(command, args.page, aggregates, nees, settings, figures)
    (args.out / "summary.json").write_text(json.dumps({"settings": settings, "aggregate": aggregates}, indent=2,
                                                      default=float))
    print(f"wrote {args.page}, {args.out / 'runs.csv'}, {args.out / 'aggregate.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
