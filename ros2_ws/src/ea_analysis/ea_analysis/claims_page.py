"""docs/claims.md: every claim and figure of the paper examined (issue 20), generated from committed CSVs (ROS-free).

:func:`write_outputs` is everything the page derives: the verdicts (:mod:`ea_analysis.claims_verdicts`) from the
committed sweep, the paper-length study, the claims' own flights (``results/claims/flights.csv``,
``fix_bins.csv``), docs/frequency.md and the paradigms study when it exists; the figures drawn from those CSVs
(:func:`ea_analysis.claims_figures.csv_figures`) beside those drawn from records by the command that flew them;
``results/claims/verdicts.csv`` and ``summary.json``; the page, stamped with the command and git revision; and,
when the README has the markers of a ``claims`` block, that block (:func:`claims_headline`). :func:`rebuild_page`
(``scripts/claims.py --pages-only``) does the same from the committed CSVs, flying nothing: the figures that need
records are kept as drawn (the page says which were found).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ea_bag.provenance import stamp

from ea_analysis.claims_catalogue import PAPER_SOURCE
from ea_analysis.claims_figures import CSV_FIGURES, RECORD_FIGURES, csv_figures
from ea_analysis.claims_verdicts import (
    MAIN_PRESET,
    ClaimResult,
    ClaimsData,
    ClaimVerdict,
    Row,
    claim_results,
    number,
    text,
)
from ea_analysis.effects import EQUIVALENCE_MARGIN_PCT, RESAMPLES
from ea_analysis.prose import BlockError, replace_block, wrap
from ea_analysis.rebuild import Printer, flight_provenance, rebuilt_note, shown_path
from ea_analysis.run_rows import RunRow, read_csv_cells, read_runs_csv, write_csv

BLOCK = "claims"
"""The README block this page writes when the README has its markers (``ea_analysis.prose.block_markers``)."""
COMPARED = ("trk_pos_rmse_m", "est_pos_rmse_m", "perceived_trk_pos_rmse_m", "trk_yaw_rmse_deg",
            "saturation_fraction", "max_load_factor", "duration_s", "stopped")
"""The score fields compared between a re-flown committed flight and its row in results/runs.csv."""
HEADLINE_FIGURE = "rmse_effect.png"
"""The figure the README's first screen should show: EA's effect on tracking over speed, ours against the paper's."""


@dataclass(frozen=True)
class ClaimsPageOptions:
    """Where the claims' CSVs are (``out``), the page, the repository's ``results/`` and ``docs/`` (the other
    studies' CSVs and pages it reads) and the README whose ``claims`` block to rewrite (None: leave it)."""

    out: Path
    page: Path
    results: Path
    docs: Path
    readme: Path | None = None

    @property
    def figure_dir(self) -> Path:
        """``figures/claims/`` beside the page."""
        return self.page.parent / "figures" / "claims"


def _optional_text(path: Path) -> str | None:
    return path.read_text() if path.is_file() else None


def load_data(options: ClaimsPageOptions, flights: Sequence[Row], bins: Sequence[Row]) -> ClaimsData:
    """The verdicts' inputs: the committed sweeps (runs.csv), ``flights`` and ``bins``, docs/frequency.md, and the
    paradigms study's cells.csv and page when they exist."""
    sweep = read_runs_csv(options.results / "runs.csv")
    length_csv = options.results / "paper_length" / "runs.csv"
    length = read_runs_csv(length_csv) if length_csv.is_file() else []
    cells_csv = options.results / "paradigms" / "cells.csv"
    cells = read_csv_cells(cells_csv) if cells_csv.is_file() else None
    return ClaimsData.of(sweep, length, flights, bins, _optional_text(options.docs / "frequency.md"), cells,
                         _optional_text(options.docs / "paradigms.md"))


