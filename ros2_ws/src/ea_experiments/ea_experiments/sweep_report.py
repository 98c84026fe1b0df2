"""A whole sweep, end to end: plan, fly (resumably), check a sample against the graph, aggregate, write the page.

``scripts/sweep.py`` parses its flags into :class:`SweepOptions` and calls :func:`run_sweep`. Outputs:
``<out>/runs/<job>/`` (recordings and score.json), ``<out>/runs.csv`` (one row per flight),
``<out>/aggregate.csv`` (per preset and period), ``<out>/nees.csv``, ``<out>/awareness.csv`` (per
preset, lateral-step velocity and mode), ``<out>/graph_check.json``, ``<out>/summary.json``, the
generated page (``docs/results.md`` by default) with its figures and, with ``readme``, the page's
generated block of the README (:mod:`ea_analysis.prose`). The page is stamped with the exact command
and the git revision; the revisions the flights were flown at are listed on it.

Everything after the flying is a function of the rows (:func:`write_outputs`), so
:func:`rebuild_pages` (``--pages-only``) rebuilds the page, its figures, the aggregate CSVs and the
README block from a committed ``runs.csv`` alone, flying nothing; only the awareness figures (time
series of seed 0) need the recordings, and are kept as drawn when those are absent. Every table
counts, per cell, the flights that stopped early (they stay in the means).

Studies (their own option, not part of the default sweep): ``paper-length`` flies 10 cycles of
T = 20 s and 10 s for paper_code_literal and paper_text, into ``results/paper_length`` and
``docs/paper_length.md``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ea_experiments.sweep import (
    AWARENESS_VELOCITIES,
    PAPER_PERIODS,
    Job,
    aggregate,
    job_of,
    nees_table,
    plan,
    read_csv,
    write_csv,
)
from ea_experiments.sweep_runner import (
    DaskRunner,
    LocalRunner,
    Runner,
    default_workers,
    execute,
    graph_check,
    graph_check_sample,
)

DEFAULT_PRESETS = ("paper_text", "paper_code", "paper_code_literal")
DEFAULT_SEEDS = 20

Printer = Callable[[str], None]


@dataclass(frozen=True)
class SweepOptions:
    """What to fly and where (the flags of scripts/sweep.py)."""

    out: Path
    page: Path
    periods: tuple[float, ...] = PAPER_PERIODS
    presets: tuple[str, ...] = DEFAULT_PRESETS
    modes: tuple[str, ...] = ("baseline", "ea")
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
    title: str = "Time-domain results: baseline INDI vs EA-INDI"
    summary: str = "Table t:err_1 and the awareness maneuver"  # what the README's block calls the page
    readme: Path | None = None  # the README whose generated block of this page to rewrite (None: leave it)

    def jobs(self) -> list[Job]:
        """Every flight of the sweep."""
        return plan(self.presets, self.periods, self.modes, list(range(self.seeds)), self.cycles, self.awareness,
                    self.awareness_duration_s)


def study_options(study: str, base: SweepOptions) -> SweepOptions:
    """The options of a named study, built on ``base`` (output dir, page, workers, seeds ...)."""
    if study == "paper-length":
        return SweepOptions(**{**asdict(base), "periods": (20.0, 10.0), "presets": ("paper_code_literal", "paper_text"),
                               "cycles": 10.0, "awareness": (), "study": study,
                               "title": "Paper-length study: 10 cycles of T = 20 s and 10 s",
                               "summary": "Table t:err_1 over the paper's flight length"})
    raise ValueError(f"unknown study {study!r}; known: paper-length")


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
        from ea_analysis.prose import check_block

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
    checks: list[dict[str, Any]] = []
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
    write_outputs(options, command, rows, checks, invocation, options.out / "runs.csv")
    say(f"wrote {options.page}, {options.out / 'runs.csv'}, {options.out / 'aggregate.csv'}")
    failed = [c for c in checks if c["differing"]]
    if failed:
        say(f"sweep: the graph check FAILED for {len(failed)} flight(s): see {options.out / 'graph_check.json'}")
        return 1
    return 0


#: Settings of the page that describe the invocation that flew (or rescored) the runs, not the runs themselves:
#: a pages-only rebuild takes them from that invocation's summary.json.
INVOCATION_SETTINGS = ("runner", "wall time of this invocation [s]")

REBUILT_SETTING = "pages rebuilt from"
"""The setting a pages-only rebuild adds: which per-run CSV the page was rebuilt from, flying nothing."""


def shown_path(path: Path) -> str:
    """``path`` as a page names it: relative to the working directory when under it (the repository's root, for
    the committed pages), else as it is."""
    with contextlib.suppress(ValueError):
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    return str(path)


def rebuilt_note(source: Path, runs: int) -> str:
    """The value of :data:`REBUILT_SETTING`."""
    return (f"{shown_path(source)} ({runs} runs), flying nothing; runner and wall time above are those of the "
            "invocation that flew or rescored the runs")


def ordered(values: Iterable[Any], preferred: Sequence[Any]) -> list[Any]:
    """The distinct ``values`` in the order of ``preferred`` (the sweep's options), any others after, sorted."""
    present = set(values)
    return [v for v in preferred if v in present] + sorted(present - set(preferred))


def flown_settings(options: SweepOptions, rows: Sequence[Mapping[str, Any]], checks: Sequence[Mapping[str, Any]],
                   invocation: Mapping[str, str]) -> dict[str, Any]:
    """'What was flown', from the rows themselves (the options only order the lists), the graph check and the
    facts of the invocation that flew them (:data:`INVOCATION_SETTINGS`, and :data:`REBUILT_SETTING` when the
    page is rebuilt from a CSV)."""
    lemniscate = [r for r in rows if r["reference"] == "lemniscate"]
    steps = [r for r in rows if r["reference"] == "lateral_step"]
    cycles = sorted({round(float(r["planned_duration_s"]) / float(r["value"]), 9) for r in lemniscate})
    backend = ", ".join(sorted({str(r.get("backend", options.backend)) for r in rows})) or options.backend
    return {
        "periods [s]": ", ".join(f"{p:g}" for p in ordered((float(r["value"]) for r in lemniscate), options.periods)),
        "presets": ", ".join(ordered((r["preset"] for r in rows), options.presets)),
        "modes": ", ".join(ordered((r["mode"] for r in rows), options.modes)),
        "seeds": len({r["seed"] for r in rows}), "cycles per flight": ", ".join(f"{c:g}" for c in cycles) or "—",
        "awareness velocities [m/s]": ", ".join(f"{v:g}" for v in ordered((float(r["value"]) for r in steps),
                                                                          options.awareness)) or "none",
        "flights": len(rows), "simulated time [s]": f"{sum(float(r['planned_duration_s']) for r in rows):.0f}",
        "backend": backend + (f" (graph check: {len(checks)} flight(s) re-flown through the node graph, "
                              f"{sum(1 for c in checks if not c['differing'])} with identical scores)"
                              if checks else ""),
        **{key: invocation.get(key, "not recorded") for key in INVOCATION_SETTINGS},
        "flights flown at git revision(s)": ", ".join(sorted({str(r.get("git_revision", "unrecorded"))
                                                              for r in rows})),
        **({REBUILT_SETTING: invocation[REBUILT_SETTING]} if REBUILT_SETTING in invocation else {}),
    }


def write_outputs(options: SweepOptions, command: str, rows: Sequence[Mapping[str, Any]],
                  checks: Sequence[Mapping[str, Any]], invocation: Mapping[str, str], runs_csv: Path) -> Path:
    """Everything a sweep derives from its rows: aggregate.csv, nees.csv, awareness.csv (with lateral steps),
    summary.json under ``options.out``, the figures and the page. ``runs_csv``: the per-run CSV the page names;
    the recordings are under its directory's ``runs/`` (for the awareness figures, which plot time series;
    without them the figures already drawn are kept)."""
    import numpy as np

    aggregates = aggregate(rows)
    write_csv(aggregates, options.out / "aggregate.csv")
    nees = nees_table(rows)
    write_csv(nees, options.out / "nees.csv")
    steps = [r for r in rows if r["reference"] == "lateral_step"]
    awareness = _awareness_summary(awareness_outcomes(steps), np)
    if awareness:
        write_csv(awareness, options.out / "awareness.csv")
    settings = flown_settings(options, rows, checks, invocation)
    page = write_results(options, command, rows, aggregates, nees, awareness, settings, checks, runs_csv)
    (options.out / "summary.json").write_text(json.dumps({"settings": settings, "aggregate": aggregates,
                                                         "graph_check": checks}, indent=1, default=float))
    if options.readme is not None:
        from ea_analysis.prose import sweep_summary, write_block

        command = "./scripts/sweep.py" + (f" --study {options.study}" if options.study else "")
        link = os.path.relpath(options.page.resolve(), options.readme.resolve().parent)
        write_block(options.readme, options.page.stem,
                    sweep_summary(link, command, options.summary, rows, aggregates, checks, awareness))
    return page


def rebuild_source(what: str, source: Path, readme: Path | None, page: Path, say: Printer
                   ) -> tuple[Path, list[dict[str, Any]], dict[str, str]] | None:
    """For a --pages-only rebuild: (the per-run CSV, its rows by name, the settings of the invocation that flew
    them from the ``summary.json`` beside it plus the rebuild note); None (said why) when the CSV is missing.
    The README block of ``page`` is checked first when ``readme`` is given."""
    if not source.is_file():
        say(f"{what}: --pages-only needs the per-run CSV {source}, which does not exist (fly the {what} first)")
        return None
    if readme is not None:
        from ea_analysis.prose import check_block

        check_block(readme, page.stem)
    rows = sorted(read_csv(source), key=lambda r: r["name"])
    summary_path = source.parent / "summary.json"
    flown = json.loads(summary_path.read_text()).get("settings", {}) if summary_path.is_file() else {}
    invocation = {key: str(flown[key]) for key in INVOCATION_SETTINGS if key in flown}
    invocation[REBUILT_SETTING] = rebuilt_note(source, len(rows))
    return source, rows, invocation


def rebuild_pages(options: SweepOptions, command: str, runs_csv: Path | None = None, say: Printer = print) -> int:
    """The page, its figures and the aggregate CSVs again from a committed ``runs.csv`` (default
    ``<options.out>/runs.csv``), flying nothing. Beside it: ``graph_check.json`` (the graph check, kept) and
    ``summary.json`` (the facts of the invocation that flew the runs, :data:`INVOCATION_SETTINGS`)."""
    loaded = rebuild_source("sweep", runs_csv or options.out / "runs.csv", options.readme, options.page, say)
    if loaded is None:
        return 2
    source, rows, invocation = loaded
    checks_path = source.parent / "graph_check.json"
    checks = json.loads(checks_path.read_text()) if checks_path.is_file() else []
    options.out.mkdir(parents=True, exist_ok=True)
    write_outputs(options, command, rows, checks, invocation, source)
    say(f"rebuilt {options.page}, {options.out / 'aggregate.csv'}, {options.out / 'nees.csv'} from {source} "
        f"({len(rows)} runs), flying nothing")
    return 0


def write_results(options: SweepOptions, command: str, rows: Sequence[Mapping[str, Any]],
                  aggregates: Sequence[Mapping[str, Any]], nees: Sequence[Mapping[str, Any]],
                  awareness: Sequence[Mapping[str, Any]], settings: Mapping[str, Any],
                  checks: Sequence[Mapping[str, Any]], runs_csv: Path) -> Path:
    """Figures and the page from the rows of a finished sweep (``awareness``: its outcome rows, one per preset,
    v_y and mode; the awareness figures from the recordings of seed 0 under the ``runs/`` beside ``runs_csv``
    when they are there, otherwise the ones already drawn are kept)."""
    recordings = runs_csv.parent
    from ea_analysis.recording import load_recording
    from ea_analysis.results_page import (
        awareness_figures,
        nees_per_run_figure,
        rmse_vs_speed_figure,
        write_page,
    )

    figure_dir = options.page.parent / "figures" / (options.page.stem if options.study else "results")
    figures: dict[str, Any] = {"rmse": rmse_vs_speed_figure(aggregates, figure_dir / "rmse_vs_speed.png"),
                               "nees": nees_per_run_figure(rows, figure_dir / "nees_per_run.png")}
    steps = [r for r in rows if r["reference"] == "lateral_step"]
    if steps:
        seed0 = [r for r in steps if r["seed"] == 0]
        if all((recordings / "runs" / r["name"]).is_dir() for r in seed0):
            records = {(r["preset"], r["value"], r["mode"]): load_recording(recordings / "runs" / r["name"])
                       for r in seed0}
            figures["awareness"] = awareness_figures(records, figure_dir)
        else:  # pages-only without the recordings: the figures drawn when they were flown
            drawn = [figure_dir / f"awareness_{preset}.png" for preset in sorted({r["preset"] for r in seed0})]
            figures["awareness"] = [path for path in drawn if path.is_file()]
            figures["awareness_note"] = (
                "The figures (seed 0) were drawn from the recordings when the flights were flown; this page was "
                f"rebuilt from the per-run CSV without them, so they were kept ({len(figures['awareness'])} of "
                f"{len(drawn)} found).")
        figures["awareness_rows"] = awareness
    return write_page(command, options.page, aggregates, nees, settings, figures, title=options.title,
                      checks=checks, rows=rows, runs_csv=shown_path(runs_csv))


def awareness_outcomes(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The lateral-step rows with what the page reads of each: the reference's demand against what the vehicle
    can hold (:func:`ea_analysis.results_page.maneuver_demand` of the flight's configuration, rebuilt from its
    preset and parameters) and the det Σ̄ dip (1 − min det Σ̄ = the score's ``one_minus_det_sigma_max``)."""
    from ea_analysis.results_page import maneuver_demand
    from ea_flight.flight_config import flight_config

    demands: dict[tuple[Any, ...], dict[str, float]] = {}
    out = []
    for row in rows:
        job = job_of(row)
        key = (job.preset, job.value, job.duration_s, job.overrides)
        if key not in demands:
            demands[key] = maneuver_demand(flight_config(job.preset, job.parameters()), job.duration_s)
        dip = row.get("one_minus_det_sigma_max")
        out.append({**row, **demands[key], "det_drop": math.nan if dip is None else float(dip)})
    return out


def _awareness_summary(rows: Sequence[Mapping[str, Any]], np: Any) -> list[dict[str, Any]]:
    """One outcome row per (preset, v_y, mode): means over the seeds (det drop, duration; the flights that stopped
    early included), how many stopped and the first one's reason."""
    out = []
    for key in sorted({(r["preset"], r["value"], r["mode"]) for r in rows}):
        group = [r for r in rows if (r["preset"], r["value"], r["mode"]) == key]
        stopped = [r for r in group if r.get("stopped")]
        first = group[0]
        out.append({"preset": key[0], "value": key[1], "mode": key[2], "runs": len(group),
                    "duration_s": float(np.mean([r["duration_s"] for r in group])),
                    "stopped": len(stopped), "stop_reason": str(stopped[0]["stopped"]) if stopped else "",
                    "peak_demand_mps2": first.get("peak_demand_mps2"), "available_mps2": first.get("available_mps2"),
                    "det_drop": float(np.mean([r["det_drop"] for r in group])),
                    "det_drop_std": float(np.std([r["det_drop"] for r in group], ddof=1)) if len(group) > 1 else 0.0})
    return out
