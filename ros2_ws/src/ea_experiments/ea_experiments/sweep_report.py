"""A whole sweep, end to end: plan, fly (resumably), check a sample against the graph, then the page from the rows.

``scripts/sweep.py`` parses its flags into :class:`SweepOptions` and calls :func:`run_sweep`. Outputs:
``<out>/runs/<job>/`` (recordings and score.json), ``<out>/runs.csv`` (one row per flight),
``<out>/graph_check.json``, and then everything :func:`ea_analysis.sweep_page.write_outputs` derives from
the rows (the aggregate CSVs, summary.json, the page with its figures, the README block). The
``--pages-only`` rebuild is ``ea_analysis.sweep_page.rebuild_pages`` alone: it flies nothing and imports
nothing that flies.

Studies (their own option, not part of the default sweep, :data:`ea_analysis.sweep_page.SWEEP_STUDIES`):
``paper-length`` flies 10 cycles of T = 20 s and 10 s for paper_code_literal and paper_text, into
``results/paper_length`` and ``docs/paper_length.md``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from ea_analysis.prose import check_block
from ea_analysis.rebuild import Printer
from ea_analysis.run_rows import write_csv
from ea_analysis.sweep_page import (
    AWARENESS_VELOCITIES,
    DEFAULT_PRESETS,
    DEFAULT_SUMMARY,
    DEFAULT_TITLE,
    PAPER_PERIODS,
    SWEEP_MODES,
    SweepPageOptions,
    named_sweep,
    write_outputs,
)
from ea_analysis.sweep_tables import GraphCheck

from ea_experiments.sweep import Job, plan
from ea_experiments.sweep_runner import (
    DaskRunner,
    LocalRunner,
    Runner,
    default_workers,
    execute,
    graph_check,
    graph_check_sample,
)

DEFAULT_SEEDS = 20


@dataclass(frozen=True)
class SweepOptions:
    """What to fly and where (the flags of scripts/sweep.py)."""

    out: Path
    page: Path
    periods: tuple[float, ...] = PAPER_PERIODS
    presets: tuple[str, ...] = DEFAULT_PRESETS
    modes: tuple[str, ...] = SWEEP_MODES
    seeds: int = DEFAULT_SEEDS
    cycles: float = 1.0
    awareness: tuple[float, ...] = AWARENESS_VELOCITIES
    awareness_duration_s: float = 8.0
    backend: str = "core"
    workers: int = field(default_factory=default_workers)
    scheduler: str | None = None
    domain_base: int = 70
    graph_check: int = 2
    rescore: bool = False
    dry_run: bool = False
    study: str = ""
    title: str = DEFAULT_TITLE
    summary: str = DEFAULT_SUMMARY  # what the README's block calls the page
    readme: Path | None = None  # the README whose generated block of this page to rewrite (None: leave it)

    def jobs(self) -> list[Job]:
        """Every flight of the sweep."""
        return plan(self.presets, self.periods, self.modes, list(range(self.seeds)), self.cycles, self.awareness,
                    self.awareness_duration_s)

    def page_options(self) -> SweepPageOptions:
        """The options of the page made from the flights' rows."""
        return SweepPageOptions(out=self.out, page=self.page, periods=self.periods, presets=self.presets,
                                modes=self.modes, awareness=self.awareness, backend=self.backend, study=self.study,
                                title=self.title, summary=self.summary, readme=self.readme)


def study_options(study: str, base: SweepOptions) -> SweepOptions:
    """The options of a named study, built on ``base`` (output dir, page, workers, seeds ...)."""
    named = named_sweep(study)
    return replace(base, periods=named.periods, presets=named.presets, cycles=named.cycles, awareness=named.awareness,
                   study=study, title=named.title, summary=named.summary)


def runner_for(options: SweepOptions) -> Runner:
    """Local worker processes, or the Dask cluster at ``options.scheduler``."""
    if options.scheduler:
        return DaskRunner(options.scheduler)
    return LocalRunner(options.workers, options.domain_base)


def run_sweep(options: SweepOptions, command: str, say: Printer = print) -> int:
    """Fly (or resume) every job, check a sample through the graph, write the tables and the page; exit code."""
    jobs = options.jobs()
    simulated = sum(j.duration_s for j in jobs)
    where = f"Dask scheduler {options.scheduler}" if options.scheduler else f"{options.workers} local worker(s)"
    say(f"sweep: {len(jobs)} flights, {simulated:.0f} s simulated, backend {options.backend}, {where}")
    if options.dry_run:
        for job in jobs:
            say(f"  {job.name}  {job.duration_s:g} s")
        return 0
    if options.readme is not None:
        check_block(options.readme, options.page.stem)
    start = time.monotonic()

    def progress(done: int, total: int, eta_s: float, job: Job) -> None:
        width = 30
        filled = round(width * done / total)
        eta = f"{eta_s:6.0f} s" if math.isfinite(eta_s) else "     - "
        say(f"[{'#' * filled}{'.' * (width - filled)}] {done}/{total}  elapsed {time.monotonic() - start:6.0f} s  "
            f"ETA {eta}  {job.name}")

    rows = execute(jobs, options.out, runner_for(options), options.backend, options.rescore, progress)
    rows.sort(key=lambda r: r["name"])
    flown_s = time.monotonic() - start
    checks: list[GraphCheck] = []
    if options.backend == "core" and options.graph_check > 0:
        sample = graph_check_sample(jobs, options.graph_check)
        say(f"graph check: re-flying {len(sample)} job(s) through the node graph: "
            + ", ".join(j.name for j in sample))
        checks = graph_check(sample, {r["name"]: r for r in rows}, options.out, options.domain_base + 20,
                             options.rescore)
        (options.out / "graph_check.json").write_text(json.dumps(checks, indent=1, default=str))
        for check in checks:
            state = "identical" if not check["differing"] else f"DIFFERENT in {check['differing']}"
            say(f"  {check['name']}: {check['fields_compared']} score fields compared, {state}")
    write_csv(rows, options.out / "runs.csv")
    invocation = {"runner": where,
                  "wall time of this invocation [s]": f"{time.monotonic() - start:.0f} (flying and scoring "
                                                      f"{flown_s:.0f}; resumed runs cost nothing)"}
    write_outputs(options.page_options(), command, rows, checks, invocation, options.out / "runs.csv")
    say(f"wrote {options.page}, {options.out / 'runs.csv'}, {options.out / 'aggregate.csv'}")
    failed = [c for c in checks if c["differing"]]
    if failed:
        say(f"sweep: the graph check FAILED for {len(failed)} flight(s): see {options.out / 'graph_check.json'}")
        return 1
    return 0
