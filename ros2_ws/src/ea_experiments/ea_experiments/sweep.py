"""The paper's time-domain experiments as a sweep of jobs (planning). ROS-free.

A :class:`Job` is one flight: preset, reference (lemniscate period or lateral-step velocity), mode,
seed, duration and optional parameter overrides (for studies). :func:`plan` lists a sweep's jobs.
Running them is :mod:`ea_experiments.sweep_runner`'s business; the tables and pages made from their
rows are ``ea_analysis``'s (:mod:`ea_analysis.sweep_tables`, :mod:`ea_analysis.sweep_page`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from ea_analysis.run_rows import JobColumns, JsonValue, Overrides, OverrideValue, flight_parameters


@dataclass(frozen=True)
class Job:
    """One flight of a sweep."""

    preset: str
    reference: str  # lemniscate | lateral_step
    value: float  # period [s] for the lemniscate, step velocity [m/s] for the lateral step
    mode: str
    seed: int
    duration_s: float
    overrides: Overrides = field(default=())  # extra parameters (studies)
    label: str = ""  # study cell label ('' for the plain sweep)

    @property
    def name(self) -> str:
        """The job's run directory, relative to the sweep's runs/ (unique per job)."""
        tag = f"T{self.value:g}" if self.reference == "lemniscate" else f"vy{self.value:g}"
        cell = f"{self.label}/" if self.label else ""
        return f"{cell}{self.preset}/{self.reference}/{tag}/{self.mode}/seed{self.seed}"

    def parameters(self) -> dict[str, OverrideValue]:
        """The parameter overrides that make the preset this job's flight (``ea_analysis.run_rows``)."""
        return flight_parameters(self.reference, self.value, self.mode, self.seed, self.overrides)

    def row(self) -> JobColumns:
        """The job's own columns of a result row (the overrides as JSON: vectors as lists)."""
        overrides = {key: _json_value(value) for key, value in self.overrides}
        return JobColumns(name=self.name, preset=self.preset, reference=self.reference, value=self.value,
                          mode=self.mode, seed=self.seed, planned_duration_s=self.duration_s, label=self.label,
                          overrides=overrides)


def _json_value(value: OverrideValue) -> JsonValue:
    """An override as JSON holds it (a vector as a list)."""
    return list[JsonValue](value) if isinstance(value, tuple) else value


def plan(
    presets: Sequence[str], periods: Sequence[float], modes: Sequence[str], seeds: Sequence[int], cycles: float,
    awareness_velocities: Sequence[float] = (), awareness_duration_s: float = 8.0,
    overrides: Mapping[str, OverrideValue] | None = None, label: str = "",
) -> list[Job]:
    """Every job of a sweep, longest first (better packing on parallel workers)."""
    extra = tuple(sorted((overrides or {}).items()))
    jobs = [Job(p, "lemniscate", t, m, s, cycles * t, extra, label)
            for p in presets for t in periods for m in modes for s in seeds]
    jobs += [Job(p, "lateral_step", v, m, s, awareness_duration_s, extra, label)
             for p in presets for v in awareness_velocities for m in modes for s in seeds]
    return sorted(jobs, key=lambda j: (-j.duration_s, j.name))
