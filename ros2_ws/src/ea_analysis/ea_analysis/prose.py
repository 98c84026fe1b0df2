"""The README's results summary, generated from the same rows as the pages, so no sentence there goes stale.

Each generated page has one block in the README between two markers (:func:`block_markers`); the command
that writes the page (``scripts/sweep.py``, ``scripts/study.py``, also with ``--pages-only``) rewrites its
block with :func:`write_block`. The text is plain findings of the numbers: counts, seed-paired intervals
and ranges; interpretation stays on the pages and in the hand-written README prose around the blocks
(which states no result numbers). ``ea_analysis/test/test_analysis_prose_numbers.py`` parses these
sentences and checks every number against an independent recomputation from ``results/**/runs.csv``.

Numbers: percentages and interval bounds to two significant digits (:func:`pct`), errors to three
(:func:`num`), with a real minus sign (both from :mod:`ea_analysis.effect_text`, re-exported here). ROS-free.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from ea_analysis.effect_text import decimals as decimals  # re-exported: the pages format with prose's numbers
from ea_analysis.effect_text import interval as interval
from ea_analysis.effect_text import num as num
from ea_analysis.effect_text import pct as pct
from ea_analysis.indi_tables import CellRow, PairedEffect, SourceRow
from ea_analysis.results_page import PAPER_COLUMNS, paper_table
from ea_analysis.run_rows import Metric, RunRow
from ea_analysis.statistics import stopped_text
from ea_analysis.sweep_tables import AggregateRow, AwarenessRow, GraphCheck

MODES = ("baseline", "ea")
MODE_NAMES = {"baseline": "baseline", "ea": "EA"}


def periods_text(periods: Sequence[float]) -> str:
    """'T = 46.3, 30, 15 s'."""
    return "T = " + ", ".join(f"{p:g}" for p in periods) + " s"


# ------------------------------------------------------------------------------------ README blocks


def block_markers(name: str) -> tuple[str, str]:
    """The two lines that enclose the generated block ``name`` (a page's stem: results, paper_length, indi)."""
    return (f"<!-- generated block {name}: written by the command of docs/{name}.md from its CSVs; do not edit -->",
            f"<!-- end of generated block {name} -->")


class BlockError(ValueError):
    """A README without the markers of a generated block (or with them more than once, or out of order)."""


def replace_block(text: str, name: str, lines: Sequence[str], source: str = "README") -> str:
    """``text`` with the lines between the markers of block ``name`` replaced by ``lines``; BlockError naming
    ``source`` and the markers when they are not there exactly once each, in order."""
    begin, end = block_markers(name)
    rows = text.split("\n")
    starts = [i for i, row in enumerate(rows) if row.strip() == begin]
    ends = [i for i, row in enumerate(rows) if row.strip() == end]
    if len(starts) != 1 or len(ends) != 1 or ends[0] < starts[0]:
        raise BlockError(f"{source}: the generated block {name!r} needs the line {begin!r} once, then the line "
                         f"{end!r} once (found {len(starts)} and {len(ends)})")
    return "\n".join([*rows[:starts[0] + 1], *lines, *rows[ends[0]:]])


def check_block(readme: Path, name: str) -> None:
    """BlockError (naming the file) unless ``readme`` exists and holds the markers of block ``name``: checked before
    a sweep flies, so that a long run does not end on it."""
    if not readme.is_file():
        raise BlockError(f"{readme}: no such file, so its generated block {name!r} cannot be written (--readme)")
    replace_block(readme.read_text(), name, [], str(readme))


def write_block(readme: Path, name: str, lines: Sequence[str]) -> Path:
    """Rewrite block ``name`` of the file ``readme`` (see :func:`replace_block`)."""
    readme.write_text(replace_block(readme.read_text(), name, lines, str(readme)))
    return readme


def wrap(text: str, width: int = 110, indent: str = "  ") -> list[str]:
    """A Markdown list item wrapped at ``width`` (continuation lines indented), words never split."""
    lines: list[str] = []
    current = ""
    for word in text.split(" "):
        candidate = f"{current} {word}" if current else word
        if len(candidate) > width and current:
            lines.append(current)
            current = indent + word
        else:
            current = candidate
    return [*lines, current]


# ------------------------------------------------------------------------------------ the sweep pages


def _significant(low: float, high: float) -> str:
    """'better' / 'worse' when the interval excludes zero, else ''."""
    return "better" if low > 0 else "worse" if high < 0 else ""


def ea_effect_sentence(entries: Sequence[AggregateRow], metric: Metric = "trk_pos_rmse_m") -> str:
    """One preset's EA effect over its periods: where the paired interval excludes zero (with it), and the
    largest |mean| where it does not (every entry needs paired seeds)."""
    found: dict[str, list[str]] = {"better": [], "worse": []}
    quiet = []
    for entry in entries:
        improvement = entry.improvements[metric]
        mean, low, high = improvement.pct, improvement.low, improvement.high
        word = _significant(low, high)
        if word:
            found[word].append(f"T = {entry.period_s:g} s ({interval(mean, low, high)})")
        else:
            quiet.append((float(entry.period_s), abs(mean)))
    parts = [f"{word} at " + ", ".join(cells) for word, cells in found.items() if cells]
    if quiet:
        largest = max(q[1] for q in quiet)
        parts.append(f"no significant difference at {periods_text([q[0] for q in quiet])} "
                     f"(|mean| ≤ {pct(largest).lstrip('+')} %)")
    return "; ".join(parts)


def paper_inside_sentence(entries: Sequence[AggregateRow], paper: Mapping[tuple[float, str], Mapping[str, float]],
                          metric: Metric = "trk_pos_rmse_m", column: str = "trk_pos_rmse_m") -> str:
    """Where the paper's Table t:err_1 figure lies inside our 95 % interval of the mean (per preset, period, mode)."""
    hits = []
    for entry in entries:
        for mode in MODES:
            if (entry.period_s, mode) not in paper:
                continue
            ours = entry.modes[mode].mean_interval(metric)
            mean, low, high = ours.mean, ours.low, ours.high
            reported = paper[(entry.period_s, mode)][column]
            if low <= reported <= high:
                hits.append(f"`{entry.preset}` T = {entry.period_s:g} s {mode} (ours {num(mean)} m "
                            f"[{num(low)}, {num(high)}], the paper {num(reported)} m)")
    return "; ".join(hits) if hits else "no cell"


def stops_sentence(aggregates: Sequence[AggregateRow], awareness: Sequence[AwarenessRow]) -> str:
    """Every cell with flights that stopped early: lemniscates per (preset, period), lateral steps per (preset,
    v_y), 'k of n' per mode; 'none' when no flight stopped."""
    parts = []
    for entry in aggregates:
        if entry.modes["baseline"].stopped or entry.modes["ea"].stopped:
            parts.append(f"`{entry.preset}` T = {entry.period_s:g} s: "
                         + " / ".join(f"{stopped_text(entry.modes[m].stopped, entry.modes[m].runs)} {MODE_NAMES[m]}"
                                      for m in MODES))
    steps: dict[tuple[str, float], dict[str, AwarenessRow]] = {}
    for row in awareness:
        steps.setdefault((row["preset"], float(row["value"])), {})[row["mode"]] = row
    for (preset, velocity), by_mode in sorted(steps.items()):
        if any(r["stopped"] for r in by_mode.values()):
            parts.append(f"`{preset}` lateral step v_y = {velocity:g} m/s: "
                         + " / ".join(f"{stopped_text(by_mode[m]['stopped'], by_mode[m]['runs'])} {MODE_NAMES[m]}"
                                      for m in MODES if m in by_mode))
    return "; ".join(parts) if parts else "none"


def sweep_summary(page: str, command: str, description: str, rows: Sequence[RunRow],
                  aggregates: Sequence[AggregateRow], checks: Sequence[GraphCheck],
                  awareness: Sequence[AwarenessRow]) -> list[str]:
    """The README block of a sweep page (docs/results.md, docs/paper_length.md) from its rows and tables."""
    paper = paper_table()
    lemniscate = [r for r in rows if r["reference"] == "lemniscate"]
    presets = sorted({a.preset for a in aggregates})
    periods = sorted({float(a.period_s) for a in aggregates}, reverse=True)
    cycles = sorted({round(float(r["planned_duration_s"]) / float(r["value"]), 9) for r in lemniscate})
    steps = sorted({float(r["value"]) for r in rows if r["reference"] == "lateral_step"})
    simulated = sum(float(r["planned_duration_s"]) for r in rows)
    identical = sum(1 for c in checks if not c["differing"])
    check = (f", a graph check ({len(checks)} flights re-flown through the node graph: "
             + ("every score field identical" if identical == len(checks) else
                f"{len(checks) - identical} differ") + ")") if checks else ""
    composition = (f"{len(periods)} periods × {len(presets)} presets × {len({r['mode'] for r in lemniscate})} modes × "
                   f"{len({r['seed'] for r in lemniscate})} seeds × {', '.join(f'{c:g}' for c in cycles)} "
                   + ("cycle" if cycles == [1.0] else "cycles")
                   + (f", plus lateral steps at {', '.join(f'{v:g}' for v in steps)} m/s" if steps else ""))
    text = [f"* [`{page}`]({page}) — `{command}`: {description}, {len(rows)} flights ({composition}), "
            f"{simulated:.0f} s simulated, seed-paired 95 % intervals{check}."]
    by_preset = {p: sorted((a for a in aggregates if a.preset == p), key=lambda a: -float(a.period_s))
                 for p in presets}
    inside = []
    for preset, entries in by_preset.items():
        compared = [e for e in entries if (e.period_s, "baseline") in paper and (e.period_s, "ea") in paper]
        count = 0
        for entry in compared:
            b = paper[(entry.period_s, "baseline")][PAPER_COLUMNS["trk_pos_rmse_m"]]
            e = paper[(entry.period_s, "ea")][PAPER_COLUMNS["trk_pos_rmse_m"]]
            tracking = entry.improvements["trk_pos_rmse_m"]
            count += tracking.low <= 100 * (b - e) / b <= tracking.high
        inside.append(f"{count} of {len(compared)} periods for `{preset}`")
    text.append("Headline: the paper's EA tracking improvement lies inside our paired 95 % interval in "
                + ", ".join(inside) + ".")
    text.append("EA vs baseline, true tracking RMSE (seed-paired, positive = EA better): "
                + "; ".join(f"`{p}` {ea_effect_sentence(entries)}" for p, entries in by_preset.items()) + ".")
    estimation = []
    for preset, entries in by_preset.items():
        means = [1000 * e.modes[m].mean("est_pos_rmse_m") for e in entries for m in MODES]
        estimation.append(f"`{preset}` {num(min(means))}–{num(max(means))} mm")
    paper_est = [row["est_pos_rmse_mm"] for key, row in paper.items() if key[0] in periods]
    paper_gain = sorted(100 * (paper[(t, "baseline")]["est_pos_rmse_mm"] - paper[(t, "ea")]["est_pos_rmse_mm"])
                        / paper[(t, "baseline")]["est_pos_rmse_mm"] for t in periods if (t, "ea") in paper)
    largest = max(abs(a.improvements["est_pos_rmse_m"].pct) for a in aggregates)
    text.append("Estimation error (est. pos RMSE, means over the seeds, both modes): " + ", ".join(estimation)
                + (f"; the paper {num(min(paper_est))}–{num(max(paper_est))} mm" if paper_est else "")
                + f". EA changes it by at most {pct(largest).lstrip('+')} % (|paired mean|) in every cell"
                + (f" (the paper: {pct(paper_gain[0])} … {pct(paper_gain[-1])} %)" if paper_gain else "") + ".")
    text.append("The paper's tracking figure lies inside our 95 % interval of the mean in: "
                + paper_inside_sentence([e for entries in by_preset.values() for e in entries], paper) + ".")
    text.append("Flights that stopped early (diverged; they stay in the means): "
                + stops_sentence([e for entries in by_preset.values() for e in entries], awareness) + ".")
    return wrap(" ".join(text))


# ------------------------------------------------------------------------------------ the INDI study


def _counts(effects: Sequence[PairedEffect]) -> tuple[list[float], list[float], int]:
    """(significant gains, significant losses, not significant) of paired intervals."""
    better = sorted(e.pct for e in effects if e.low > 0)
    worse = sorted(e.pct for e in effects if e.high < 0)
    return better, worse, len(effects) - len(better) - len(worse)


def _span(values: Sequence[float]) -> str:
    """' (+a % to +b %)' of sorted values, '' when empty."""
    if not values:
        return ""
    return f" ({pct(values[0])} %)" if len(values) == 1 else f" ({pct(values[0])} % to {pct(values[-1])} %)"


def indi_summary(page: str, command: str, rows: Sequence[RunRow], cell_rows: Sequence[CellRow],
                 source_rows: Sequence[SourceRow], metric: Metric = "trk_pos_rmse_m") -> list[str]:
    """The README block of the INDI study page from its rows and tables."""
    text = [f"* [`{page}`]({page}) — `{command}`: the INDI study, {len(rows)} flights in {len(cell_rows)} "
            f"(cell, ẋ̂ source) pairs × {len({r['mode'] for r in rows})} modes × {len({r['seed'] for r in rows})} "
            "seeds (ẋ̂ source × model mismatch ±20 % × disturbance × state source)."]
    perturbations = [(r, r.cell.perturbation) for r in source_rows]
    groups = {"the controller's mass off": [r for r, p in perturbations if p.parameter == "mass"],
              "its inertia, drag or thrust constant off": [r for r, p in perturbations if p.kind == "mismatch"
                                                          and p.parameter != "mass"],
              "the model matched": [r for r, p in perturbations if p.kind == "matched"],
              "a disturbance": [r for r, p in perturbations if p.kind == "disturbance"]}
    parts = []
    for title, group in groups.items():
        for preset in sorted({r.cell.preset for r in group}):
            chosen = [r for r in group if r.cell.preset == preset]
            better, worse, none = _counts([r.vs_model.effects[metric] for r in chosen])
            parts.append(f"{title}, `{preset}`: better in {len(better)} of {len(chosen)}{_span(better)}, worse in "
                         f"{len(worse)}{_span(worse)}")
    text.append("Sensor- and observer-based against model-based INDI, trk. total RMSE (seed-paired over every "
                "(cell, mode), positive = lower error than model): " + "; ".join(parts) + ".")
    better, worse, none = _counts([r.ea_vs_baseline.effects[metric] for r in cell_rows])
    helps = f"EA helps in {len(better)} of {len(cell_rows)} (cell, source) pairs"
    if better:
        most = max((r for r in cell_rows if r.ea_vs_baseline.effects[metric].low > 0),
                   key=lambda r: r.ea_vs_baseline.effects[metric].pct)
        helps += f"{_span(better)[:-1]}; largest: {most.where})"
    by_state = []
    for state in sorted({r.cell.state_source for r in cell_rows}):
        _, hurt, _ = _counts([r.ea_vs_baseline.effects[metric] for r in cell_rows if r.cell.state_source == state])
        by_state.append(f"{len(hurt)} flying on the {state}{_span(hurt)}")
    text.append(f"EA vs baseline, trk. total RMSE: {helps}, hurts in {len(worse)} — {', '.join(by_state)} — and "
                f"makes no significant difference in {none}.")
    stops = [f"{r.where}: "
             + " / ".join(f"{stopped_text(r.modes[m].stopped, r.modes[m].runs)} {MODE_NAMES[m]}" for m in MODES)
             for r in cell_rows if any(r.modes[m].stopped for m in MODES)]
    text.append("Flights that stopped early (diverged; they stay in the means): " + ("; ".join(stops) or "none")
                + ".")
    return wrap(" ".join(text))

