"""The claims' flight plan (issue 20), without flying: what it flies is what docs/claims.md says it flies.

Every flight without a label is a committed sweep flight whose row's own parameters (``row_flight_parameters``)
are the job's; the fix-rate jobs differ from the preset only in ``sensors.position.rate_hz``; the speed jobs'
periods give the stated mean speeds (the reference's own arc length); each job is planned once.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from ea_analysis.run_rows import row_flight_parameters
from ea_experiments.claims_flights import FIX_RATES_HZ, INERTIAL_SPEEDS_MPS, RATE_PARAMETER, plan_jobs
from ea_flight.flight_config import flight_config
from ea_reference.trajectories import lemniscate_mean_speed

ROOT = Path(__file__).resolve().parents[4]


def committed_rows() -> dict[str, dict[str, object]]:
    """results/runs.csv by run name (the columns row_flight_parameters reads)."""
    with open(ROOT / "results" / "runs.csv", newline="") as handle:
        return {r["name"]: {"name": r["name"], "reference": r["reference"], "value": float(r["value"]),
                            "mode": r["mode"], "seed": int(r["seed"]), "overrides": json.loads(r["overrides"] or "{}")}
                for r in csv.DictReader(handle)}


def test_the_plan_flies_each_job_once_and_reflies_committed_rows_exactly() -> None:
    jobs = plan_jobs(5)
    assert len({j.name for j in jobs}) == len(jobs)
    committed = committed_rows()
    plain = [j for j in jobs if not j.label]
    assert plain and all(j.name in committed for j in plain)
    for job in plain:
        assert row_flight_parameters(committed[job.name]) == job.parameters()  # type: ignore[arg-type]
    rates = [j for j in jobs if j.label.startswith("fix")]
    assert sorted({dict(j.overrides)[RATE_PARAMETER] for j in rates}) == sorted(r for r in FIX_RATES_HZ if r != 10.0)
    assert len(rates) == 3 * 2 * 5 and all(j.preset == "paper_text" and j.value == 10.0 for j in rates)
    assert flight_config("paper_text").sensors.position.rate_hz == 10.0  # so the 10 Hz point is the committed one


def test_the_speed_jobs_fly_the_stated_mean_speeds() -> None:
    amplitude = flight_config("paper_text").reference.amplitude_xyz
    speeds = sorted(lemniscate_mean_speed(j.value, amplitude) for j in plan_jobs(3) if j.label.startswith("speed"))
    assert speeds == pytest.approx(list(INERTIAL_SPEEDS_MPS), abs=1e-3)
