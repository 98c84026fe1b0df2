"""Everything a sweep writes from its rows: the aggregate CSVs, summary.json, the figures, the page, the README block.

A sweep (``ea_experiments.sweep_report``) flies its jobs and hands the rows to :func:`write_outputs`:
``<out>/aggregate.csv`` (per preset and period), ``<out>/nees.csv``, ``<out>/awareness.csv`` (per preset,
lateral-step velocity and mode), ``<out>/summary.json``, the generated page (``docs/results.md`` by
default, :mod:`ea_analysis.results_page`) with its figures and, with ``readme``, the page's generated block
of the README (:mod:`ea_analysis.prose`). The page is stamped with the exact command and the git revision;
the revisions the flights were flown at are listed on it.

Everything there is a function of the rows, so :func:`rebuild_pages` (``scripts/sweep.py --pages-only``)
rebuilds the page, its figures, the aggregate CSVs and the README block from a committed ``runs.csv`` alone,
flying nothing; only the awareness figures (time series of seed 0) need the recordings, and are kept as drawn
when those are absent. Every table counts, per cell, the flights that stopped early (they stay in the means).

The default sweep and its named studies (:data:`SWEEP_STUDIES`: ``paper-length`` flies 10 cycles of T = 20 s
and 10 s for paper_code_literal and paper_text, into ``results/paper_length`` and ``docs/paper_length.md``)
are defined here, where both the planner and the pages-only rebuild read them. ROS-free, flies nothing.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

from ea_analysis.prose import sweep_summary, write_block
from ea_analysis.rebuild import Printer, Settings, flight_provenance, load_rebuild_source, shown_path
from ea_analysis.recording import load_recording
from ea_analysis.results_page import (
    SweepFigures,
    awareness_figures,
    nees_per_run_figure,
    rmse_vs_speed_figure,
    write_page,
)
from ea_analysis.run_rows import RunRow, write_csv
from ea_analysis.sweep_tables import GraphCheck, aggregate, awareness_table, nees_table

PAPER_PERIODS = (46.3, 30.0, 20.0, 15.0, 10.0)
"""The lemniscate periods of the paper's Table t:err_1 [s]."""
AWARENESS_VELOCITIES = (2.0, 5.0, 8.0)
"""The lateral-step velocities of the paper's awareness maneuver (fig:EA_aware_1) [m/s]."""
DEFAULT_PRESETS = ("paper_text", "paper_code", "paper_code_literal")
SWEEP_MODES = ("baseline", "ea")
DEFAULT_TITLE = "Time-domain results: baseline INDI vs EA-INDI"
DEFAULT_SUMMARY = "Table t:err_1 and the awareness maneuver"


@dataclass(frozen=True)
class NamedSweep:
    """A named study of the sweep (``scripts/sweep.py --study NAME``): what it flies instead of the default sweep
    (read by the planner, ``ea_experiments.sweep_report.study_options``) and how its page is titled."""

    periods: tuple[float, ...]
    presets: tuple[str, ...]
    cycles: float
    awareness: tuple[float, ...]
    title: str
    summary: str  # what the README's block calls the page


SWEEP_STUDIES = {
    "paper-length": NamedSweep(periods=(20.0, 10.0), presets=("paper_code_literal", "paper_text"), cycles=10.0,
                               awareness=(), title="Paper-length study: 10 cycles of T = 20 s and 10 s",
                               summary="Table t:err_1 over the paper's flight length"),
}


def named_sweep(study: str) -> NamedSweep:
    """The named study ``study``; ValueError naming the known ones otherwise."""
    if study not in SWEEP_STUDIES:
        raise ValueError(f"unknown study {study!r}; known: {', '.join(SWEEP_STUDIES)}")
    return SWEEP_STUDIES[study]


@dataclass(frozen=True)
class SweepPageOptions:
    """Where a sweep's outputs go and how its page reads (the page's part of ``scripts/sweep.py``'s flags).

    ``out``: the results directory (the CSVs and summary.json); ``page``: the generated page (its figures under
    ``figures/results/``, or ``figures/<page stem>/`` for a study, beside it); ``periods``, ``presets``,
    ``modes``, ``awareness``: the order in which 'What was flown' lists what the rows hold; ``backend``: named
    for rows that do not record theirs; ``study``, ``title``, ``summary``: the named study and its page's title
    and README summary; ``readme``: the README whose generated block of the page to rewrite (None: leave it).
    """

    out: Path
    page: Path
    periods: tuple[float, ...] = PAPER_PERIODS
    presets: tuple[str, ...] = DEFAULT_PRESETS
    modes: tuple[str, ...] = SWEEP_MODES
    awareness: tuple[float, ...] = AWARENESS_VELOCITIES
    backend: str = "core"
    study: str = ""
    title: str = DEFAULT_TITLE
    summary: str = DEFAULT_SUMMARY
    readme: Path | None = None


def study_page_options(study: str, base: SweepPageOptions) -> SweepPageOptions:
    """The page options of the named study ``study``, built on ``base`` (output directory, page, readme)."""
    named = named_sweep(study)
    return replace(base, periods=named.periods, presets=named.presets, awareness=named.awareness, study=study,
                   title=named.title, summary=named.summary)


Ordered = TypeVar("Ordered", str, float)


