"""The INDI study end to end on a tiny plan: 2 seeds, 0.5 s flights, a subset of cells, core backend.

Checks the plan against the issue's specification (cell count per source and preset), that every cell
has its table rows, that the page is stamped, that the CSV intervals equal an independent recomputation
from the per-flight rows, that every generated statement (verdicts, percentages, means, counts) agrees
with the CSVs, that the figures exist, and that a second run resumes without flying anything.
"""

from __future__ import annotations

import csv
import math
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from ea_analysis.indi_cells import Cell, default_cells
from ea_experiments.indi_study import StudyOptions, run_study
from scipy import stats

ROOT = Path(__file__).resolve().parents[4]
COMMAND = "./scripts/study.py --test-tiny"
SOURCE_LINE = re.compile(
    r"^\* `(?P<cell>[^`]+)`, (?P<mode>\w+): (?P<source>\w+) vs model, trk\. total: \*\*(?P<verdict>[^*]+)\*\*, "
    r"(?P<pct>[+-]\d+\.\d\d) % \[(?P<low>[+-]\d+\.\d\d), (?P<high>[+-]\d+\.\d\d)\] \((?P<n>\d+) paired seeds; "
    r"model (?P<model>[0-9.e+-]+) m, \w+ (?P<other>[0-9.e+-]+) m")
EA_LINE = re.compile(
    r"^\* `(?P<cell>[^`]+)`, (?P<source>\w+): \*\*(?P<verdict>EA [^*]+)\*\*, trk\. total (?P<pct>[+-]\d+\.\d\d) % "
    r"\[(?P<low>[+-]\d+\.\d\d), (?P<high>[+-]\d+\.\d\d)\] \((?P<n>\d+) paired seeds; baseline (?P<model>[0-9.e+-]+) "
    r"m, EA (?P<other>[0-9.e+-]+) m")
SUMMARY_LINE = re.compile(
    r"^\* \*\*(?P<source>\w+) vs model, trk\. total\*\*: over (?P<total>\d+) \(cell, mode\) comparisons \w+ is better "
    r"in (?P<better>\d+).*, worse in (?P<worse>\d+).*, not significantly different in (?P<same>\d+)")
EA_SUMMARY = re.compile(r"^\* \*\*EA vs baseline, trk\. total\*\*: over (?P<total>\d+) \(cell, source\) pairs EA helps "
                        r"in (?P<better>\d+).*, hurts in (?P<worse>\d+).*, makes no significant difference in "
                        r"(?P<same>\d+)")
EA_WORDS = {"better": "EA helps", "worse": "EA hurts", "same": "EA makes no significant difference"}


def tiny_cells() -> tuple[Cell, ...]:
    """Two sources on paper_text (matched, a mass mismatch, the force with estimate and truth) and paper_code."""

    def wanted(cell: Cell) -> bool:
        if cell.period_s != 20.0:
            return False
        if cell.preset == "paper_code":
            return cell.perturbation.name == "matched"
        names = ("matched", "mass_x1.2", "force_bx0.5N", "force_bx0.5N_dstates")
        return (cell.source in ("model", "sensor") and cell.perturbation.name in names
                and (cell.state_source == "estimate" or cell.perturbation.kind == "disturbance"))

    return tuple(cell for cell in default_cells() if wanted(cell))


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines()))


def section(text: str, title: str) -> str:
    """The page's text from the heading ``title`` to the next heading of the same level."""
    start = text.index(title)
    level = title.split(" ")[0]
    rest = text[start + len(title):]
    ends = [m.start() for m in re.finditer(rf"^{level} ", rest, flags=re.MULTILINE)]
    return rest[:ends[0]] if ends else rest


def interval(first: list[float], second: list[float]) -> tuple[float, float, float]:
    """Independent paired relative-improvement interval: 100 (a − b) / a per pair, t-interval of the mean."""
    a, b = np.array(first), np.array(second)
    values = (a - b) / a * 100.0
    mean = float(values.mean())
    low, high = stats.t.interval(0.95, values.size - 1, loc=mean, scale=stats.sem(values))
    return mean, float(low), float(high)


