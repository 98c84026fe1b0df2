"""The flights docs/claims.md needs that no committed run has (issue 20), flown: their records are kept to compute
the per-step numbers (``ea_analysis.claims_record``) and to draw the figures of the paper's trajectories, errors,
inputs, load factor and tube.

:func:`plan_jobs` lists them (``ea_experiments.sweep.Job``; a job without a label and without overrides is a
flight of the committed sweep, re-flown deterministically from its row's parameters, and the page checks that its
score is the committed one):

* ``rate``: paper_text at T = 10 s with position fixes at 10, 5, 2 and 1 Hz (``sensors.position.rate_hz``), both
  modes, seeds 0..N−1: the separation test against the fix rate and dead reckoning between fixes (fig:update_ratio);
* ``effort``: paper_text at T = 30 s, both modes, seeds 0..N−1 (with T = 10 s of ``rate``: fig:comp_ctrl_1/2);
* ``figures``: seed 0 of every preset at T = 46.3, 30, 20, 15, 10 s, both modes (fig:lemni_1, fig:states_1,
  fig:lemni_sub, fig:comp_est_0/1/2);
* ``speeds``: paper_text baseline, seed 0, lemniscates at mean speeds 2, 5, 8 m/s (fig:inertial);
* ``hover``: a hover (a lateral step of 0 m/s) of every preset, both modes, seeds 0..N−1 for paper_text, seed 0
  for the others (det Σ̄ at hover, fig:EA_2).

:func:`run_claims` flies what is missing (resumable: ``ea_experiments.sweep_runner.run_job``, under
``<out>/runs/``), computes each flight's numbers from its record in the worker that flew it, writes
``flights.csv`` and ``fix_bins.csv``, draws the figures that need records and hands everything to
``ea_analysis.claims_page.write_outputs`` (the page, its other figures, ``verdicts.csv``). ROS-free (the flights
run the ROS-free loop); ``--pages-only`` is ``ea_analysis.claims_page.rebuild_page`` alone and flies nothing.
"""

from __future__ import annotations

import math
import multiprocessing
import time
from collections.abc import Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ea_analysis.claims_figures import record_figures
from ea_analysis.claims_fixes import yaw_excess_ratio
from ea_analysis.claims_page import ClaimsPageOptions, write_outputs
from ea_analysis.claims_record import record_numbers
from ea_analysis.rebuild import Printer
from ea_analysis.recording import load_recording
from ea_analysis.run_rows import write_csv
from ea_flight.flight_config import flight_config
from ea_flight.record import FlightRecord
from ea_reference.trajectories import lemniscate_period_for_speed

from ea_experiments.sweep import Job
from ea_experiments.sweep_runner import run_job

PRESETS = ("paper_text", "paper_code", "paper_code_literal")
MODES = ("baseline", "ea")
FIGURE_PERIODS = (46.3, 30.0, 20.0, 15.0, 10.0)
"""The periods of Table t:err_1 [s], flown at seed 0 of every preset for the figures."""
RATE_PERIOD_S = 10.0
FIX_RATES_HZ = (10.0, 5.0, 2.0, 1.0)
EFFORT_PERIOD_S = 30.0
INERTIAL_SPEEDS_MPS = (2.0, 5.0, 8.0)
HOVER_DURATION_S = 8.0
RATE_PARAMETER = "sensors.position.rate_hz"


def speed_period(speed: float, preset: str = "paper_text") -> float:
    """The lemniscate period [s] whose mean speed is ``speed`` at the preset's geometry, to the millisecond."""
    return round(lemniscate_period_for_speed(speed, flight_config(preset).reference.amplitude_xyz), 3)


def plan_jobs(seeds: int) -> list[Job]:
    """Every flight of the claims (see the module docstring), each once, longest first."""
    jobs: list[Job] = []
    for rate in FIX_RATES_HZ:
        for mode in MODES:
            for seed in range(seeds):
                if rate == 10.0:  # the committed sweep's own flight (the preset's rate)
                    jobs.append(Job("paper_text", "lemniscate", RATE_PERIOD_S, mode, seed, RATE_PERIOD_S))
                else:
                    jobs.append(Job("paper_text", "lemniscate", RATE_PERIOD_S, mode, seed, RATE_PERIOD_S,
                                    ((RATE_PARAMETER, rate),), f"fix{rate:g}hz"))
    jobs += [Job("paper_text", "lemniscate", EFFORT_PERIOD_S, mode, seed, EFFORT_PERIOD_S)
             for mode in MODES for seed in range(seeds)]
    jobs += [Job(preset, "lemniscate", period, mode, 0, period)
             for preset in PRESETS for period in FIGURE_PERIODS for mode in MODES]
    jobs += [Job("paper_text", "lemniscate", speed_period(speed), "baseline", 0, speed_period(speed), (),
                 f"speed{speed:g}") for speed in INERTIAL_SPEEDS_MPS]
    jobs += [Job(preset, "lateral_step", 0.0, mode, seed, HOVER_DURATION_S, (), "hover")
             for preset in PRESETS for mode in MODES for seed in range(seeds if preset == "paper_text" else 1)]
    unique = {job.name: job for job in jobs}
    return sorted(unique.values(), key=lambda j: (-j.duration_s, j.name))


