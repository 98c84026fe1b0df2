"""Score a recorded flight (ROS-free): the paper's RMSE columns and more, the same for a bag and a record.

``score_recording(path)`` accepts a run dir, a bag dir or a core run's record file; it reads the
recording once (``ea_analysis.recording.read_recording``: for a bag, one pass over its messages) and
scores it with ``score_record``, which needs only the FlightRecord: the flight's configuration comes
from the resolved params file the record carries (``params_text``; in a bag, MCAP metadata
``ea_run_config``), the preset and overrides from ``ea_flight.flight_config.closest_preset``.

What is scored (formulas in :mod:`ea_analysis.metrics`, :mod:`ea_analysis.consistency`):
est = ground truth vs /odom (x̃), trk = ground truth vs /reference (true ε), perceived = /odom vs
/reference (ε̂, eq:err_perc); position errors also split into world x–y (horizontal) and z
(vertical). The marginal NEES of pose and twist (``nees_*``), Σ̄ statistics and EA's command change
from the controller's diagnostics vector, the saturated and thrust-capped fractions and the largest
load factor. The flight is split into contiguous segments of the per-step mode (an in-flight switch
gives ``mode: mixed`` and one segment per side). Fault windows (``sim.faults`` of the stored
configuration) are listed under ``faults`` with the RMSEs inside each window, and ``outside_faults``
holds the RMSEs over the steps outside every window. ``skip_s`` drops the rows before it from every
score (segments and fault windows included). Non-finite numbers are reported as None (JSON null).

The score is a :class:`ScoreRow` (a TypedDict: every field named and typed, its nested entries
:class:`SegmentScore`, :class:`ModeSwitch`, :class:`FaultScore`, :class:`OutsideFaults` and
:class:`ParameterEvent`), JSON-ready as it is: plain Python numbers, lists and None only.

Graph and core give the same score for the same flight in every field but
:data:`RECORDING_SPECIFIC_FIELDS`: those only one kind of recording has (its path, backend and
schema version, a bag's message counts and parameter events, the manifest's wall-clock figures).

Scoring imports neither numba nor scipy nor rclpy (plain numpy throughout): ``scripts/score.py`` on a 20 s
flight is a ~1 s process.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import Enum
from itertools import pairwise
from pathlib import Path
from typing import TypedDict, cast

import numpy as np
from ea_controller.diagnostics import (
    D_DET_CORRELATION,
    D_EA_CHANGE,
    D_RHO_VV_MAX,
    D_RHO_VV_MEAN,
    D_RHO_VW_MAX,
    D_RHO_VW_MEAN,
    D_RHO_WW_MAX,
    D_RHO_WW_MEAN,
    D_THRUST_CAPPED,
)
from ea_flight.flight_config import FlightConfig, closest_preset
from ea_flight.record import RECORD_SCHEMA_VERSION, Backend, FlightRecord
from ea_model.config import ConfigError
from ea_model.faults import fault_windows

from ea_analysis.consistency import record_block_nees, summarize_consistency
from ea_analysis.metrics import FlightErrors, RmseScores, flight_duration, flight_errors, max_load_factor, rmse_scores
from ea_analysis.recording import RecordingError, RecordingInfo, read_recording, stored_config

# ------------------------------------------------------------------------------------ the score row

#: A JSON value (what ``overrides`` holds: the flight parameters that differ from the preset).
JsonValue = bool | int | float | str | list["JsonValue"] | dict[str, "JsonValue"] | None


class SegmentScore(TypedDict):
    """One contiguous segment of the per-step controller mode: its span [from_s, to_s) and RMSEs."""

    mode: str  # "ea" or "baseline"
    from_s: float
    to_s: float
    samples: int  # rows of the segment kept (after skip_s)
    est_pos_rmse_m: float | None
    trk_pos_rmse_m: float | None
    trk_yaw_rmse_deg: float | None


#: An in-flight mode switch (``from`` is a keyword: the functional TypedDict syntax).
ModeSwitch = TypedDict("ModeSwitch", {"at_s": float, "from": str, "to": str})


class FaultScore(TypedDict):
    """One fault window of ``sim.faults``: [from_s, to_s) and the RMSEs over the kept rows inside it."""

    kind: str  # an ea_model.faults.FaultKind value
    from_s: float
    to_s: float
    samples: int
    est_pos_rmse_m: float | None
    trk_pos_rmse_m: float | None


class OutsideFaults(TypedDict):
    """The RMSEs over the kept rows outside every fault window."""

    samples: int
    est_pos_rmse_m: float | None
    trk_pos_rmse_m: float | None


class ParameterEvent(TypedDict):
    """A change of a tracked parameter (``controller.mode``) on /parameter_events (bags only)."""

    node: str
    value: str
    stamp_s: float  # the node's clock (sim time)


class DiagnosticsScores(TypedDict):
    """Flight statistics of the controller's diagnostics vectors (:func:`diagnostics_scores`)."""

    sigma_rho_vv_mean: float | None
    sigma_rho_vv_max: float | None
    sigma_rho_vw_mean: float | None
    sigma_rho_vw_max: float | None
    sigma_rho_ww_mean: float | None
    sigma_rho_ww_max: float | None
    one_minus_det_sigma_mean: float | None
    one_minus_det_sigma_max: float | None
    ea_change_thrust_rms_n: float | None
    ea_change_thrust_max_n: float | None
    ea_change_tau_x_rms_nm: float | None
    ea_change_tau_x_max_nm: float | None
    ea_change_tau_y_rms_nm: float | None
    ea_change_tau_y_max_nm: float | None
    ea_change_tau_z_rms_nm: float | None
    ea_change_tau_z_max_nm: float | None
    thrust_capped_fraction: float | None


