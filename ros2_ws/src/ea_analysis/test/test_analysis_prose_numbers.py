"""Every number the README states about results agrees with the committed per-run CSVs (issue 23 §7).

The README's results summary is generated (blocks between markers, rewritten by ``./scripts/sweep.py``,
``./scripts/sweep.py --study paper-length`` and ``./scripts/study.py``, also with ``--pages-only``); this
test parses each of its sentences and recomputes every number independently from ``results/**/runs.csv``
(the csv module, numpy and scipy's Student t; not ``ea_analysis``): flight counts, seed-paired EA-vs-baseline
intervals and their verdicts, estimation ranges, where the paper's figure lies inside our interval, the
source-vs-model comparisons of the INDI study and every count of flights that stopped early. It also
checks the hand-written README sentences that quote result CSVs (the speeds flown, the lateral step's
demand). A number edited by hand, or a CSV re-flown without its pages, fails here. Printed numbers are
checked as roundings: |printed − value| ≤ half a unit of the last printed digit. ROS-free, no flights.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections import defaultdict
from functools import cache
from pathlib import Path
from typing import TypedDict

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[4]
README = ROOT / "README.md"
RESULTS = ROOT / "results"
PAPER_TABLE = ROOT / "ros2_ws" / "src" / "ea_model" / "ea_model" / "data" / "table_tracking_rmse.csv"
MODES = ("baseline", "ea")
NUMBER = r"[−+-]?\d+(?:\.\d+)?"


# ------------------------------------------------------------------------------------ reading


def block(name: str, text: str | None = None) -> str:
    """The README's generated block ``name``, its lines joined by single spaces."""
    text = README.read_text() if text is None else text
    match = re.search(rf"<!-- generated block {name}:[^\n]*-->\n(.*?)\n<!-- end of generated block {name} -->",
                      text, flags=re.DOTALL)
    assert match, f"README.md has no generated block {name!r}"
    return " ".join(match.group(1).split())


def value(printed: str) -> float:
    return float(printed.replace("−", "-"))


def rounds_to(printed: str, exact: float) -> bool:
    """Whether ``printed`` is ``exact`` rounded to the digits it shows."""
    digits = len(printed.split(".")[1]) if "." in printed else 0
    return abs(value(printed) - exact) <= 0.5 * 10.0**-digits * (1 + 1e-9) + 1e-12


class Run(TypedDict):
    """The columns of one flight of a committed runs.csv that this test reads (read with the csv module only)."""

    label: str
    preset: str
    reference: str
    value: float
    mode: str
    seed: int
    planned: float
    stopped: bool
    trk: float
    est: float
    mean_speed: float
    max_speed: float


@cache
def runs(study: str) -> tuple[Run, ...]:
    """The per-run CSV of ``study`` ('' = the sweep, 'paper_length', 'indi'), the columns this test reads."""
    path = RESULTS / study / "runs.csv" if study else RESULTS / "runs.csv"
    out = []
    with open(path, newline="") as handle:
        for row in csv.DictReader(handle):
            out.append(Run(label=row["label"], preset=row["preset"], reference=row["reference"],
                           value=float(row["value"]), mode=row["mode"], seed=int(row["seed"]),
                           planned=float(row["planned_duration_s"]), stopped=bool(row["stopped"]),
                           trk=float(row["trk_pos_rmse_m"]), est=float(row["est_pos_rmse_m"]),
                           mean_speed=float(row["mean_speed_mps"]), max_speed=float(row["max_speed_mps"])))
    return tuple(out)


@cache
def paper() -> dict[tuple[float, str], dict[str, float]]:
    lines = [line for line in PAPER_TABLE.read_text().splitlines() if not line.startswith("#")]
    return {(float(r["period_s"]), r["controller"]): {k: float(v) for k, v in r.items() if k != "controller"}
            for r in csv.DictReader(lines)}


Runs = tuple[Run, ...]


