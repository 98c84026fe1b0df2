"""The per-flight rows of a sweep or study (``runs.csv``): their type, their CSV form, the flight they name.

A sweep's runner (``ea_experiments.sweep_runner``) scores every flight from its recording and adds the
columns of the job that flew it (:class:`JobColumns`); that is a :class:`RunRow`, one line of the
sweep's ``runs.csv``. :func:`write_csv` writes rows (these or any table's), :func:`read_runs_csv` reads
a committed ``runs.csv`` back with the types it was written with, so that aggregating the CSV gives what
aggregating the runner's rows gave (the ``--pages-only`` rebuilds). :func:`flight_parameters` is the one
place that says which parameters make a preset a given job's flight: the planner flies them, the pages
rebuild a flight's configuration from a row with them. ROS-free, flies nothing.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Literal, NotRequired, TypedDict, cast

from ea_analysis.scoring import JsonValue, ScoreRow

OverrideValue = bool | int | float | str | tuple[float, ...]
"""The value of one parameter override of a job (vectors as tuples, so that a job stays hashable)."""

Overrides = tuple[tuple[str, OverrideValue], ...]
"""A job's parameter overrides as sorted (name, value) pairs."""

Metric = Literal["est_pos_rmse_m", "est_yaw_rmse_deg", "trk_pos_rmse_m", "trk_horizontal_rmse_m",
                 "trk_vertical_rmse_m", "trk_yaw_rmse_deg", "perceived_trk_pos_rmse_m", "saturation_fraction",
                 "nees_twist_nees_mean"]
"""A per-flight score the tables average over seeds (a column of :class:`RunRow`)."""


class JobColumns(TypedDict):
    """The columns of the job that flew a flight (``ea_experiments.sweep.Job.row``): which flight it is."""

    name: str  # the run directory under runs/, unique per job
    preset: str
    reference: str  # lemniscate | lateral_step
    value: float  # period [s] for the lemniscate, step velocity [m/s] for the lateral step
    mode: str
    seed: int
    planned_duration_s: float
    label: str  # the study cell ('' for the plain sweep)
    overrides: dict[str, JsonValue]  # the job's extra parameters (studies)


class RunRow(ScoreRow, JobColumns):
    """One flight of a sweep or study: the score of its recording (``ea_analysis.scoring.ScoreRow``) and its job's
    columns, which name the flight (one line of runs.csv; a CSV cell of a score that is None is empty).
    ``wall_s``: the wall time of the flight when this invocation flew it (absent for a run read back)."""

    wall_s: NotRequired[float | None]


def nan_if_missing(value: float | None) -> float:
    """A score as a float: NaN for a missing one (None: not finite, or not scored)."""
    return math.nan if value is None else float(value)


def metric_value(row: RunRow, metric: Metric) -> float:
    """A score of a flight as a float (NaN when it is missing)."""
    return nan_if_missing(row.get(metric))


# ------------------------------------------------------------------------------------ the flight of a row


def flight_parameters(reference: str, value: float, mode: str, seed: int, overrides: Overrides = ()
                      ) -> dict[str, OverrideValue]:
    """The parameter overrides that make a preset the flight of a job: its mode and seed, its reference (a
    lemniscate of period ``value`` at the preset's geometry, or a lateral step of velocity ``value``), then the
    job's own ``overrides``."""
    out: dict[str, OverrideValue] = {"controller.mode": mode, "seed": seed}
    if reference == "lemniscate":
        out.update({"reference.kind": "lemniscate", "reference.period_s": value, "reference.mean_speed_mps": 0.0})
    else:
        out.update({"reference.kind": "lateral_step", "reference.step_velocity_mps": value})
    out.update(dict(overrides))
    return out


def row_overrides(row: JobColumns) -> Overrides:
    """A row's job overrides as a job holds them: sorted pairs, JSON lists back as tuples."""
    pairs: list[tuple[str, OverrideValue]] = []
    for key, value in (row.get("overrides") or {}).items():
        if isinstance(value, bool | int | float | str):
            pairs.append((key, value))
        elif isinstance(value, list) and all(isinstance(v, int | float) for v in value):
            pairs.append((key, tuple(float(v) for v in value if isinstance(v, int | float))))
        else:
            raise ValueError(f"{row['name']}: override {key} = {value!r} is not a parameter value")
    return tuple(sorted(pairs))


def row_flight_parameters(row: JobColumns) -> dict[str, OverrideValue]:
    """The parameter overrides a row's flight was flown with (see :func:`flight_parameters`)."""
    return flight_parameters(row["reference"], float(row["value"]), row["mode"], int(row["seed"]),
                             row_overrides(row))


# ------------------------------------------------------------------------------------ CSV


#: Score fields holding a recording's path: a CSV stores them relative to its own directory.
PATH_FIELDS = ("bag", "recording")
#: Columns of a runs CSV that hold text, kept as written ('' included); :func:`read_runs_csv` parses the others.
TEXT_FIELDS = frozenset({"bag", "preset", "mode", "configured_mode", "reference", "stopped", "git_revision",
                         "recording", "backend", "name", "label"})
_INTEGER = re.compile(r"[+-]?\d+")


def _csv_value(key: str, value: object, base: Path) -> object:
    """One cell as written: lists and dicts as JSON, a recording's absolute path under ``base`` relative to it."""
    if isinstance(value, list | dict):
        return json.dumps(value)
    if key in PATH_FIELDS and isinstance(value, str) and Path(value).is_absolute():
        try:
            return Path(value).resolve().relative_to(base).as_posix()
        except ValueError:  # elsewhere on the machine: kept as it is
            return value
    return value


def write_csv(rows: Sequence[Mapping[str, object]], path: Path) -> Path:
    """One CSV row per mapping (union of keys in first-seen order; lists/dicts as JSON; recording paths under
    the CSV's directory relative to it, so a committed CSV names no directory of the machine that made it)."""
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


def _parsed(key: str, text: str) -> JsonValue:
    """One CSV cell back as :func:`write_csv` got it: text columns as they are; JSON lists and dicts; True and
    False; integers; floats (``repr`` round trip, exact); '' as None; anything else as text."""
    if key in TEXT_FIELDS:
        return text
    if text == "":
        return None
    if text[0] in "[{":
        parsed: JsonValue = json.loads(text)
        return parsed
    if text in ("True", "False"):
        return text == "True"
    if _INTEGER.fullmatch(text):
        return int(text)
    try:
        return float(text)
    except ValueError:
        return text


def read_csv_cells(path: Path) -> list[dict[str, JsonValue]]:
    """The rows of any CSV written by :func:`write_csv`, every cell with its type restored."""
    with open(path, newline="") as handle:
        return [{key: _parsed(key, text) for key, text in row.items()} for row in csv.DictReader(handle)]


def read_runs_csv(path: Path) -> list[RunRow]:
    """The rows of a per-run CSV (a committed ``runs.csv``) with their types restored, so that aggregating them
    gives what aggregating the runner's rows gave (floats round-trip exactly)."""
    # The CSV holds what write_csv was given: the runner's RunRows (checked by the pages-only tests).
    return cast(list[RunRow], read_csv_cells(path))