class RecordingFields(TypedDict):
    """What a recording's reader knows beyond the rows (:data:`RECORDING_FIELDS`, :func:`recording_fields`)."""

    bag: str | None  # the bag directory (None for a record file or an unsaved record)
    recording: str | None  # the bag directory or record file
    backend: str  # a Backend value
    schema_version: str
    message_counts: dict[str, int] | None  # messages per topic (bags only)
    parameter_events: list[ParameterEvent]
    late_steps: int  # real time: control steps whose command was late
    max_lag_s: float
    skipped_control_steps: int
    p99_lag_s: float
    control_steps: int
    real_time: bool
    warnings: list[str]  # the reader's own warnings (listed first in the score's)


class RecordingExtras(TypedDict, total=False):
    """Some of the :class:`RecordingFields` (each optional), as ``score_record(..., extras=...)`` takes them."""

    bag: str | None
    recording: str | None
    backend: str
    schema_version: str
    message_counts: dict[str, int] | None
    parameter_events: list[ParameterEvent]
    late_steps: int
    max_lag_s: float
    skipped_control_steps: int
    p99_lag_s: float
    control_steps: int
    real_time: bool
    warnings: list[str]


class ScoreRow(TypedDict):
    """The score of one recorded flight, field by field in output order (``scripts/score.py --json``).

    Errors in metres / degrees; None where a number is not finite or not known (JSON null).
    """

    bag: str | None
    preset: str  # the preset the flight's parameters differ least from (ea_flight.flight_config.closest_preset)
    overrides: dict[str, JsonValue]  # the parameters that differ from it
    seed: int
    mode: str  # "ea", "baseline" or "mixed" (an in-flight switch: see segments)
    configured_mode: str  # controller.mode at start
    reference: str  # reference.kind
    period_s: float | None  # lemniscate period (None for the other kinds)
    mean_speed_mps: float
    max_speed_mps: float
    skip_s: float
    duration_s: float
    samples: int  # rows scored (at or after skip_s)
    est_pos_rmse_m: float | None
    est_yaw_rmse_deg: float | None
    trk_pos_rmse_m: float | None
    trk_horizontal_rmse_m: float | None
    trk_vertical_rmse_m: float | None
    trk_yaw_rmse_deg: float | None
    perceived_trk_pos_rmse_m: float | None
    perceived_trk_horizontal_rmse_m: float | None
    perceived_trk_vertical_rmse_m: float | None
    saturation_fraction: float | None
    mean_nees: None  # the old full-state NEES column: no recording holds the 12x12 covariance (nees_*)
    max_load_factor: float | None  # max ‖n̄‖ [g] (None without a delivered wrench)
    nees_pose_nees_mean: float | None
    nees_twist_nees_mean: float | None
    nees_pose_in_band: float | None
    nees_twist_in_band: float | None
    sigma_rho_vv_mean: float | None
    sigma_rho_vv_max: float | None
    sigma_rho_vw_mean: float | None
    sigma_rho_vw_max: float | None
    sigma_rho_ww_mean: float | None
    sigma_rho_ww_max: float | None
    one_minus_det_sigma_mean: float | None
    one_minus_det_sigma_max: float | None
    ea_change_thrust_rms_n: float | None
    ea_change_thrust_max_n: float | None
    ea_change_tau_x_rms_nm: float | None
    ea_change_tau_x_max_nm: float | None
    ea_change_tau_y_rms_nm: float | None
    ea_change_tau_y_max_nm: float | None
    ea_change_tau_z_rms_nm: float | None
    ea_change_tau_z_max_nm: float | None
    thrust_capped_fraction: float | None
    segments: list[SegmentScore]
    mode_switches: list[ModeSwitch]
    parameter_events: list[ParameterEvent]
    faults: list[FaultScore]
    outside_faults: OutsideFaults
    message_counts: dict[str, int] | None
    stopped: str | None  # why the flight stopped early (None: it flew its whole duration)
    git_revision: str
    recording: str | None
    backend: str
    schema_version: str
    late_steps: int
    max_lag_s: float
    skipped_control_steps: int
    p99_lag_s: float
    control_steps: int
    real_time: bool
    warnings: list[str]