@cache
def cells_of(study: str) -> dict[tuple[str, str, str, float, str], Runs]:
    """{(label, preset, reference, value, mode): runs by seed} of ``study``."""
    out: dict[tuple[str, str, str, float, str], list[Run]] = defaultdict(list)
    for row in runs(study):
        out[(row["label"], row["preset"], row["reference"], row["value"], row["mode"])].append(row)
    return {key: tuple(sorted(group, key=lambda r: r["seed"])) for key, group in out.items()}


def cell(study: str, preset: str, period: float, mode: str, label: str = "", reference: str = "lemniscate") -> Runs:
    """The runs of one mode in one cell, by seed (AssertionError for a cell that was not flown)."""
    out = cells_of(study).get((label, preset, reference, period, mode))
    assert out, f"no runs of {label or preset} {reference} {period:g} {mode}"
    return out


_PAIRED: dict[tuple[int, int, str], tuple[float, float, float]] = {}


def paired(reference: Runs, other: Runs, key: str) -> tuple[float, float, float]:
    """Seed-paired 100 (reference − other) / reference: mean and Student-t 95 % interval (memoized: the runs are
    the cached tuples of :func:`cells_of`)."""
    memo = (id(reference), id(other), key)
    if memo not in _PAIRED:
        _PAIRED[memo] = _paired(reference, other, key)
    return _PAIRED[memo]


def _paired(reference: Runs, other: Runs, key: str) -> tuple[float, float, float]:
    theirs = {r["seed"]: r[key] for r in reference}
    ours = {r["seed"]: r[key] for r in other}
    seeds = sorted(set(theirs) & set(ours))
    values = np.array([100.0 * (theirs[s] - ours[s]) / theirs[s] for s in seeds])
    half = stats.t.ppf(0.975, values.size - 1) * values.std(ddof=1) / math.sqrt(values.size)
    return float(values.mean()), float(values.mean() - half), float(values.mean() + half)


def mean_interval(values: list[float]) -> tuple[float, float, float]:
    data = np.array(values)
    half = stats.t.ppf(0.975, data.size - 1) * data.std(ddof=1) / math.sqrt(data.size)
    return float(data.mean()), float(data.mean() - half), float(data.mean() + half)


def verdict(low: float, high: float) -> str:
    return "better" if low > 0 else "worse" if high < 0 else "none"


def span(text: str | None) -> list[float]:
    """'+63 % to +86 %' or '+0.26 %' → the printed numbers."""
    return [] if not text else [value(v) for v in re.findall(NUMBER, text)]


def check_span(text: str | None, values: list[float]) -> None:
    printed = [] if not text else re.findall(NUMBER, text)
    if not values:
        assert not printed, text
        return
    ends = [min(values), max(values)] if len(values) > 1 else [values[0]]
    assert len(printed) == len(ends) and all(rounds_to(p, v) for p, v in zip(printed, ends, strict=True)), \
        (text, ends)


# ------------------------------------------------------------------------------------ the sweep pages