FlightRow = dict[str, object]
"""A row of flights.csv: the flight's score and job columns (a ``RunRow``) and the claims' numbers."""


def fly_job(job: Job, out_root: str) -> tuple[FlightRow, list[FlightRow]]:
    """Fly (or read back) one job and compute its numbers from its record: (its row of flights.csv, its rows of
    fix_bins.csv)."""
    row = run_job(job, out_root)
    record = load_recording(Path(out_root) / "runs" / job.name)
    numbers, bins = record_numbers(record, flight_config(job.preset, job.parameters()))
    override = dict(job.overrides).get(RATE_PARAMETER)
    rate = float(override) if isinstance(override, int | float) else flight_config(job.preset).sensors.position.rate_hz
    out: FlightRow = {**row, **numbers, "rate_hz": rate}
    keys = {"name": job.name, "label": job.label, "preset": job.preset, "mode": job.mode, "seed": job.seed,
            "period_s": job.value, "rate_hz": rate}
    return out, [{**keys, **b} for b in bins]


class Records(Mapping[str, FlightRecord]):
    """The flights' records by name, read from ``<out>/runs/<name>`` when asked for (a few kept: they are large)."""

    def __init__(self, out: Path, names: list[str]) -> None:
        self.out, self.names = out, names
        self._load = lru_cache(maxsize=4)(lambda name: load_recording(self.out / "runs" / name))

    def __getitem__(self, name: str) -> FlightRecord:
        if name not in self.names:
            raise KeyError(name)
        record: FlightRecord = self._load(name)
        return record

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)


def add_yaw_excess(rows: list[FlightRow], records: Mapping[str, FlightRecord]) -> None:
    """Each fix-rate flight's ``fix_yaw_excess_ratio`` against the flight of the same mode and seed at the preset's
    10 Hz (``ea_analysis.claims_fixes.yaw_excess_ratio``; 1 for those flights themselves, NaN for the others)."""
    by_name = {str(r["name"]): r for r in rows}
    for row in rows:
        label = str(row.get("label") or "")
        reference = f"paper_text/lemniscate/T{RATE_PERIOD_S:g}/{row['mode']}/seed{row['seed']}"
        if label.startswith("fix") and reference in by_name:
            job_rate = float(str(row["rate_hz"]))
            config = flight_config("paper_text", {RATE_PARAMETER: job_rate})
            row["fix_yaw_excess_ratio"] = yaw_excess_ratio(records[str(row["name"])], config, records[reference])
        elif str(row["name"]) == reference:  # a flight at the preset's 10 Hz is its own reference
            row["fix_yaw_excess_ratio"] = 1.0
        else:
            row["fix_yaw_excess_ratio"] = math.nan


@dataclass(frozen=True)
class ClaimsOptions:
    """What ``scripts/claims.py`` flies and where: ``seeds`` per point, ``workers`` processes, the page's options."""

    page: ClaimsPageOptions
    seeds: int = 5
    workers: int = 2
    dry_run: bool = False


def run_claims(options: ClaimsOptions, command: str, say: Printer = print) -> int:
    """Fly the claims' flights (resuming), write their CSVs and figures and the page; the exit code."""
    jobs = plan_jobs(options.seeds)
    out = options.page.out
    complete = sum(1 for j in jobs if (out / "runs" / j.name / "score.json").is_file())
    simulated = sum(j.duration_s for j in jobs)
    say(f"claims: {len(jobs)} flights, {simulated:.0f} s simulated ({complete} already complete), "
        f"{options.workers} worker(s)")
    if options.dry_run:
        return 0
    start = time.monotonic()
    rows: list[FlightRow] = []
    bins: list[FlightRow] = []
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(1, options.workers), mp_context=context) as pool:
        for done, (row, flight_bins) in enumerate(pool.map(fly_job, jobs, [str(out)] * len(jobs)), start=1):
            rows.append(row)
            bins += flight_bins
            if done % 10 == 0 or done == len(jobs):
                say(f"claims: {done}/{len(jobs)} flights ({time.monotonic() - start:.0f} s)")
    rows.sort(key=lambda r: str(r["name"]))
    records = Records(out, [str(r["name"]) for r in rows])
    add_yaw_excess(rows, records)
    write_csv(rows, out / "flights.csv")
    write_csv(bins, out / "fix_bins.csv")
    figures = record_figures(records, rows, options.page.figure_dir)
    wall = time.monotonic() - start
    invocation = {"runner": f"{options.workers} local worker(s)",
                  "wall time of this invocation [s]": f"{wall:.0f}"}
    page = write_outputs(options.page, command, rows, bins, invocation, figures)
    say(f"claims: wrote {page}, {out / 'flights.csv'}, {out / 'fix_bins.csv'} ({wall:.0f} s)")
    return 0