#: Score fields only one kind of recording has: excluded when a graph run's score is compared with the core's.
RECORDING_SPECIFIC_FIELDS = ("bag", "recording", "backend", "schema_version", "message_counts", "parameter_events",
                             "late_steps", "max_lag_s", "skipped_control_steps", "p99_lag_s")
#: The fields a recording's reader may supply through ``score_record(..., extras=...)`` (what a bare
#: FlightRecord cannot know), plus ``warnings`` (the reader's own, listed first).
RECORDING_FIELDS = tuple(RecordingFields.__annotations__)
SEGMENT_KEYS = ("est_pos_rmse_m", "trk_pos_rmse_m", "trk_yaw_rmse_deg")
FAULT_KEYS = ("est_pos_rmse_m", "trk_pos_rmse_m")
#: Tolerance of a fault window's edges against the row times (rows are on the dt grid, windows in seconds).
WINDOW_EDGE_S = 1e-9
#: EA's command change per channel: (score name, diagnostics index, unit suffix).
EA_CHANGE_CHANNELS = (("thrust", D_EA_CHANGE, "n"), ("tau_x", D_EA_CHANGE + 1, "nm"),
                      ("tau_y", D_EA_CHANGE + 2, "nm"), ("tau_z", D_EA_CHANGE + 3, "nm"))
#: Σ̄ correlation blocks: (score name, per-step mean |ρ| index, per-step max |ρ| index).
RHO_BLOCKS = (("vv", D_RHO_VV_MEAN, D_RHO_VV_MAX), ("vw", D_RHO_VW_MEAN, D_RHO_VW_MAX),
              ("ww", D_RHO_WW_MEAN, D_RHO_WW_MAX))


class ScoreError(RecordingError):
    """The recording cannot be scored (the message names it and why)."""


# ------------------------------------------------------------------------------------ entry points


def score_recording(path: Path | str, skip_s: float = 0.0) -> ScoreRow:
    """The score of a run dir, bag dir or record file (see the module docstring).

    Raises RecordingError (ScoreError) for a path that is not a scorable recording, e.g. a bag whose
    recorder died (the message names ./scripts/repair.py).
    """
    record, info = read_recording(path)
    return score_record(record, skip_s, extras=recording_fields(record, info))