def check_sweep_block(text: str, study: str) -> None:
    """Every number of a sweep page's README block against the runs of ``study``."""
    rows = runs(study)
    lemniscate = [r for r in rows if r["reference"] == "lemniscate"]
    presets = sorted({r["preset"] for r in lemniscate})
    periods = sorted({r["value"] for r in lemniscate}, reverse=True)

    head = re.search(r"(\d+) flights \((\d+) periods × (\d+) presets × (\d+) modes × (\d+) seeds × ([\d.]+) cycles?"
                     r"(?:, plus lateral steps at ([\d., ]+) m/s)?\), (\d+) s simulated", text)
    assert head, text
    assert int(head[1]) == len(rows) and int(head[2]) == len(periods) and int(head[3]) == len(presets)
    assert int(head[4]) == len({r["mode"] for r in lemniscate}) and int(head[5]) == len({r["seed"] for r in rows})
    assert {round(r["planned"] / r["value"], 6) for r in lemniscate} == {float(head[6])}
    steps = sorted({r["value"] for r in rows if r["reference"] == "lateral_step"})
    assert (head[7] is None and not steps) or [float(v) for v in head[7].split(",")] == steps
    assert rounds_to(head[8], sum(r["planned"] for r in rows))
    checks = json.loads((RESULTS / study / "graph_check.json").read_text())
    graph = re.search(r"a graph check \((\d+) flights re-flown through the node graph: (every score field identical|"
                      r"(\d+) differ)\)", text)
    assert graph and int(graph[1]) == len(checks), (graph, len(checks))
    differing = sum(1 for c in checks if c["differing"])
    assert (graph[3] is None and not differing) or int(graph[3] or 0) == differing > 0, graph[2]

    # headline: in how many periods the paper's EA tracking improvement lies inside our paired interval
    headline = dict((p, (int(k), int(n))) for k, n, p in re.findall(r"(\d+) of (\d+) periods for `(\w+)`", text))
    assert set(headline) == set(presets)
    for preset in presets:
        inside = 0
        for period in periods:
            b, e = paper()[(period, "baseline")]["trk_pos_rmse_m"], paper()[(period, "ea")]["trk_pos_rmse_m"]
            _, low, high = paired(cell(study, preset, period, "baseline"), cell(study, preset, period, "ea"), "trk")
            inside += low <= 100 * (b - e) / b <= high
        assert headline[preset] == (inside, len(periods)), preset

    # EA vs baseline per preset: every significant period with its interval, the rest with the largest |mean|
    effects = re.search(r"EA vs baseline, true tracking RMSE \([^)]*\): (.*?)\. Estimation error", text)
    assert effects, text
    parts = re.split(r"`(paper_\w+)` ", effects[1])[1:]
    assert sorted(parts[::2]) == presets
    for preset, sentence in zip(parts[::2], parts[1::2], strict=True):
        seen = set()
        for word, cells in re.findall(r"(better|worse) at ((?:T = [\d.]+ s \([^)]*\)(?:, )?)+)", sentence):
            for period, mean, low, high in re.findall(
                    rf"T = ([\d.]+) s \(({NUMBER}) % \[({NUMBER}), ({NUMBER})\]\)", cells):
                exact = paired(cell(study, preset, float(period), "baseline"), cell(study, preset, float(period), "ea"),
                               "trk")
                assert verdict(exact[1], exact[2]) == word, (preset, period, exact)
                assert all(rounds_to(p, x) for p, x in zip((mean, low, high), exact, strict=True)), (preset, period)
                seen.add(float(period))
        quiet = re.search(rf"no significant difference at T = ([\d., ]+) s \(\|mean\| ≤ ({NUMBER}) %\)", sentence)
        rest = [float(p) for p in quiet[1].split(",")] if quiet else []
        assert sorted(seen | set(rest), reverse=True) == periods and not seen & set(rest), (preset, sentence)
        if quiet:
            others = [paired(cell(study, preset, p, "baseline"), cell(study, preset, p, "ea"), "trk") for p in rest]
            assert all(verdict(low, high) == "none" for _, low, high in others), (preset, others)
            assert rounds_to(quiet[2], max(abs(m) for m, _, _ in others)), (preset, quiet[2])

    # estimation error: ranges of the per-cell means (mm), ours and the paper's, and EA's largest change
    for preset, low, high in re.findall(rf"`(\w+)` ({NUMBER})–({NUMBER}) mm", text):
        means = [1000 * float(np.mean([r["est"] for r in cell(study, preset, p, m)])) for p in periods for m in MODES]
        assert rounds_to(low, min(means)) and rounds_to(high, max(means)), (preset, low, high, means)
    theirs = [paper()[(p, m)]["est_pos_rmse_mm"] for p in periods for m in MODES]
    found = re.search(rf"the paper ({NUMBER})–({NUMBER}) mm", text)
    assert found and rounds_to(found[1], min(theirs)) and rounds_to(found[2], max(theirs))
    largest = max(abs(paired(cell(study, s, p, "baseline"), cell(study, s, p, "ea"), "est")[0])
                  for s in presets for p in periods)
    found = re.search(rf"EA changes it by at most ({NUMBER}) % \(\|paired mean\|\) in every cell \(the paper: "
                      rf"({NUMBER}) … ({NUMBER}) %\)", text)
    assert found and rounds_to(found[1], largest), (found, largest)
    gains = [100 * (paper()[(p, "baseline")]["est_pos_rmse_mm"] - paper()[(p, "ea")]["est_pos_rmse_mm"])
             / paper()[(p, "baseline")]["est_pos_rmse_mm"] for p in periods]
    assert rounds_to(found[2], min(gains)) and rounds_to(found[3], max(gains))

    # where the paper's tracking figure lies inside our 95 % interval of the mean
    where = re.search(r"lies inside our 95 % interval of the mean in: (.*?)\. Flights that stopped", text)
    assert where, text
    expected = set()
    for preset in presets:
        for period in periods:
            for mode in MODES:
                mean, low, high = mean_interval([r["trk"] for r in cell(study, preset, period, mode)])
                if low <= paper()[(period, mode)]["trk_pos_rmse_m"] <= high:
                    expected.add((preset, period, mode))
    listed = re.findall(rf"`(\w+)` T = ([\d.]+) s (baseline|ea) \(ours ({NUMBER}) m \[({NUMBER}), ({NUMBER})\], "
                        rf"the paper ({NUMBER}) m\)", where[1])
    assert {(p, float(t), m) for p, t, m, *_ in listed} == expected, (where[1], expected)
    assert (where[1] == "no cell") == (not expected)
    for preset, period, mode, mean, low, high, reported in listed:
        exact = mean_interval([r["trk"] for r in cell(study, preset, float(period), mode)])
        assert all(rounds_to(p, x) for p, x in zip((mean, low, high), exact, strict=True)), (preset, period, mode)
        assert rounds_to(reported, paper()[(float(period), mode)]["trk_pos_rmse_m"])

    # every cell with flights that stopped early, and nothing else
    stops = re.search(r"Flights that stopped early \(diverged; they stay in the means\): (.*)\.$", text)
    assert stops, text
    found_stops = {(p, "lemniscate", float(t)): (int(a), int(b), int(c), int(d)) for p, t, a, b, c, d in re.findall(
        r"`(\w+)` T = ([\d.]+) s: (\d+) of (\d+) baseline / (\d+) of (\d+) EA", stops[1])}
    found_stops |= {(p, "lateral_step", float(v)): (int(a), int(b), int(c), int(d)) for p, v, a, b, c, d in
                    re.findall(r"`(\w+)` lateral step v_y = ([\d.]+) m/s: (\d+) of (\d+) baseline / (\d+) of (\d+) EA",
                               stops[1])}
    expected_stops = {}
    for key in {(r["preset"], r["reference"], r["value"]) for r in rows if r["stopped"]}:
        counts = []
        for mode in MODES:
            group = cell(study, key[0], key[2], mode, reference=key[1])
            counts += [sum(r["stopped"] for r in group), len(group)]
        expected_stops[key] = tuple(counts)
    assert found_stops == expected_stops
    assert (stops[1] == "none") == (not expected_stops)