def refly_check(flights: Sequence[Row], sweep: Sequence[RunRow]) -> tuple[int, int, list[str]]:
    """(re-flown committed flights identical in every :data:`COMPARED` field, how many were re-flown, the names of
    those that differ): the claims' flights without a label are results/runs.csv's, flown again from their
    parameters."""
    committed = {r["name"]: r for r in sweep}
    same, total, differ = 0, 0, []
    for row in flights:
        name = text(row, "name")
        if text(row, "label") or name not in committed:
            continue
        total += 1
        theirs: Mapping[str, object] = committed[name]
        if all((text(row, k) == text(theirs, k)) if k == "stopped" else number(row, k) == number(theirs, k)
               or (math.isnan(number(row, k)) and math.isnan(number(theirs, k))) for k in COMPARED):
            same += 1
        else:
            differ.append(name)
    return same, total, differ


def settings_lines(flights: Sequence[Row], invocation: Mapping[str, str], refly: tuple[int, int, list[str]]
                   ) -> list[str]:
    """'What was flown': the claims' flights, by group, and the facts of the invocation that flew them."""
    groups: dict[str, int] = {}
    for row in flights:
        label = text(row, "label")
        group = ("hover" if label == "hover" else "fix-rate sweep" if label.startswith("fix") else
                 "mean speeds 2, 5, 8 m/s" if label.startswith("speed") else "committed sweep flights, re-flown")
        groups[group] = groups.get(group, 0) + 1
    seeds = sorted({int(number(r, "seed")) for r in flights})
    revisions = sorted({text(r, "git_revision") or "unrecorded" for r in flights})
    provenance = flight_provenance([], invocation)
    same, total, differ = refly
    lines = [f"* flights flown for this page: {len(flights)} ("
             + ", ".join(f"{k}: {v}" for k, v in sorted(groups.items())) + f"), seeds {seeds[0]}–{seeds[-1]}, "
             f"{sum(number(r, 'planned_duration_s') for r in flights):.0f} s simulated, on the ROS-free loop "
             "(bit-identical to the node graph, tested); their records are kept under results/claims/runs/ (not "
             "committed), their numbers in results/claims/flights.csv and fix_bins.csv",
             f"* re-flown committed flights: {same} of {total} identical to their row of results/runs.csv in "
             f"{', '.join(COMPARED)}" + (f" (differ: {', '.join(differ)})" if differ else ""),
             f"* flights flown at git revision(s): {', '.join(revisions)}"]
    lines += [f"* {k}: {v}" for k, v in provenance.items() if k != "flights flown at git revision(s)"]
    return lines


def _verdict(result: ClaimResult) -> str:
    return f"**{result.verdict}**"


def cell(value: str) -> str:
    """Text for a Markdown table cell: its own '|' escaped (|u_ψ|, |‖ε‖ − ‖x̃‖|)."""
    return value.replace("|", "\\|")


def claim_section(number_: int, result: ClaimResult, figures: Mapping[str, Path], page: Path) -> list[str]:
    """One claim: its labels, quotes, experiment, findings, tables, notes and figures."""
    c = result.claim
    lines = [f"## {number_}. {c.title}", "",
             "Labels: " + ", ".join(f"`{label}`" for label in c.labels) + ".", ""]
    for quote in c.quotes:
        lines += [f"> {quote}", ""]
    lines += [f"**What we fly or compute.** {c.experiment}", "", f"**Verdict: {result.verdict}.** Key number: "
              f"{result.key_number}.", "",
              "| the paper | what we measured | verdict |", "|---|---|---|"]
    for finding in result.findings:
        role = "" if finding.core else " (context)"
        lines.append(f"| {cell(finding.paper)} | {cell(finding.measured)} | {finding.verdict}{role} |")
    lines.append("")
    if result.tables:
        lines += [*result.tables, ""]
    lines += [f"* {note}" for note in result.notes]
    if result.notes:
        lines.append("")
    for name in result.figures:
        if name in figures:
            lines += [f"![{name}]({os.path.relpath(figures[name], page.parent)})", ""]
        else:
            lines += [f"(figure `{name}`: not drawn — it needs the flights' records, which this rebuild did not have "
                      "and no earlier drawing was found)", ""]
    return lines