def sign_verdict(low: float, high: float) -> str:
    return "better" if low > 0 else "worse" if high < 0 else "same"


def close_to_printed(printed: str, value: float) -> bool:
    """A number printed with two decimals (or three significant digits) against the CSV's value."""
    if "." in printed and len(printed.split(".")[1]) == 2 and "e" not in printed:
        return abs(float(printed) - value) <= 0.005 + 1e-9
    return math.isclose(float(printed), value, rel_tol=5e-3)


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[StudyOptions, str]]:
    out = tmp_path_factory.mktemp("indi")
    options = StudyOptions(out=out / "results", page=out / "docs" / "indi.md", seeds=2, cycles=0.5 / 20.0,
                           cells=tiny_cells(), workers=2)
    printed: list[str] = []
    assert run_study(options, COMMAND, printed.append) == 0
    yield options, "\n".join(printed)


def test_plan_of_the_default_study_follows_the_issue() -> None:
    """3 sources × (matched, 8 mismatches, force, torque, force and torque with disturbance states) + 3 × (matched,
    force, torque) on truth at T = 20 s; matched and mass ±20 % at T = 10 s (3 sources) and on paper_code at 20 s
    and 10 s (no sensor: 2 sources)."""
    env = dict(os.environ, EA_BOOTSTRAPPED="1")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "study.py"), "--dry-run", "--seeds", "2"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    cells = 3 * 13 + 3 * 3 + 3 * 3 + 2 * 3 * 2
    assert f"study: {cells} cells, {cells * 2 * 2} flights" in done.stdout and "ETA" in done.stdout
    assert os.access(ROOT / "scripts" / "study.py", os.X_OK)


def test_page_stamp_cells_and_figures(study: tuple[StudyOptions, str]) -> None:
    options, printed = study
    text = options.page.read_text()
    assert f"Generated by `{COMMAND}` at git revision `" in text
    assert f"{len(options.cells)} cells, {len(options.cells) * 4} flights" in printed
    cells_section = section(text, "## Cells")
    sources_section = section(text, "## Each xdot source against model-based INDI")
    for cell in options.cells:
        head = (f"| {cell.preset} | {cell.period_s:g} | {cell.perturbation.name} | {cell.state_source} | "
                f"{cell.source} |")
        assert sum(line.startswith(head) for line in cells_section.splitlines()) == 1, head
        if cell.source != "model":
            for mode in ("baseline", "ea"):
                assert sum(line.startswith(f"{head} {mode} | 2 |") for line in sources_section.splitlines()) == 1
    assert "`paper_code`: xdot sources model, observer; sensor is not flown" in text
    assert "sensors.imu.accel_enabled = false" in text
    for name in ("error_vs_mismatch", "mass_mismatch", "disturbances"):
        figure = options.page.parent / "figures" / "indi" / f"{name}.png"
        assert figure.stat().st_size > 10_000
        assert f"](figures/indi/{name}.png)" in text