# ------------------------------------------------------------------------------------ the INDI study


@cache
def indi_cells() -> dict[tuple[str, float, str, str, str], dict[str, Runs]]:
    """{(preset, period, source, perturbation, state source): {mode: runs by seed}} of the INDI study."""
    out: dict[tuple[str, float, str, str, str], dict[str, Runs]] = defaultdict(dict)
    for label, preset, period in {(r["label"], r["preset"], r["value"]) for r in runs("indi")}:
        source, perturbation, state = label.split("/")
        for mode in MODES:
            out[(preset, period, source, perturbation, state)][mode] = cell("indi", preset, period, mode, label)
    return out


def kind(perturbation: str) -> str:
    if perturbation == "matched":
        return "the model matched"
    if perturbation.startswith("mass_"):
        return "the controller's mass off"
    if perturbation.startswith(("force_", "torque_")):
        return "a disturbance"
    return "its inertia, drag or thrust constant off"


def check_indi_block(text: str) -> None:
    """Every number of the INDI study's README block against its runs."""
    rows = runs("indi")
    cells = indi_cells()
    head = re.search(r"(\d+) flights in (\d+) \(cell, ẋ̂ source\) pairs × (\d+) modes × (\d+) seeds", text)
    assert head, text
    assert (int(head[1]), int(head[2]), int(head[3]), int(head[4])) == (
        len(rows), len(cells), len({r["mode"] for r in rows}), len({r["seed"] for r in rows}))

    # each source against model-based INDI in the same cell and mode, grouped by the kind of perturbation
    comparisons: dict[tuple[str, str], list[tuple[float, float, float]]] = defaultdict(list)
    for (preset, period, source, perturbation, state), by_mode in cells.items():
        reference = cells.get((preset, period, "model", perturbation, state))
        if source == "model" or reference is None:
            continue
        for mode in MODES:
            comparisons[(kind(perturbation), preset)].append(paired(reference[mode], by_mode[mode], "trk"))
    found = re.findall(r"(the controller's mass off|its inertia, drag or thrust constant off|the model matched|"
                       r"a disturbance), `(\w+)`: better in (\d+) of (\d+)(?: \(([^)]*)\))?, worse in (\d+)"
                       r"(?: \(([^)]*)\))?", text)
    assert {(k, p) for k, p, *_ in found} == set(comparisons), found
    for title, preset, better, total, better_span, worse, worse_span in found:
        exact = comparisons[(title, preset)]
        gains = [m for m, low, high in exact if verdict(low, high) == "better"]
        losses = [m for m, low, high in exact if verdict(low, high) == "worse"]
        assert (int(better), int(total), int(worse)) == (len(gains), len(exact), len(losses)), (title, preset)
        check_span(better_span, gains)
        check_span(worse_span, losses)

    # EA against baseline per (cell, source)
    effects = {key: paired(by_mode["baseline"], by_mode["ea"], "trk") for key, by_mode in cells.items()}
    ea = re.search(r"EA helps in (\d+) of (\d+) \(cell, source\) pairs(?: \(([^;]*); largest: `([^`]*)`, (\w+)\))?, "
                   r"hurts in (\d+) — (.*?) — and makes no significant difference in (\d+)\.", text)
    assert ea, text
    helps = {k: m for k, (m, low, high) in effects.items() if verdict(low, high) == "better"}
    hurts = {k: m for k, (m, low, high) in effects.items() if verdict(low, high) == "worse"}
    assert (int(ea[1]), int(ea[2]), int(ea[6]), int(ea[8])) == (
        len(helps), len(effects), len(hurts), len(effects) - len(helps) - len(hurts))
    check_span(ea[3], list(helps.values()))
    if helps:
        best = max(helps, key=lambda k: helps[k])
        assert ea[4] == f"{best[0]} T={best[1]:g} {best[3]} {best[4]}" and ea[5] == best[2], (ea[4], ea[5], best)
    by_state = re.findall(r"(\d+) flying on the (\w+)(?: \(([^)]*)\))?", ea[7])
    assert {s for _, s, _ in by_state} == {k[4] for k in effects}
    for count, state, printed in by_state:
        chosen = [m for k, m in hurts.items() if k[4] == state]
        assert int(count) == len(chosen), state
        check_span(printed, chosen)

    # every (cell, source) with flights that stopped early, and nothing else
    stops = re.search(r"Flights that stopped early \(diverged; they stay in the means\): (.*)\.$", text)
    assert stops, text
    listed = {(c, s): (int(a), int(b), int(x), int(y)) for c, s, a, b, x, y in re.findall(
        r"`([^`]*)`, (\w+): (\d+) of (\d+) baseline / (\d+) of (\d+) EA", stops[1])}
    expected = {}
    for (preset, period, source, perturbation, state), by_mode in cells.items():
        counts = [v for m in MODES for v in (sum(r["stopped"] for r in by_mode[m]), len(by_mode[m]))]
        if counts[0] or counts[2]:
            expected[(f"{preset} T={period:g} {perturbation} {state}", source)] = tuple(counts)
    assert listed == expected
    assert (stops[1] == "none") == (not expected)


