"""The paradigms study (issue 19), flown: every cell of ``ea_analysis.paradigm_cells`` with every seed.

:func:`plan_jobs` lists the flights (each (filter, law, setting, seed) flies its baseline once; each awareness
kind its EA flight), :func:`run_study` flies them on the ROS-free loop (resumably, ``ea_experiments.
sweep_runner``), re-flies ``graph_check`` of them through the node graph and compares the scores field by
field, writes ``runs.csv`` and hands the rows to :func:`ea_analysis.paradigm_page.write_outputs`. ROS-free
except the graph check.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ea_analysis.paradigm_cells import PRESET, ParadigmCell, default_cells
from ea_analysis.paradigm_page import PageOptions, write_outputs
from ea_analysis.rebuild import Printer
from ea_analysis.run_rows import write_csv
from ea_analysis.sweep_tables import GraphCheck

from ea_experiments.indi_study import completed, expected_wall_s, measured_steps_per_s
from ea_experiments.sweep import Job
from ea_experiments.sweep_runner import LocalRunner, default_workers, execute, graph_check

ASSUMED_STEPS_PER_S = 6_000.0
"""Core flight speed of one worker before any flight of the study is timed (the unscented filter is the slowest)."""


def plan_jobs(cells: Sequence[ParadigmCell], seeds: Sequence[int]) -> list[Job]:
    """Every flight of the cells: one baseline per (filter, law, setting, seed), one EA flight per cell and seed;
    longest first (better packing on parallel workers)."""
    jobs: dict[str, Job] = {}
    for cell in cells:
        duration = cell.cycles * cell.period_s
        for seed in seeds:
            for mode, label, overrides in (("baseline", cell.baseline_label, cell.overrides(False)),
                                           ("ea", cell.label, cell.overrides(True))):
                job = Job(PRESET, "lemniscate", cell.period_s, mode, seed, duration, overrides, label)
                jobs.setdefault(job.name, job)
    return sorted(jobs.values(), key=lambda j: (-j.duration_s, j.name))


def graph_sample(jobs: Sequence[Job], count: int) -> list[Job]:
    """``count`` of the shortest flights for the graph check, one per filter and law first (deterministic)."""
    candidates = sorted(jobs, key=lambda j: (j.duration_s, j.name))
    chosen: list[Job] = []
    seen: set[str] = set()
    for job in candidates:
        key = job.label.split("_T")[0]  # filter and law
        if len(chosen) < count and key not in seen:
            chosen.append(job)
            seen.add(key)
    chosen += [j for j in candidates if j not in chosen][: max(0, count - len(chosen))]
    return chosen


@dataclass(frozen=True)
class StudyOptions:
    """What to fly and where (the flags of ``scripts/study.py --study paradigms``)."""

    out: Path
    page: Path
    seeds: int = 20
    cells: tuple[ParadigmCell, ...] = field(default_factory=default_cells)
    workers: int = field(default_factory=default_workers)
    graph_check: int = 3
    domain_id: int = 118
    rescore: bool = False
    dry_run: bool = False

    def jobs(self) -> list[Job]:
        """Every flight of the study."""
        return plan_jobs(self.cells, list(range(self.seeds)))


def run_study(options: StudyOptions, command: str, say: Printer = print) -> int:
    """Fly (or resume) every flight, check a sample through the graph, write runs.csv and the page; exit code."""
    if options.seeds < 3:
        raise ValueError(f"seeds = {options.seeds}: the paired bootstrap intervals need at least 3 seeds")
    jobs = options.jobs()
    done = completed(jobs, options.out)
    rate = measured_steps_per_s(done) or ASSUMED_STEPS_PER_S
    todo = [j for j in jobs if j.name not in {r["name"] for r in done}]
    eta = expected_wall_s(todo, options.workers, rate)
    say(f"paradigms: {len(options.cells)} cells, {len(jobs)} flights ({len(done)} already complete), "
        f"{sum(j.duration_s for j in jobs):.0f} s simulated, {options.workers} local worker(s); ETA {eta:.0f} s "
        f"({eta / 60:.1f} min) at {rate:.0f} steps/s per worker")
    if options.dry_run:
        return 0
    start = time.monotonic()

    def progress(count: int, total: int, eta_s: float, job: Job) -> None:
        remaining = f"{eta_s:.0f} s" if math.isfinite(eta_s) else "?"
        say(f"{count}/{total} flights, {time.monotonic() - start:.0f} s elapsed, {remaining} to go: {job.name}")

    rows = execute(jobs, options.out, LocalRunner(options.workers, options.domain_id), "core", options.rescore,
                   progress)
    rows.sort(key=lambda r: r["name"])
    flown_s = time.monotonic() - start
    checks: list[GraphCheck] = []
    if options.graph_check > 0:
        sample = graph_sample(jobs, options.graph_check)
        say(f"graph check: re-flying {len(sample)} flight(s) through the node graph: " + ", ".join(j.name
                                                                                                  for j in sample))
        checks = graph_check(sample, {r["name"]: r for r in rows}, options.out, options.domain_id, options.rescore)
        (options.out / "graph_check.json").write_text(json.dumps(checks, indent=1, default=str))
        for check in checks:
            state = "identical" if not check["differing"] else f"DIFFERENT in {check['differing']}"
            say(f"  {check['name']}: {check['fields_compared']} score fields compared, {state}")
    write_csv(rows, options.out / "runs.csv")
    invocation = {"runner": f"{options.workers} local worker(s)",
                  "wall time of this invocation [s]": f"{time.monotonic() - start:.0f} (flying and scoring "
                                                      f"{flown_s:.0f}; resumed runs cost nothing)"}
    write_outputs(PageOptions(out=options.out, page=options.page, cells=options.cells), command, rows, checks,
                  invocation)
    say(f"wrote {options.page}, {options.out / 'runs.csv'}, {options.out / 'cells.csv'} in "
        f"{time.monotonic() - start:.0f} s")
    failed = [c for c in checks if c["differing"]]
    if failed:
        say(f"paradigms: the graph check FAILED for {len(failed)} flight(s): see {options.out / 'graph_check.json'}")
        return 1
    return 0