def claims_headline(results: Sequence[ClaimResult]) -> list[str]:
    """Two or three sentences of what we found, generated from the claims' verdicts and headline numbers: how many
    claims hold, which do not, which do (for the README's first screen; :data:`HEADLINE_FIGURE` beside them)."""
    counts = {v: sum(1 for r in results if r.verdict == v) for v in ClaimVerdict}
    lines = [f"We examined {len(results)} claims of the paper against our flights: "
             + ", ".join(f"{n} {v}" for v, n in counts.items() if n) + "."]
    contradicted = [r for r in results if r.verdict == ClaimVerdict.CONTRADICTED]
    held = [r for r in results if r.verdict in (ClaimVerdict.SUPPORTED, ClaimVerdict.PARTLY)]
    if contradicted:
        lines.append("Not reproduced — " + "; ".join(r.summary for r in contradicted) + ".")
    if held:
        lines.append("Reproduced — " + "; ".join(r.summary + (" (in part)" if r.verdict == ClaimVerdict.PARTLY else "")
                                               for r in held) + ".")
    return lines


def page_lines(command: str, page: Path, results: Sequence[ClaimResult], settings: Sequence[str],
               figures: Mapping[str, Path], figure_note: str) -> list[str]:
    """The whole page."""
    lines = ["# Every claim of the paper, examined", "", stamp(command), "",
             "Each claim of *Revisiting Certainty Equivalence* (Engelsman & Klein 2026) in the paper's order, quoted "
             f"by its LaTeX label (from the source, `{PAPER_SOURCE}`; its figures are empty placeholders, "
             "`\\includegraphics{ }`, so what is compared is what each caption and paragraph claims), the experiment "
             "we fly or compute for it, the numbers with their intervals and a verdict generated from the data.", "",
             "How to read the verdicts (rules fixed before the outcome, in `ea_analysis/claims_verdicts.py`): each "
             "claim has core findings; **supported** = all of them hold, **partly supported** = some do, "
             "**contradicted** = some fail and none holds, **inconclusive** = the data decide none, **not testable "
             "here** = nothing can be measured (and why), **not yet tested** = its study has not been flown. The "
             f"main preset is `{MAIN_PRESET}` (the sensing the paper's text states); the others are shown beside "
             "it. EA's effect is the paper's form 100 (b̄ − ē) / b̄ with a paired bootstrap 95 % interval "
             f"(BCa, {RESAMPLES} resamples) beside the mean of per-seed changes (Student-t 95 %); every table of "
             "effects is Holm-corrected across its cells (stated above it); 'no difference' only after an "
             f"equivalence test (TOST at ±{EQUIVALENCE_MARGIN_PCT:g} %). Flights that diverged or stopped early stay "
             "in every mean and are counted in every cell (k of n).", "",
             "## What was flown", "", *settings, "", "## The verdicts at a glance", "",
             "| # | claim | labels | verdict | key number |", "|---|---|---|---|---|"]
    for i, result in enumerate(results, start=1):
        lines.append(f"| {i} | {cell(result.claim.title)} | {', '.join(result.claim.labels)} | {_verdict(result)} | "
                     f"{cell(result.key_number)} |")
    lines.append("")
    if figure_note:
        lines += [figure_note, ""]
    for i, result in enumerate(results, start=1):
        lines += claim_section(i, result, figures, page)
    lines += ["## Closing note", "", "What we found, generated from the verdicts above:", ""]
    lines += [f"* {sentence}" for sentence in claims_headline(results)]
    lines += [""]
    lines += [f"{i}. **{r.claim.title}** ({', '.join(r.claim.labels)}): {r.verdict} — {r.key_number}."
              for i, r in enumerate(results, start=1)]
    return [*lines, ""]