# ------------------------------------------------------------------------------------ hand-written sentences


def test_readme_speeds_flown_match_the_runs() -> None:
    """'a 2R×R×R lemniscate (R = 5 m) at T = … s has mean speeds … m/s (max … m/s)': paper_text's flown speeds."""
    text = " ".join(README.read_text().split())
    found = re.search(r"lemniscate \(R = 5 m\) at T = ([\d., ]+) s has mean speeds ([\d., ]+) m/s \(max ([\d., ]+) "
                      r"m/s\)", text)
    assert found, "README: the sentence on the speeds flown is gone"
    rows = [r for r in runs("") if r["preset"] == "paper_text" and r["reference"] == "lemniscate"]
    for period, mean, peak in zip(*(group.split(", ") for group in found.groups()), strict=True):
        flown = [r for r in rows if r["value"] == float(period)]
        assert flown, period
        assert rounds_to(mean, float(np.mean([r["mean_speed"] for r in flown]))), (period, mean)
        assert rounds_to(peak, float(np.mean([r["max_speed"] for r in flown]))), (period, peak)


def test_readme_lateral_step_demand_matches_the_awareness_table() -> None:
    """'the vehicle can hold ≈ … m/s² sideways …, while the awareness step's 0.5 s edges ask …, … and … m/s² at
    v_y = 2, 5, 8 m/s': paper_text's rows of results/awareness.csv."""
    text = " ".join(README.read_text().split())
    found = re.search(r"can hold ≈ ([\d.]+) m/s² sideways at constant altitude, while the awareness step's "
                      r"0\.5 s edges ask ([\d.]+), ([\d.]+) and ([\d.]+) m/s² at v_y = ([\d.]+), ([\d.]+), "
                      r"([\d.]+) m/s", text)
    assert found, "README: the sentence on the lateral step's demand is gone"
    with open(RESULTS / "awareness.csv", newline="") as handle:
        table = {float(r["value"]): r for r in csv.DictReader(handle) if r["preset"] == "paper_text"}
    for velocity, demand in zip(found.groups()[4:], found.groups()[1:4], strict=True):
        assert rounds_to(demand, float(table[float(velocity)]["peak_demand_mps2"])), (velocity, demand)
        assert rounds_to(found[1], float(table[float(velocity)]["available_mps2"])), velocity


