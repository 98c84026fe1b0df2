"""The INDI study (issue 13), flown: every cell of ``ea_analysis.indi_cells`` in both modes with every seed.

:func:`plan_jobs` lists the flights of the cells (``ea_experiments.sweep.Job``, run resumably by
``ea_experiments.sweep_runner``), :func:`run_study` is the whole study for ``scripts/study.py``: it prints
the flight count and an ETA (:func:`expected_wall_s`, from the flights already timed when there are any),
keeps the committed ``runs.csv`` rows of flights whose recordings are absent (:func:`committed_rows`; not with
``rescore``), flies what is missing, writes ``runs.csv`` and hands the rows to
:func:`ea_analysis.indi_page.write_study_outputs` (cells.csv, vs_model.csv, summary.json, figures, the page,
the README block). The ``--pages-only`` rebuild is ``ea_analysis.indi_page.rebuild_pages`` alone: it flies
nothing and imports nothing that flies. ROS-free (the flights run the ROS-free loop).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

from ea_analysis.indi_cells import MODES, Cell, default_cells
from ea_analysis.indi_page import IndiPageOptions, write_study_outputs
from ea_analysis.prose import check_block
from ea_analysis.rebuild import Printer
from ea_analysis.run_rows import RunRow, read_runs_csv, write_csv
from ea_flight.flight_config import flight_config

from ea_experiments.sweep import Job, plan
from ea_experiments.sweep_runner import DaskRunner, LocalRunner, Runner, default_workers, execute

ASSUMED_STEPS_PER_S = 17_000.0
"""Core flight speed of one worker process when no complete run of the study has been timed yet."""
OVERHEAD_PER_FLIGHT_S = 0.5
"""Per-flight cost beside the simulation (configuration, saving the record, scoring), measured ≈ 0.4 s."""


def plan_jobs(cells: Sequence[Cell], seeds: Sequence[int], cycles: float = 1.0) -> list[Job]:
    """Every flight of the cells (both modes, every seed, ``cycles`` lemniscate cycles), longest first."""
    jobs = [job for cell in cells
            for job in plan([cell.preset], [cell.period_s], MODES, seeds, cycles, overrides=cell.overrides,
                            label=cell.label)]
    return sorted(jobs, key=lambda j: (-j.duration_s, j.name))


# ------------------------------------------------------------------------------------ estimates


@cache
def physics_step_s(preset: str) -> float:
    """The physics step of a preset [s]."""
    return flight_config(preset).settings.dt


def expected_wall_s(jobs: Sequence[Job], workers: int, steps_per_s: float = ASSUMED_STEPS_PER_S) -> float:
    """Wall time of flying ``jobs`` on ``workers`` processes at ``steps_per_s`` each (dt from each preset)."""
    steps = sum(job.duration_s / physics_step_s(job.preset) for job in jobs)
    return (steps / steps_per_s + OVERHEAD_PER_FLIGHT_S * len(jobs)) / max(1, workers)


def completed(jobs: Sequence[Job], out: Path) -> list[RunRow]:
    """Rows of the jobs already complete under ``out`` (score.json for the planned duration)."""
    rows = []
    for job in jobs:
        path = out / "runs" / job.name / "score.json"
        if path.is_file():
            row: RunRow = json.loads(path.read_text())
            if math.isclose(row.get("planned_duration_s", -1.0), job.duration_s, rel_tol=1e-9, abs_tol=1e-6):
                rows.append(row)
    return rows


def committed_rows(jobs: Sequence[Job], out: Path) -> dict[str, RunRow]:
    """Rows of ``out/runs.csv`` (the committed per-run CSV) for the jobs whose run directory holds no score: the
    recordings are not committed, so on a fresh clone these rows are what is known of those flights. Each row
    names the git revision it was flown at; the page lists the revisions."""
    runs_csv = out / "runs.csv"
    if not runs_csv.is_file():
        return {}
    planned = {job.name: job for job in jobs if not (out / "runs" / job.name / "score.json").is_file()}
    return {str(row["name"]): row for row in read_runs_csv(runs_csv)
            if (job := planned.get(str(row["name"]))) is not None
            and math.isclose(float(row.get("planned_duration_s", -1.0)), job.duration_s, rel_tol=1e-9,
                             abs_tol=1e-6)}


def measured_steps_per_s(rows: Sequence[RunRow]) -> float | None:
    """Simulated steps per wall second of one worker over timed runs (None without any)."""
    timed = [(r, wall) for r in rows if (wall := r.get("wall_s"))]
    wall_s = sum(wall for _, wall in timed)
    if not timed or wall_s <= 0:
        return None
    return sum(float(r["duration_s"]) / physics_step_s(r["preset"]) for r, _ in timed) / wall_s


# ------------------------------------------------------------------------------------ the whole study


@dataclass(frozen=True)
class StudyOptions:
    """What to fly and where (the flags of scripts/study.py)."""

    out: Path
    page: Path
    seeds: int = 20
    cycles: float = 1.0
    cells: tuple[Cell, ...] = field(default_factory=default_cells)
    workers: int = field(default_factory=default_workers)
    scheduler: str | None = None
    rescore: bool = False
    dry_run: bool = False
    readme: Path | None = None  # the README whose generated block of this page to rewrite (None: leave it)

    def jobs(self) -> list[Job]:
        """Every flight of the study."""
        return plan_jobs(self.cells, list(range(self.seeds)), self.cycles)

    def page_options(self) -> IndiPageOptions:
        """The options of the page made from the flights' rows."""
        return IndiPageOptions(out=self.out, page=self.page, cells=self.cells, readme=self.readme)