def figure_paths(options: ClaimsPageOptions, data: ClaimsData, drawn: Mapping[str, Path]) -> tuple[dict[str, Path],
                                                                                                    str]:
    """(every figure the page shows: the CSV figures drawn now, the record figures drawn now or kept from an earlier
    drawing, a note when some record figures were kept or are missing)."""
    figures = dict(csv_figures(data, options.figure_dir))
    figures.update(drawn)
    kept = [name for name in RECORD_FIGURES if name not in drawn and (options.figure_dir / name).is_file()]
    figures.update({name: options.figure_dir / name for name in kept})
    missing = [name for name in RECORD_FIGURES if name not in figures]
    note = ""
    if kept or missing:
        note = (f"The {len(kept)} figure(s) drawn from flight records ({', '.join(kept) or 'none'}) were kept as "
                "drawn by the command that flew the flights (this rebuild from the CSVs has no records)"
                + (f"; not found: {', '.join(missing)}" if missing else "") + f". The {len(CSV_FIGURES)} others "
                "were redrawn from the CSVs.")
    return figures, note


def write_outputs(options: ClaimsPageOptions, command: str, flights: Sequence[Row], bins: Sequence[Row],
                  invocation: Mapping[str, str], drawn: Mapping[str, Path], say: Printer = print) -> Path:
    """The verdicts, figures, verdicts.csv, summary.json, the page and (when the README has its markers) the README
    block, from the claims' rows and the other committed CSVs."""
    data = load_data(options, flights, bins)
    results = claim_results(data)
    figures, note = figure_paths(options, data, drawn)
    settings = settings_lines(flights, invocation, refly_check(flights, data.sweep))
    options.page.parent.mkdir(parents=True, exist_ok=True)
    options.page.write_text("\n".join(page_lines(command, options.page, results, settings, figures, note)))
    verdicts = [{"number": i, "claim": r.claim.key, "labels": " ".join(r.claim.labels), "verdict": str(r.verdict),
                 "key_number": r.key_number} for i, r in enumerate(results, start=1)]
    write_csv(verdicts, options.out / "verdicts.csv")
    (options.out / "summary.json").write_text(json.dumps(
        {"settings": dict(invocation), "verdicts": verdicts, "headline": claims_headline(results),
         "headline_figure": f"docs/figures/claims/{HEADLINE_FIGURE}"}, indent=1))
    if options.readme is not None:
        write_readme_block(options, results, say, data.paradigm_cells)
    return options.page


def paradigm_tally(cells: Sequence[Row] | None) -> str:
    """'across 3 filters × 2 control laws × 2 kinds of awareness (38 cells), EA helps in 0 and hurts in 32' from
    the paradigms study's cells (helps: the paper's-form 95 % lower bound > 0; hurts: upper bound < 0); '' when
    the study has not been flown."""
    if not cells or any(c not in cells[0] for c in ("kind", "law", "awareness", "effect_paper_low",
                                                     "effect_paper_high")):
        return ""
    helps = sum(1 for c in cells if float(str(c["effect_paper_low"])) > 0)
    hurts = sum(1 for c in cells if float(str(c["effect_paper_high"])) < 0)
    kinds, laws, awareness = ({str(c[k]) for c in cells} for k in ("kind", "law", "awareness"))
    return (f"across {len(kinds)} filters × {len(laws)} control laws × {len(awareness)} kinds of awareness "
            f"({len(cells)} cells of the paradigms study) EA helps in {helps} and hurts in {hurts}")