def recording_fields(record: FlightRecord, info: RecordingInfo) -> RecordingFields:
    """The :data:`RECORDING_FIELDS` of a recording, from what its reader found (``RecordingInfo``)."""
    manifest = info.manifest
    warnings = []
    if info.backend == Backend.GRAPH and manifest is None:
        warnings.append("no done manifest in the bag: the sim did not finish the flight (scores cover the "
                        f"{len(record)} control steps recorded)")
    if manifest is not None and manifest.control_steps and manifest.control_steps != len(record):
        if manifest.real_time:
            warnings.append(f"{manifest.control_steps - len(record)} of the {manifest.control_steps} control steps "
                            "have no command (real time: the controller skipped estimates that arrived after a "
                            "newer one, the sim held the last command); scores cover the "
                            f"{len(record)} complete ones")
        else:
            warnings.append(f"the bag holds {len(record)} complete control steps of the {manifest.control_steps} "
                            "the sim flew (messages lost by the recorder?)")
    return {
        "bag": str(info.path) if info.path.is_dir() else None,
        "recording": str(info.path),
        "backend": info.backend.value,
        "schema_version": info.schema_version,
        "message_counts": info.message_counts,
        "parameter_events": [{"node": c.node, "value": c.value, "stamp_s": c.stamp_s}
                             for c in info.parameter_changes],
        "late_steps": manifest.late_steps if manifest is not None else 0,
        "max_lag_s": manifest.max_lag_s if manifest is not None else 0.0,
        "skipped_control_steps": manifest.skipped_control_steps if manifest is not None else 0,
        "p99_lag_s": manifest.p99_lag_s if manifest is not None else 0.0,
        "control_steps": manifest.control_steps if manifest is not None else len(record),
        "real_time": manifest.real_time if manifest is not None else False,
        "warnings": warnings,
    }


