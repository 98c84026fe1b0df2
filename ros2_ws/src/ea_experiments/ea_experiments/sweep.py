"""The paper's time-domain experiments as a sweep: its jobs (planning) and its tables (aggregation). ROS-free.

A :class:`Job` is one flight: preset, reference (lemniscate period or lateral-step velocity), mode,
seed, duration and optional parameter overrides (for studies). :func:`plan` lists a sweep's jobs;
:func:`aggregate` turns the score rows of finished jobs into per-(preset, period) tables: mean ± std
per mode (flights that stopped early included, and counted: ``{mode}_stopped``) and the seed-paired
relative improvement of EA over baseline with its Student-t interval and the smallest effect the seeds
detect with 80 % power. :func:`read_csv` reads a committed ``runs.csv`` back into such rows (the
pages-only rebuild). Running the jobs is :mod:`ea_experiments.sweep_runner`'s business.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ea_analysis.statistics import (
    mean_interval,
    minimum_detectable_effect,
    relative_improvement_interval,
    relative_improvements,
    stopped_count,
)

PAPER_PERIODS = (46.3, 30.0, 20.0, 15.0, 10.0)
METRICS = ("est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_horizontal_rmse_m", "trk_vertical_rmse_m",
           "trk_yaw_rmse_deg", "perceived_trk_pos_rmse_m")
AWARENESS_VELOCITIES = (2.0, 5.0, 8.0)


@dataclass(frozen=True)
class Job:
    """One flight of a sweep."""

    preset: str
    reference: str  # lemniscate | lateral_step
    value: float  # period [s] for the lemniscate, step velocity [m/s] for the lateral step
    mode: str
    seed: int
    duration_s: float
    overrides: tuple[tuple[str, Any], ...] = field(default=())  # extra parameters (studies)
    label: str = ""  # study cell label ('' for the plain sweep)

    @property
    def name(self) -> str:
        """The job's run directory, relative to the sweep's runs/ (unique per job)."""
        tag = f"T{self.value:g}" if self.reference == "lemniscate" else f"vy{self.value:g}"
        cell = f"{self.label}/" if self.label else ""
        return f"{cell}{self.preset}/{self.reference}/{tag}/{self.mode}/seed{self.seed}"

    def parameters(self) -> dict[str, Any]:
        """The parameter overrides that make the preset this job's flight."""
        out: dict[str, Any] = {"controller.mode": self.mode, "seed": self.seed}
        if self.reference == "lemniscate":
            out.update({"reference.kind": "lemniscate", "reference.period_s": self.value,
                        "reference.mean_speed_mps": 0.0})
        else:
            out.update({"reference.kind": "lateral_step", "reference.step_velocity_mps": self.value})
        out.update(dict(self.overrides))
        return out

    def row(self) -> dict[str, Any]:
        """The job's own columns of a result row."""
        return {"name": self.name, "preset": self.preset, "reference": self.reference, "value": self.value,
                "mode": self.mode, "seed": self.seed, "planned_duration_s": self.duration_s, "label": self.label,
                "overrides": dict(self.overrides)}


def plan(
    presets: Sequence[str], periods: Sequence[float], modes: Sequence[str], seeds: Sequence[int], cycles: float,
    awareness_velocities: Sequence[float] = (), awareness_duration_s: float = 8.0,
    overrides: Mapping[str, Any] | None = None, label: str = "",
) -> list[Job]:
    """Every job of a sweep, longest first (better packing on parallel workers)."""
    extra = tuple(sorted((overrides or {}).items()))
    jobs = [Job(p, "lemniscate", t, m, s, cycles * t, extra, label)
            for p in presets for t in periods for m in modes for s in seeds]
    jobs += [Job(p, "lateral_step", v, m, s, awareness_duration_s, extra, label)
             for p in presets for v in awareness_velocities for m in modes for s in seeds]
    return sorted(jobs, key=lambda j: (-j.duration_s, j.name))


#: Score fields holding a recording's path: a CSV stores them relative to its own directory.
PATH_FIELDS = ("bag", "recording")


def _csv_value(key: str, value: Any, base: Path) -> Any:
    if isinstance(value, list | dict):
        return json.dumps(value)
    if key in PATH_FIELDS and isinstance(value, str) and Path(value).is_absolute():
        try:
            return Path(value).resolve().relative_to(base).as_posix()
        except ValueError:  # elsewhere on the machine: kept as it is
            return value
    return value


def write_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """One CSV row per dict (union of keys; lists/dicts as JSON; recording paths under the CSV's directory
    relative to it, so a committed CSV names no directory of the machine that made it)."""
    keys: list[str] = []
    for row in rows:
        keys += [k for k in row if k not in keys]
    path.parent.mkdir(parents=True, exist_ok=True)
    base = path.parent.resolve()
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=keys)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(k, v, base) for k, v in row.items()})
    return path


#: Columns of a runs CSV that hold text, kept as written ('' included); :func:`read_csv` parses the others.
TEXT_FIELDS = frozenset({"bag", "preset", "mode", "configured_mode", "reference", "stopped", "git_revision",
                         "recording", "backend", "name", "label"})
_INTEGER = re.compile(r"[+-]?\d+")


