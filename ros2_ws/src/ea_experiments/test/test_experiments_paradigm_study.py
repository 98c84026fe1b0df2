"""The paradigms study end to end on a tiny plan (one filter and law, both awareness kinds, 3 seeds, 1.5 s flights,
core backend): the plan shares one baseline per (filter, law, setting, seed); the table's effects equal an
independent recomputation from the per-flight rows (ratio of means, its sign; Holm by hand); the page is stamped;
--pages-only rebuilds the same page from runs.csv, flying nothing; the CLI refuses an unknown kind by name."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ea_analysis.paradigm_cells import default_cells
from ea_analysis.paradigm_page import PageOptions, rebuild_page
from ea_experiments.paradigm_study import StudyOptions, plan_jobs, run_study
from scipy import stats

ROOT = Path(__file__).resolve().parents[4]


def test_the_full_plan_shares_baselines() -> None:
    cells = default_cells()
    jobs = plan_jobs(cells, list(range(20)))
    one_cycle = [c for c in cells if c.cycles == 1.0]
    assert len(one_cycle) == 3 * 2 * 2 * 3 and len(cells) == len(one_cycle) + 2
    baselines = [j for j in jobs if j.mode == "baseline"]
    assert len(baselines) == (3 * 2 * 3 + 2) * 20  # one per (filter, law, setting) and seed
    assert len(jobs) - len(baselines) == len(cells) * 20
    assert all(("controller.awareness" in dict(j.overrides)) == (j.mode == "ea") for j in jobs)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("paradigms")
    page = out / "docs" / "paradigms.md"
    cells = default_cells(["ekf"], ["indi"], periods_s=[1.5], long_setting=False)
    assert run_study(StudyOptions(out=out, page=page, seeds=3, cells=cells, workers=1, graph_check=0),
                     "./scripts/study.py --study paradigms --test-tiny", lambda _text: None) == 0
    return out, page


def test_tiny_study_effects_equal_a_recomputation(tiny: tuple[Path, Path]) -> None:
    out, page = tiny
    with open(out / "runs.csv", newline="") as handle:
        runs = list(csv.DictReader(handle))
    with open(out / "cells.csv", newline="") as handle:
        cells = list(csv.DictReader(handle))
    assert len(runs) == 9 and len(cells) == 2
    base = {r["seed"]: float(r["trk_pos_rmse_m"]) for r in runs if r["mode"] == "baseline"}
    p_values = []
    for cell in cells:
        ea = {r["seed"]: float(r["trk_pos_rmse_m"]) for r in runs
              if r["mode"] == "ea" and r["label"].endswith(cell["awareness"])}
        b, e = np.array([base[s] for s in sorted(base)]), np.array([ea[s] for s in sorted(base)])
        assert float(cell["effect_paper_pct"]) == pytest.approx(100 * (b.mean() - e.mean()) / b.mean(), rel=1e-12)
        assert float(cell["effect_per_seed_pct"]) == pytest.approx(float(np.mean(100 * (b - e) / b)), rel=1e-12)
        p = float(stats.ttest_rel(b, e).pvalue) if np.any(b != e) else 1.0
        assert float(cell["p_value"]) == pytest.approx(p, rel=1e-9)
        p_values.append(p)
    low, high = sorted(p_values)
    holm = {low: min(1.0, 2 * low), high: max(min(1.0, 2 * low), min(1.0, high))}
    for cell, p in zip(cells, p_values, strict=True):
        assert float(cell["p_holm"]) == pytest.approx(holm[p], rel=1e-9)
    text = page.read_text()
    assert "Command: `./scripts/study.py --study paradigms --test-tiny`" in text or "--test-tiny" in text.split("\n")[2]
    assert (page.parent / "figures" / "paradigms" / "ea_effect.png").stat().st_size > 10_000


def test_pages_only_rebuilds_the_same_page(tiny: tuple[Path, Path]) -> None:
    out, page = tiny
    before = page.read_text().splitlines()
    cells = default_cells(["ekf"], ["indi"], periods_s=[1.5], long_setting=False)
    assert rebuild_page(PageOptions(out=out, page=page, cells=cells), "rebuild", lambda _text: None) == 0
    after = [line for line in page.read_text().splitlines() if not line.startswith("* pages rebuilt from")]
    differing = [(a, b) for a, b in zip(before, after, strict=True) if a != b]
    assert len(differing) == 1 and "rebuild" in differing[0][1], differing  # the stamp's command only


def test_the_cli_names_an_unknown_kind() -> None:
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "study.py"), "--study", "paradigms", "--kinds",
                           "ekf", "pf", "--dry-run"], capture_output=True, text=True, check=False)
    assert done.returncode == 2 and "--kinds pf: allowed values: ekf, ukf, iekf" in done.stderr