def test_csv_intervals_match_an_independent_recomputation(study: tuple[StudyOptions, str]) -> None:
    options, _ = study
    runs = read_csv(options.out / "runs.csv")
    assert len(runs) == len(options.cells) * 2 * 2
    value = {(r["label"], r["preset"], float(r["value"]), r["mode"], int(r["seed"])): float(r["trk_pos_rmse_m"])
             for r in runs}
    planned = {(c.label, c.preset, c.period_s) for c in options.cells}
    assert {(r["label"], r["preset"], float(r["period_s"])) for r in read_csv(options.out / "cells.csv")} == planned
    for row in read_csv(options.out / "cells.csv"):
        key = (row["label"], row["preset"], float(row["period_s"]))
        baseline = [value[(*key, "baseline", s)] for s in (0, 1)]
        ea = [value[(*key, "ea", s)] for s in (0, 1)]
        mean, low, high = interval(baseline, ea)
        assert float(row["improvement_trk_pos_rmse_m_pct"]) == pytest.approx(mean, abs=1e-9)
        assert float(row["improvement_trk_pos_rmse_m_low"]) == pytest.approx(low, abs=1e-9)
        assert float(row["improvement_trk_pos_rmse_m_high"]) == pytest.approx(high, abs=1e-9)
        assert float(row["baseline_trk_pos_rmse_m_mean"]) == pytest.approx(np.mean(baseline), rel=1e-12)
    for row in read_csv(options.out / "vs_model.csv"):
        model_label = "model/" + row["label"].split("/", 1)[1]
        key = (row["preset"], float(row["period_s"]), row["mode"])
        model = [value[(model_label, key[0], key[1], key[2], s)] for s in (0, 1)]
        other = [value[(row["label"], key[0], key[1], key[2], s)] for s in (0, 1)]
        mean, low, high = interval(model, other)
        assert float(row["vs_model_trk_pos_rmse_m_pct"]) == pytest.approx(mean, abs=1e-9)
        assert float(row["vs_model_trk_pos_rmse_m_low"]) == pytest.approx(low, abs=1e-9)
        assert float(row["vs_model_trk_pos_rmse_m_high"]) == pytest.approx(high, abs=1e-9)


def check_statement(match: re.Match[str], row: dict[str, str], prefix: str, words: dict[str, str]) -> None:
    """The printed verdict, percentages, seed count and means of one statement against its CSV row."""
    low, high = float(row[f"{prefix}_low"]), float(row[f"{prefix}_high"])
    assert match["verdict"] == words[sign_verdict(low, high)], match.group(0)
    assert close_to_printed(match["pct"], float(row[f"{prefix}_pct"]))
    assert close_to_printed(match["low"], low) and close_to_printed(match["high"], high)
    assert int(match["n"]) == int(row["paired_n"])
    assert close_to_printed(match["model"], float(row[f"{prefix}_reference_mean"]))
    assert close_to_printed(match["other"], float(row[f"{prefix}_other_mean"]))


def test_statements_agree_with_the_csv(study: tuple[StudyOptions, str]) -> None:
    options, _ = study
    findings = section(options.page.read_text(), "## Findings").splitlines()
    vs_model = {(r["cell"], r["mode"], r["source"]): r for r in read_csv(options.out / "vs_model.csv")}
    cells = {(r["cell"], r["source"]): r for r in read_csv(options.out / "cells.csv")}
    source_lines = [m for m in map(SOURCE_LINE.match, findings) if m]
    ea_lines = [m for m in map(EA_LINE.match, findings) if m]
    assert source_lines and len(source_lines) == len(vs_model) and len(ea_lines) == len(cells)
    source_words = {"better": "better", "worse": "worse", "same": "no significant difference"}
    for match in source_lines:
        check_statement(match, vs_model[(match["cell"], match["mode"], match["source"])], "vs_model_trk_pos_rmse_m",
                        source_words)
    for match in ea_lines:
        check_statement(match, cells[(match["cell"], match["source"])], "improvement_trk_pos_rmse_m", EA_WORDS)
    summaries = [m for m in map(SUMMARY_LINE.match, findings) if m]
    assert {m["source"] for m in summaries} == {"sensor", "observer"}
    for match in summaries:
        rows = [r for r in vs_model.values() if r["source"] == match["source"]]
        verdicts = [sign_verdict(float(r["vs_model_trk_pos_rmse_m_low"]), float(r["vs_model_trk_pos_rmse_m_high"]))
                    for r in rows]
        assert [int(match[k]) for k in ("total", "better", "worse", "same")] == [
            len(rows), verdicts.count("better"), verdicts.count("worse"), verdicts.count("same")]
    table = [line.split(" | ") for line in findings if line.startswith(("| sensor |", "| observer |"))]
    assert table
    for source, perturbation, state, total, stops, better, worse, same, _changes in table:
        rows = [r for r in vs_model.values() if (r["source"], r["perturbation"], r["state_source"]) ==
                (source.lstrip("| "), perturbation, state)]
        verdicts = [sign_verdict(float(r["vs_model_trk_pos_rmse_m_low"]), float(r["vs_model_trk_pos_rmse_m_high"]))
                    for r in rows]
        assert [int(total), int(better), int(worse), int(same)] == [
            len(rows), verdicts.count("better"), verdicts.count("worse"), verdicts.count("same")]
        flights = sum(int(r["paired_n"]) for r in rows)
        assert stops == (f"{sum(int(r['stopped']) for r in rows)} of {flights} / "
                         f"{sum(int(r['model_stopped']) for r in rows)} of {flights}")
    (ea_summary,) = [m for m in map(EA_SUMMARY.match, findings) if m]
    verdicts = [sign_verdict(float(r["improvement_trk_pos_rmse_m_low"]), float(r["improvement_trk_pos_rmse_m_high"]))
                for r in cells.values()]
    assert [int(ea_summary[k]) for k in ("total", "better", "worse", "same")] == [
        len(cells), verdicts.count("better"), verdicts.count("worse"), verdicts.count("same")]