def _parsed(key: str, text: str) -> Any:
    """One CSV cell back as :func:`write_csv` got it: text columns as they are; JSON lists and dicts; True and
    False; integers; floats (``repr`` round trip, exact); '' as None; anything else as text."""
    if key in TEXT_FIELDS:
        return text
    if text == "":
        return None
    if text[0] in "[{":
        return json.loads(text)
    if text in ("True", "False"):
        return text == "True"
    if _INTEGER.fullmatch(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def read_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of a CSV written by :func:`write_csv` (a committed ``runs.csv``), with their types restored, so
    that aggregating them gives what aggregating the score rows gave (floats round-trip exactly)."""
    with open(path, newline="") as handle:
        return [{key: _parsed(key, text) for key, text in row.items()} for row in csv.DictReader(handle)]


def job_of(row: Mapping[str, Any]) -> Job:
    """The :class:`Job` a result row was flown for (its own columns, see :meth:`Job.row`)."""
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in dict(row.get("overrides") or {}).items()}
    return Job(str(row["preset"]), str(row["reference"]), float(row["value"]), str(row["mode"]), int(row["seed"]),
               float(row["planned_duration_s"]), tuple(sorted(overrides.items())), str(row.get("label") or ""))


def _values(runs: Sequence[Mapping[str, Any]], metric: str) -> list[float]:
    return [math.nan if r.get(metric) is None else float(r[metric]) for r in runs]


def paired(by_mode: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[tuple[Mapping[str, Any], Mapping[str, Any]]]:
    """(baseline, EA) score rows of the same seed (they share every random stream)."""
    ea = {r["seed"]: r for r in by_mode.get("ea", ())}
    return [(b, ea[b["seed"]]) for b in by_mode.get("baseline", ()) if b["seed"] in ea]


def compare_modes(group: Sequence[Mapping[str, Any]], metrics: Sequence[str] = METRICS) -> dict[str, Any]:
    """Mean ± std per mode and the paired EA-vs-baseline improvement (with power) for one cell of runs."""
    entry: dict[str, Any] = {}
    by_mode = {m: sorted((r for r in group if r["mode"] == m), key=lambda r: r["seed"]) for m in ("baseline", "ea")}
    for mode, runs in by_mode.items():
        entry[f"{mode}_n"] = len(runs)
        entry[f"{mode}_stopped"] = stopped_count(runs)  # diverged or stopped early: counted, and in the means
        entry[f"{mode}_stop_reason"] = next((str(r["stopped"]) for r in runs if r.get("stopped")), "")
        for metric in (*metrics, "saturation_fraction"):
            values = _values(runs, metric)
            entry[f"{mode}_{metric}_mean"] = float(np.mean(values)) if values else math.nan
            entry[f"{mode}_{metric}_std"] = float(np.std(values, ddof=1)) if len(values) > 1 else math.nan
    pairs = paired(by_mode)
    entry["paired_n"] = len(pairs)
    for metric in metrics:
        if not pairs:
            continue
        baseline, ea = _values([b for b, _ in pairs], metric), _values([e for _, e in pairs], metric)
        ci = relative_improvement_interval(baseline, ea)
        entry[f"improvement_{metric}_pct"] = ci.mean
        entry[f"improvement_{metric}_low"] = ci.low
        entry[f"improvement_{metric}_high"] = ci.high
        # Smallest true improvement (in %) these seeds detect with 80 % power, given the observed seed-to-seed
        # spread of the paired improvements.
        per_seed = relative_improvements(baseline, ea)
        spread = float(np.std(per_seed, ddof=1)) if per_seed.size > 1 else math.nan
        entry[f"detectable_{metric}_pct"] = minimum_detectable_effect(ci.n) * spread
    return entry


def aggregate(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (label, preset, period) of the lemniscate runs: speeds, mean ± std per metric and mode, paired CI."""
    out = []
    lemniscate = [r for r in rows if r["reference"] == "lemniscate"]
    for label, preset, period in sorted({(r.get("label", ""), r["preset"], r["value"]) for r in lemniscate},
                                        key=lambda key: (key[0], key[1], -key[2])):
        group = [r for r in lemniscate if (r.get("label", ""), r["preset"], r["value"]) == (label, preset, period)]
        entry: dict[str, Any] = {"label": label, "preset": preset, "period_s": period,
                                 "cycles": float(np.mean([r["planned_duration_s"] / period for r in group])),
                                 "mean_speed_mps": float(np.mean([r["mean_speed_mps"] for r in group])),
                                 "max_speed_mps": float(np.mean([r["max_speed_mps"] for r in group]))}
        entry.update(compare_modes(group))
        out.append(entry)
    return out


def nees_table(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per (preset, reference, value, mode): mean marginal NEES over runs (expected 6) and in-band fractions; the
    runs that stopped early are in the means and counted (``stopped``)."""
    out = []
    keys = sorted({(r["preset"], r["reference"], r["value"], r["mode"]) for r in rows
                   if r.get("nees_pose_nees_mean") is not None})
    for preset, reference, value, mode in keys:
        group = [r for r in rows if (r["preset"], r["reference"], r["value"], r["mode"]) == (preset, reference, value,
                                                                                             mode)]
        pose = mean_interval([r["nees_pose_nees_mean"] for r in group])
        twist = mean_interval([r["nees_twist_nees_mean"] for r in group])
        out.append({"preset": preset, "reference": reference, "value": value, "mode": mode, "runs": len(group),
                    "stopped": stopped_count(group),
                    "pose_nees": pose.mean, "twist_nees": twist.mean,
                    "pose_in_band": float(np.mean([r["nees_pose_in_band"] for r in group])),
                    "twist_in_band": float(np.mean([r["nees_twist_in_band"] for r in group]))})
    return out