def score_record(record: FlightRecord, skip_s: float = 0.0, *,
                 extras: RecordingFields | RecordingExtras | None = None) -> ScoreRow:
    """The score of a FlightRecord (see the module docstring).

    ``extras``: values of :data:`RECORDING_FIELDS` that the record's reader knows (``recording_fields``);
    without them a record is scored as an unsaved core flight (no path, no message counts, no parameter
    events, no late steps, every row a control step). ScoreError for a record without rows or without a
    usable configuration; ValueError for an unknown extras field.
    """
    unknown = sorted(set(extras or {}) - set(RECORDING_FIELDS))
    if unknown:
        raise ValueError(f"score_record: extras field(s) {unknown} unknown; allowed: {', '.join(RECORDING_FIELDS)}")
    if not math.isfinite(skip_s):
        raise ValueError(f"score_record: skip_s = {skip_s!r} must be a finite number of seconds")
    if len(record) == 0:
        raise ScoreError(f"{_name(extras)}: recording holds no complete control step")
    config, preset, overrides = flight_configuration(record, _name(extras))
    fields: RecordingFields = {**_default_fields(record), **(extras or {})}
    errors = flight_errors(record)
    keep = errors.time >= skip_s
    segments = segment_scores(errors, record, keep)
    faults, outside_faults = fault_scores(errors, config, keep)
    modes = {s["mode"] for s in segments}
    reference = config.reference_summary()
    consistency = summarize_consistency(*(values[keep] for values in record_block_nees(record)))
    rmse = rmse_scores(errors, keep)
    diagnostics = diagnostics_scores(record.diagnostics[keep])
    score: ScoreRow = {
        "bag": fields["bag"],
        "preset": preset,
        "overrides": overrides,
        "seed": config.settings.seed,
        "mode": modes.pop() if len(modes) == 1 else "mixed",
        "configured_mode": config.controller.mode.value,
        "reference": reference["kind"],
        "period_s": finite_or_none(reference["period_s"]),
        "mean_speed_mps": float(reference["mean_speed_mps"]),
        "max_speed_mps": float(reference["max_speed_mps"]),
        "skip_s": float(skip_s),
        "duration_s": flight_duration(record),
        "samples": int(np.sum(keep)),
        "est_pos_rmse_m": finite_or_none(rmse["est_pos_rmse_m"]),
        "est_yaw_rmse_deg": finite_or_none(rmse["est_yaw_rmse_deg"]),
        "trk_pos_rmse_m": finite_or_none(rmse["trk_pos_rmse_m"]),
        "trk_horizontal_rmse_m": finite_or_none(rmse["trk_horizontal_rmse_m"]),
        "trk_vertical_rmse_m": finite_or_none(rmse["trk_vertical_rmse_m"]),
        "trk_yaw_rmse_deg": finite_or_none(rmse["trk_yaw_rmse_deg"]),
        "perceived_trk_pos_rmse_m": finite_or_none(rmse["perceived_trk_pos_rmse_m"]),
        "perceived_trk_horizontal_rmse_m": finite_or_none(rmse["perceived_trk_horizontal_rmse_m"]),
        "perceived_trk_vertical_rmse_m": finite_or_none(rmse["perceived_trk_vertical_rmse_m"]),
        "saturation_fraction": finite_or_none(rmse["saturation_fraction"]),
        "mean_nees": None,
        "max_load_factor": finite_or_none(max_load_factor(record, config.vehicle, skip_s)),
        "nees_pose_nees_mean": finite_or_none(consistency.pose_nees_mean),
        "nees_twist_nees_mean": finite_or_none(consistency.twist_nees_mean),
        "nees_pose_in_band": finite_or_none(consistency.pose_in_band),
        "nees_twist_in_band": finite_or_none(consistency.twist_in_band),
        **diagnostics,
        "segments": segments,
        "mode_switches": [{"at_s": s["from_s"], "from": p["mode"], "to": s["mode"]} for p, s in pairwise(segments)],
        "parameter_events": [{"node": str(e["node"]), "value": str(e["value"]), "stamp_s": float(e["stamp_s"])}
                             for e in fields["parameter_events"]],
        "faults": faults,
        "outside_faults": outside_faults,
        "message_counts": None if fields["message_counts"] is None else {
            str(topic): int(n) for topic, n in fields["message_counts"].items()},
        "stopped": record.stopped_reason or None,
        "git_revision": record.metadata.get("git_revision", "unrecorded"),
        "recording": fields["recording"],
        "backend": str(fields["backend"]),
        "schema_version": str(fields["schema_version"]),
        "late_steps": int(fields["late_steps"]),
        "max_lag_s": float(fields["max_lag_s"]),
        "skipped_control_steps": int(fields["skipped_control_steps"]),
        "p99_lag_s": float(fields["p99_lag_s"]),
        "control_steps": int(fields["control_steps"]),
        "real_time": bool(fields["real_time"]),
        "warnings": [],
    }
    score["warnings"] = [*fields["warnings"], *score_warnings(score)]
    return score


# ------------------------------------------------------------------------------------ parts


def finite_or_none(value: float | None) -> float | None:
    """``value`` as a Python float, None if it is None or not finite (JSON has no NaN)."""
    return float(value) if value is not None and math.isfinite(value) else None


def flight_configuration(record: FlightRecord, source: str = "record") -> tuple[FlightConfig, str,
                                                                                 dict[str, JsonValue]]:
    """(FlightConfig of the flight, closest preset's name, overrides relative to it) from ``record.params_text``."""
    if not record.params_text:
        raise ScoreError(f"{source}: recording has no run configuration (no resolved params file in it)")
    try:
        config = stored_config(record.params_text, source)
    except ConfigError as err:
        raise ScoreError(f"{source}: stored run configuration is invalid: {err}") from err
    preset, overrides = closest_preset(config.to_flat())
    return config, preset, {name: json_safe(value) for name, value in overrides.items()}


def mode_segments(record: FlightRecord) -> list[tuple[str, int, int]]:
    """Contiguous runs of the per-step mode: [(mode, first row, end row (exclusive))]."""
    active = record.ea_active
    if active.size == 0:
        return []
    edges = [0, *(np.flatnonzero(active[1:] != active[:-1]) + 1).tolist(), int(active.size)]
    return [("ea" if active[a] else "baseline", a, b) for a, b in pairwise(edges)]