def runner_for(options: StudyOptions) -> Runner:
    """The Dask cluster at ``options.scheduler``, else local worker processes."""
    return DaskRunner(options.scheduler) if options.scheduler else LocalRunner(options.workers)


def run_study(options: StudyOptions, command: str, say: Printer = print) -> int:
    """Fly (or resume) every flight, aggregate, write CSVs, figures and the page; the exit code."""
    if options.seeds < 2:
        raise ValueError(f"seeds = {options.seeds}: paired intervals need at least 2 seeds")
    jobs = options.jobs()
    where = f"Dask scheduler {options.scheduler}" if options.scheduler else f"{options.workers} local worker(s)"
    kept = {} if options.rescore else committed_rows(jobs, options.out)
    jobs = [job for job in jobs if job.name not in kept]
    done = completed(jobs, options.out)
    measured = measured_steps_per_s(done)
    rate = measured or ASSUMED_STEPS_PER_S
    done_names = {r["name"] for r in done}
    todo = [j for j in jobs if j.name not in done_names]
    eta = expected_wall_s(todo, 1 if options.scheduler else options.workers, rate)
    say(f"study: {len(options.cells)} cells, {len(jobs) + len(kept)} flights ({len(done)} already complete"
        + (f", {len(kept)} kept from {options.out / 'runs.csv'} without recordings" if kept else "") + "), "
        f"{sum(j.duration_s for j in jobs):.0f} s to simulate, {where}; ETA {eta:.0f} s ({eta / 60:.1f} min) at "
        f"{rate:.0f} steps/s per worker ({'measured on the complete runs' if measured else 'assumed'}) + "
        f"{OVERHEAD_PER_FLIGHT_S:g} s per flight" + (", one worker's worth (cluster size unknown)"
                                                    if options.scheduler else ""))
    if options.dry_run:
        return 0
    if options.readme is not None:
        check_block(options.readme, options.page.stem)
    start = time.monotonic()

    def progress(count: int, total: int, eta_s: float, job: Job) -> None:
        remaining = f"{eta_s:.0f} s" if math.isfinite(eta_s) else "?"
        say(f"{count}/{total} flights, {time.monotonic() - start:.0f} s elapsed, {remaining} to go: {job.name}")

    rows = [*execute(jobs, options.out, runner_for(options), "core", options.rescore, progress), *kept.values()]
    rows.sort(key=lambda r: r["name"])
    wall_s = time.monotonic() - start
    write_csv(rows, options.out / "runs.csv")
    invocation = {"runner": where, "wall time of this invocation [s]": f"{wall_s:.0f} (resumed runs cost nothing)"}
    write_study_outputs(options.page_options(), command, rows, invocation)
    say(f"wrote {options.page}, {options.out / 'cells.csv'}, {options.out / 'vs_model.csv'} in {wall_s:.0f} s")
    return 0