BLOCKS = (("results", ""), ("paper_length", "paper_length"), ("indi", "indi"))


def check_block(name: str, study: str, text: str) -> None:
    check_indi_block(text) if name == "indi" else check_sweep_block(text, study)


@pytest.mark.parametrize(("name", "study"), BLOCKS)
def test_generated_summary_numbers_match_the_runs(name: str, study: str) -> None:
    check_block(name, study, block(name))


#: Numbers of the blocks that are words, not results ("95 % intervals", "±20 %").
NOT_RESULTS = re.compile(r"95 %|±20 %")


@pytest.mark.parametrize(("name", "study"), BLOCKS)
def test_every_number_of_the_summary_is_checked(name: str, study: str) -> None:
    """Change any one number of a block (as a hand edit would) and its check fails: none goes unchecked."""
    text = block(name)
    words = [m.span() for m in NOT_RESULTS.finditer(text)]
    unchecked = []
    for match in re.finditer(r"\d+(?:\.\d+)?", text):
        if any(a <= match.start() < b for a, b in words) or text[match.start() - 1:match.start()] in ("_", "x", "T="):
            continue  # a cell's name (`mass_x1.2`, `T=20`) is checked as a name, not as a number
        digits = match.group()
        changed = digits[:-1] + str((int(digits[-1]) + 1) % 10)
        try:
            check_block(name, study, text[:match.start()] + changed + text[match.end():])
        except AssertionError:
            continue
        unchecked.append(f"…{text[max(0, match.start() - 40):match.end() + 10]}…")
    assert not unchecked, "numbers no check reads: " + "; ".join(unchecked)