def _rmse_or_none(errors: FlightErrors, rows: np.ndarray) -> RmseScores | None:
    """The RMSE columns over ``rows`` (a boolean mask), None if it selects none."""
    return rmse_scores(errors, rows) if rows.any() else None


def segment_scores(errors: FlightErrors, record: FlightRecord, keep: np.ndarray) -> list[SegmentScore]:
    """One entry per contiguous mode segment: its span [from_s, to_s) and its RMSEs over its ``keep`` rows."""
    time = errors.time
    step = float(time[1] - time[0]) if len(time) > 1 else 0.0
    out: list[SegmentScore] = []
    for mode, a, b in mode_segments(record):
        rows = np.zeros(len(time), dtype=bool)
        rows[a:b] = keep[a:b]
        scores = _rmse_or_none(errors, rows)
        out.append({"mode": mode, "from_s": float(time[a]), "to_s": float(time[b - 1] + step),
                    "samples": int(rows.sum()),
                    "est_pos_rmse_m": None if scores is None else finite_or_none(scores["est_pos_rmse_m"]),
                    "trk_pos_rmse_m": None if scores is None else finite_or_none(scores["trk_pos_rmse_m"]),
                    "trk_yaw_rmse_deg": None if scores is None else finite_or_none(scores["trk_yaw_rmse_deg"])})
    return out


def fault_scores(errors: FlightErrors, config: FlightConfig, keep: np.ndarray
                 ) -> tuple[list[FaultScore], OutsideFaults]:
    """([{kind, from_s, to_s, samples, est_pos_rmse_m, trk_pos_rmse_m}] per fault window of ``sim.faults``,
    the same RMSEs over the ``keep`` rows outside every window)."""
    time = errors.time
    outside = keep.copy()
    out: list[FaultScore] = []
    for kind, start, end in fault_windows(config.plant.faults):
        inside = (time >= start - WINDOW_EDGE_S) & (time < end - WINDOW_EDGE_S)
        rows = keep & inside
        outside &= ~inside
        scores = _rmse_or_none(errors, rows)
        out.append({"kind": kind, "from_s": float(start), "to_s": float(end), "samples": int(rows.sum()),
                    "est_pos_rmse_m": None if scores is None else finite_or_none(scores["est_pos_rmse_m"]),
                    "trk_pos_rmse_m": None if scores is None else finite_or_none(scores["trk_pos_rmse_m"])})
    rest = _rmse_or_none(errors, outside)
    return out, {"samples": int(outside.sum()),
                 "est_pos_rmse_m": None if rest is None else finite_or_none(rest["est_pos_rmse_m"]),
                 "trk_pos_rmse_m": None if rest is None else finite_or_none(rest["trk_pos_rmse_m"])}


def _finite_mean(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.mean(finite)) if finite.size else math.nan


def _finite_max(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.max(finite)) if finite.size else math.nan