def test_second_run_resumes_without_flying(study: tuple[StudyOptions, str]) -> None:
    options, _ = study
    stamps = {p: p.stat().st_mtime_ns for p in options.out.rglob("score.json")}
    assert len(stamps) == len(options.cells) * 4
    printed: list[str] = []
    assert run_study(options, COMMAND, printed.append) == 0
    assert f"({len(stamps)} already complete)" in printed[0]
    assert {p: p.stat().st_mtime_ns for p in options.out.rglob("score.json")} == stamps


def test_disturbance_state_cells_are_summarized_against_the_matched_cell(study: tuple[StudyOptions, str]) -> None:
    options, _ = study
    text = section(options.page.read_text(), "### The EKF with disturbance states")
    cells = {(r["source"], r["perturbation"]): r for r in read_csv(options.out / "cells.csv")
             if r["state_source"] == "estimate" and r["preset"] == "paper_text"}
    for source in ("model", "sensor"):
        line = next(line for line in text.splitlines() if line.startswith(f"* `paper_text T=20 force_bx0.5N_dstates "
                                                                         f"estimate`, {source}: "))
        ours, matched = cells[(source, "force_bx0.5N_dstates")], cells[(source, "matched")]
        ratios = [float(ours[f"{mode}_est_pos_rmse_m_mean"]) / float(matched[f"{mode}_est_pos_rmse_m_mean"])
                  for mode in ("baseline", "ea")]
        found = re.search(r"est\. pos (\S+)–(\S+)× the matched cell's over the modes \(target ≤ 1\.2×: (met|missed)\)",
                          line)
        assert found, line
        assert close_to_printed(found[1], min(ratios)) and close_to_printed(found[2], max(ratios))
        assert found[3] == ("met" if max(ratios) <= 1.2 else "missed")
        assert ("trk. total" in line) == (source != "model")


def test_a_fresh_clone_keeps_the_committed_rows_without_flying(study: tuple[StudyOptions, str],
                                                               tmp_path: Path) -> None:
    """Without the (uncommitted) recordings, the rows of runs.csv stand for their flights: nothing is flown and the
    CSVs come out the same; only the flights runs.csv lacks are flown."""
    options, _ = study
    clone = StudyOptions(out=tmp_path / "results", page=tmp_path / "docs" / "indi.md", seeds=2,
                         cycles=options.cycles, cells=options.cells, workers=2)
    clone.out.mkdir(parents=True)
    rows = (options.out / "runs.csv").read_text().splitlines()
    dropped = rows.pop(1)  # one flight missing from the committed CSV: the only one flown
    (clone.out / "runs.csv").write_text("\n".join(rows) + "\n")
    printed: list[str] = []
    assert run_study(clone, COMMAND, printed.append) == 0
    assert f"{len(rows) - 1} kept from" in printed[0] and "(0 already complete" in printed[0]
    flown = [str(p.parent.relative_to(clone.out / "runs")) for p in clone.out.rglob("score.json")]
    assert flown == [next(csv.DictReader([rows[0], dropped]))["name"]]
    for name in ("cells.csv", "vs_model.csv"):
        assert (clone.out / name).read_text() == (options.out / name).read_text(), name