def readme_headline(results: Sequence[ClaimResult], paradigm_cells: Sequence[Row] | None) -> list[str]:
    """The README's two or three sentences: the paper's central claim (t:err_1) with its number and the paradigms
    study's tally, then the count of verdicts with what holds; the full list stays on the page."""
    by_key = {r.claim.key: r for r in results}
    sentences = []
    central = by_key.get("rmse")
    tally = paradigm_tally(paradigm_cells)
    if central is not None:
        sentences.append(f"EA's tracking gain (t:err_1) is {central.verdict}: {central.key_number}"
                         + (f"; {tally}" if tally else "") + ".")
    counts = {v: sum(1 for r in results if r.verdict == v) for v in ClaimVerdict}
    held = [r for r in results if r.verdict in (ClaimVerdict.SUPPORTED, ClaimVerdict.PARTLY)]
    sentences.append(f"Of the {len(results)} claims of the paper we examined, "
                     + ", ".join(f"{n} {'are' if n > 1 else 'is'} {v}" for v, n in counts.items() if n)
                     + (" — what holds: " + "; ".join(f"{r.summary} ({r.verdict})" for r in held) if held else "")
                     + ".")
    return sentences


def readme_block(options: ClaimsPageOptions, results: Sequence[ClaimResult],
                 paradigm_cells: Sequence[Row] | None = None) -> list[str]:
    """The README's ``claims`` block: the headline sentences, the pages' links and command, and the figure."""
    assert options.readme is not None
    link = os.path.relpath(options.page.resolve(), options.readme.resolve().parent)
    figure = os.path.relpath((options.figure_dir / HEADLINE_FIGURE).resolve(), options.readme.resolve().parent)
    text_lines = wrap(" ".join(readme_headline(results, paradigm_cells))
                      + f" Every claim, its experiment and its interval: [`{link}`]({link}) (`./scripts/claims.py`).",
                      indent="")
    return [*text_lines, "", f"![EA's effect on tracking over speed, ours and the paper's]({figure})"]


def write_readme_block(options: ClaimsPageOptions, results: Sequence[ClaimResult], say: Printer,
                       paradigm_cells: Sequence[Row] | None = None) -> None:
    """Rewrite the README's ``claims`` block when it has the markers; otherwise say so and leave the README."""
    assert options.readme is not None
    current = options.readme.read_text() if options.readme.is_file() else ""
    try:
        updated = replace_block(current, BLOCK, readme_block(options, results, paradigm_cells), str(options.readme))
    except BlockError:
        say(f"claims: {shown_path(options.readme)} has no generated block {BLOCK!r}; left unchanged")
        return
    options.readme.write_text(updated)


def read_rows(options: ClaimsPageOptions) -> tuple[list[dict[str, object]], list[dict[str, object]]] | None:
    """The committed flights.csv and fix_bins.csv (None when flights.csv is missing)."""
    flights_csv = options.out / "flights.csv"
    if not flights_csv.is_file():
        return None
    bins_csv = options.out / "fix_bins.csv"
    flights: list[dict[str, object]] = [dict(r) for r in read_csv_cells(flights_csv)]
    bins: list[dict[str, object]] = [dict(r) for r in read_csv_cells(bins_csv)] if bins_csv.is_file() else []
    return flights, bins


def rebuild_page(options: ClaimsPageOptions, command: str, say: Printer = print) -> int:
    """The page, its CSV figures, verdicts.csv and summary.json again from the committed CSVs, flying nothing; the
    exit code (2 when flights.csv is missing)."""
    found = read_rows(options)
    if found is None:
        say(f"claims: --pages-only needs {options.out / 'flights.csv'}, which does not exist (fly the claims first)")
        return 2
    flights, bins = found
    summary_path = options.out / "summary.json"
    flown = json.loads(summary_path.read_text()).get("settings", {}) if summary_path.is_file() else {}
    invocation = {key: str(value) for key, value in flown.items() if key != "pages rebuilt from"}
    invocation["pages rebuilt from"] = rebuilt_note(options.out / "flights.csv", len(flights))
    page = write_outputs(options, command, flights, bins, invocation, {}, say)
    say(f"rebuilt {page}, {options.out / 'verdicts.csv'} from {options.out / 'flights.csv'} ({len(flights)} flights), "
        "flying nothing")
    return 0