def _finite_rms(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(math.sqrt(np.mean(finite**2))) if finite.size else math.nan


def diagnostics_scores(diagnostics: np.ndarray) -> DiagnosticsScores:
    """Flight statistics of the controller's (N, 15) diagnostics vectors (steps with NaN entries skipped;
    None where no step has a finite value):

    * ``sigma_rho_<block>_mean`` / ``_max``: mean over the steps of the per-step mean |ρ| of the Σ̄ block
      (vv: velocity–velocity, vw: velocity–rate, ww: rate–rate), and the largest per-step max |ρ|;
    * ``one_minus_det_sigma_mean`` / ``_max``: of 1 − det Σ̄ (0 when Σ̄ is diagonal);
    * ``ea_change_<channel>_rms_<unit>`` / ``_max_<unit>``: RMS and largest |·| of EA's command change ĝ^† Δ
      per channel (thrust [N], τx, τy, τz [N m]; 0 at baseline steps);
    * ``thrust_capped_fraction``: share of steps at which the flatness law capped |f_des|.
    """
    out: dict[str, float] = {}
    for block, mean_index, max_index in RHO_BLOCKS:
        out[f"sigma_rho_{block}_mean"] = _finite_mean(diagnostics[:, mean_index])
        out[f"sigma_rho_{block}_max"] = _finite_max(diagnostics[:, max_index])
    one_minus_det = 1.0 - diagnostics[:, D_DET_CORRELATION]
    out["one_minus_det_sigma_mean"] = _finite_mean(one_minus_det)
    out["one_minus_det_sigma_max"] = _finite_max(one_minus_det)
    for channel, index, unit in EA_CHANGE_CHANNELS:
        out[f"ea_change_{channel}_rms_{unit}"] = _finite_rms(diagnostics[:, index])
        out[f"ea_change_{channel}_max_{unit}"] = _finite_max(np.abs(diagnostics[:, index]))
    capped = diagnostics[:, D_THRUST_CAPPED]
    out["thrust_capped_fraction"] = float(np.mean(capped > 0.5)) if capped.size else math.nan
    # the keys above are exactly DiagnosticsScores' (built from the channel tables; tested)
    return cast(DiagnosticsScores, {key: finite_or_none(value) for key, value in out.items()})


def stop_warning(reason: str) -> str:
    """The warning of a flight that stopped early for ``reason``."""
    return f"flight stopped early: {reason}"


def score_warnings(score: ScoreRow) -> list[str]:
    """Plain-language warnings about a score: early stop, late real-time steps, no delivered wrench."""
    out = []
    if score["stopped"]:
        out.append(stop_warning(score["stopped"]))
    late, control = score["late_steps"], score["control_steps"]
    if late > 0:
        share = f" ({100.0 * late / control:.2f} %)" if control else ""
        out.append(f"real time: {late} of {control} control steps late{share}, "
                   f"{score['skipped_control_steps']} skipped, command latency p99 "
                   f"{1e3 * score['p99_lag_s']:.1f} ms, largest {1e3 * score['max_lag_s']:.1f} ms")
    if score["samples"] and score["max_load_factor"] is None:
        out.append("no delivered wrench recorded (u_act unknown): max_load_factor is null")
    return out


def _default_fields(record: FlightRecord) -> RecordingFields:
    """The RECORDING_FIELDS of a bare record (an unsaved core flight unless its metadata says otherwise)."""
    return {"bag": None, "recording": None, "backend": record.metadata.get("backend", Backend.CORE.value),
            "schema_version": record.metadata.get("schema_version", str(RECORD_SCHEMA_VERSION)),
            "message_counts": None, "parameter_events": [], "late_steps": 0, "max_lag_s": 0.0,
            "skipped_control_steps": 0, "p99_lag_s": 0.0, "control_steps": len(record), "real_time": False,
            "warnings": []}


def _name(extras: RecordingFields | RecordingExtras | None) -> str:
    return str((extras or {}).get("recording") or "record")


def json_safe(value: object) -> JsonValue:
    """``value`` as a JSON value: numpy scalars as Python numbers, non-finite floats as None, tuples and arrays
    as lists, enums as their values, mapping keys as strings (``json.dumps(..., allow_nan=False)`` accepts it);
    TypeError for anything else."""
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, Enum):
        return json_safe(value.value)
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return finite_or_none(float(value))
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    raise TypeError(f"json_safe: {type(value).__name__} {value!r} is not a JSON value")


__all__ = [
    "FAULT_KEYS",
    "RECORDING_FIELDS",
    "RECORDING_SPECIFIC_FIELDS",
    "SEGMENT_KEYS",
    "DiagnosticsScores",
    "FaultScore",
    "JsonValue",
    "ModeSwitch",
    "OutsideFaults",
    "ParameterEvent",
    "RecordingExtras",
    "RecordingFields",
    "ScoreError",
    "ScoreRow",
    "SegmentScore",
    "diagnostics_scores",
    "fault_scores",
    "finite_or_none",
    "flight_configuration",
    "json_safe",
    "mode_segments",
    "recording_fields",
    "score_record",
    "score_recording",
    "score_warnings",
    "stop_warning",
]