def ordered(values: Iterable[Ordered], preferred: Sequence[Ordered]) -> list[Ordered]:
    """The distinct ``values`` in the order of ``preferred`` (the sweep's options), any others after, sorted."""
    present = set(values)
    return [v for v in preferred if v in present] + sorted(present - set(preferred))


def flown_settings(options: SweepPageOptions, rows: Sequence[RunRow], checks: Sequence[GraphCheck],
                   invocation: Mapping[str, str]) -> Settings:
    """'What was flown', from the rows themselves (the options only order the lists), the graph check and the
    facts of the invocation that flew them (:func:`ea_analysis.rebuild.flight_provenance`)."""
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
        **flight_provenance(rows, invocation),
    }


def awareness_figure_paths(steps: Sequence[RunRow], recordings: Path, figure_dir: Path) -> tuple[list[Path], str]:
    """(the awareness figures, a note under them): drawn from the recordings of seed 0 under
    ``recordings/runs/`` when they are all there; otherwise the figures drawn when the flights were flown are kept
    (the note says so, and how many of them were found)."""
    seed0 = [r for r in steps if r["seed"] == 0]
    if all((recordings / "runs" / r["name"]).is_dir() for r in seed0):
        records = {(r["preset"], r["value"], r["mode"]): load_recording(recordings / "runs" / r["name"])
                   for r in seed0}
        return awareness_figures(records, figure_dir), ""
    # pages-only without the recordings: the figures drawn when they were flown
    drawn = [figure_dir / f"awareness_{preset}.png" for preset in sorted({r["preset"] for r in seed0})]
    kept = [path for path in drawn if path.is_file()]
    return kept, ("The figures (seed 0) were drawn from the recordings when the flights were flown; this page was "
                  f"rebuilt from the per-run CSV without them, so they were kept ({len(kept)} of {len(drawn)} found).")


def write_outputs(options: SweepPageOptions, command: str, rows: Sequence[RunRow], checks: Sequence[GraphCheck],
                  invocation: Mapping[str, str], runs_csv: Path) -> Path:
    """Everything a sweep derives from its rows: aggregate.csv, nees.csv, awareness.csv (with lateral steps),
    summary.json under ``options.out``, the figures, the page and (with ``options.readme``) the README block.
    ``runs_csv``: the per-run CSV the page names; the recordings are under its directory's ``runs/`` (for the
    awareness figures, which plot time series; without them the figures already drawn are kept)."""
    aggregates = aggregate(rows)
    aggregate_columns = [a.columns() for a in aggregates]
    write_csv(aggregate_columns, options.out / "aggregate.csv")
    nees = nees_table(rows)
    write_csv(nees, options.out / "nees.csv")
    awareness = awareness_table([r for r in rows if r["reference"] == "lateral_step"])
    if awareness:
        write_csv(awareness, options.out / "awareness.csv")
    settings = flown_settings(options, rows, checks, invocation)
    figure_dir = options.page.parent / "figures" / (options.page.stem if options.study else "results")
    rmse = rmse_vs_speed_figure(aggregates, figure_dir / "rmse_vs_speed.png")
    nees_figure = nees_per_run_figure(rows, figure_dir / "nees_per_run.png")
    steps = [r for r in rows if r["reference"] == "lateral_step"]
    drawn, note = awareness_figure_paths(steps, runs_csv.parent, figure_dir) if steps else ([], "")
    figures = SweepFigures(rmse=rmse, nees=nees_figure, awareness=drawn, awareness_note=note,
                           awareness_rows=awareness)
    page = write_page(command, options.page, aggregates, nees, settings, figures, title=options.title,
                      checks=checks, rows=rows, runs_csv=shown_path(runs_csv))
    (options.out / "summary.json").write_text(json.dumps({"settings": settings, "aggregate": aggregate_columns,
                                                         "graph_check": checks}, indent=1, default=float))
    if options.readme is not None:
        readme_command = "./scripts/sweep.py" + (f" --study {options.study}" if options.study else "")
        link = os.path.relpath(options.page.resolve(), options.readme.resolve().parent)
        write_block(options.readme, options.page.stem,
                    sweep_summary(link, readme_command, options.summary, rows, aggregates, checks, awareness))
    return page


def rebuild_pages(options: SweepPageOptions, command: str, runs_csv: Path | None = None, say: Printer = print
                  ) -> int:
    """The page, its figures and the aggregate CSVs again from a committed ``runs.csv`` (default
    ``<options.out>/runs.csv``), flying nothing. Beside it: ``graph_check.json`` (the graph check, kept) and
    ``summary.json`` (the facts of the invocation that flew the runs). The exit code: 0, or 2 when the CSV is
    missing."""
    loaded = load_rebuild_source("sweep", runs_csv or options.out / "runs.csv", options.readme, options.page, say)
    if loaded is None:
        return 2
    checks_path = loaded.csv.parent / "graph_check.json"
    checks: list[GraphCheck] = json.loads(checks_path.read_text()) if checks_path.is_file() else []
    options.out.mkdir(parents=True, exist_ok=True)
    write_outputs(options, command, loaded.rows, checks, loaded.invocation, loaded.csv)
    say(f"rebuilt {options.page}, {options.out / 'aggregate.csv'}, {options.out / 'nees.csv'} from {loaded.csv} "
        f"({len(loaded.rows)} runs), flying nothing")
    return 0
