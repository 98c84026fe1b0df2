"""Score a recorded graph run from its bag alone (ROS-free): the paper's RMSE columns and more.

``score_bag(path)`` accepts a run dir (containing ``bag/``) or a bag dir, rebuilds the FlightConfig
from the run configuration the recorder stored in the bag (MCAP metadata ``ea_run_config``, key
``params_file_text``: the resolved params file every node read), rebuilds the FlightRecord
(graph_record.record_from_bag) and summarizes it with closed_loop.summarize (metrics.py formulas):
est = ground truth vs /odom (x̃), trk = ground truth vs /reference (true ε), perceived = /odom vs
/reference (ε̂, eq:err_perc). The flight is split into contiguous segments of the per-step
diagnostics ``mode`` (an in-flight switch gives ``mode: mixed`` and one segment per side).
Fault windows (``sim.faults`` of the stored configuration, ea_sim.faults) are listed under
``faults`` with the RMSEs inside each window, and ``outside_faults`` holds the RMSEs over the steps
outside every window. Non-finite numbers are reported as None (JSON null).
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from collections.abc import Mapping
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
from ea_model.config import ConfigError, load_params_file
from ea_model.dynamics import load_factor
from ea_reference.reference import reference_summary

from ea_bringup.bag import RUN_CONFIG_METADATA_NAME, bag_is_complete, read_bag, read_bag_metadata, topic_message_counts
from ea_bringup.closed_loop import FlightRecord, summarize
from ea_bringup.graph_record import record_from_bag
from ea_bringup.loop_config import CONFIG_DIR, FlightConfig, flight_config

SEGMENT_KEYS = ("est_pos_rmse_m", "trk_pos_rmse_m", "trk_yaw_rmse_deg")


class ScoreError(ValueError):
    """The path is not a scorable bag (the message names it)."""


def resolve_bag_dir(path: Path | str) -> Path:
    """``path`` itself if it is a bag dir (has *.mcap), else ``path/bag``; ScoreError otherwise."""
    path = Path(path)
    for candidate in (path, path / "bag"):
        if candidate.is_dir() and any(candidate.glob("*.mcap")):
            return candidate
    raise ScoreError(f"{path}: not a bag (no *.mcap in it nor in {path / 'bag'})")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool | str):
        return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=0.0)
    return a == b


def closest_preset(flat: Mapping[str, Any]) -> tuple[str, dict[str, Any]]:
    """The config/ preset the run params differ least from, and those differences (the overrides).

    The params file stores resolved values only, not the preset's name; this recovers it.
    """
    best: tuple[int, str, dict[str, Any]] | None = None
    for path in sorted(CONFIG_DIR.glob("*.yaml")):
        preset = load_params_file(path)
        diff = {k: v for k, v in flat.items() if k not in preset or not _same(preset[k], v)}
        if best is None or len(diff) < best[0]:
            best = (len(diff), path.stem, diff)
    return ("unknown", dict(flat)) if best is None else (best[1], best[2])


def config_from_bag(bag_dir: Path | str) -> tuple[FlightConfig, dict[str, Any]]:
    """(FlightConfig of the run, overrides relative to its closest preset) from the bag's metadata."""
    metadata = read_bag_metadata(bag_dir).get(RUN_CONFIG_METADATA_NAME, {})
    text = metadata.get("params_file_text")
    if not text:
        raise ScoreError(f"{bag_dir}: bag has no run configuration (metadata '{RUN_CONFIG_METADATA_NAME}' "
                         "lacks params_file_text)")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "params.yaml"
        path.write_text(text)
        try:
            config = flight_config(str(path))
        except ConfigError as err:
            raise ScoreError(f"{bag_dir}: stored run configuration is invalid: {err}") from err
    preset, overrides = closest_preset(config.params)
    return dataclasses.replace(config, preset=preset), overrides


def slice_record(record: FlightRecord, rows: slice | np.ndarray) -> FlightRecord:
    """The FlightRecord restricted to ``rows`` (every per-step array sliced alike)."""
    values = {f.name: getattr(record, f.name) for f in dataclasses.fields(record)}
    for name, value in values.items():
        if isinstance(value, np.ndarray):
            values[name] = value[rows]
    return FlightRecord(**values)


def record_modes(record: FlightRecord) -> list[str]:
    return ["ea" if a else "baseline" for a in record.ea_active]


def mode_segments(record: FlightRecord) -> list[tuple[str, int, int]]:
    """Contiguous runs of the per-step mode: [(mode, first row, end row (exclusive))]."""
    modes = record_modes(record)
    out: list[tuple[str, int, int]] = []
    start = 0
    for i in range(1, len(modes) + 1):
        if i == len(modes) or modes[i] != modes[start]:
            out.append((modes[start], start, i))
            start = i
    return out


def _finite(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


def _step(record: FlightRecord) -> float:
    return float(record.time[1] - record.time[0]) if len(record.time) > 1 else 0.0


def segment_scores(record: FlightRecord, skip_s: float = 0.0) -> list[dict[str, Any]]:
    """One entry per contiguous mode segment: its span [from_s, to_s) and its RMSEs (after skip_s)."""
    dt = _step(record)
    out = []
    for mode, a, b in mode_segments(record):
        part = slice_record(record, slice(a, b))
        entry: dict[str, Any] = {"mode": mode, "from_s": float(record.time[a]), "to_s": float(record.time[b - 1] + dt),
                                 "samples": int(np.sum(part.time >= skip_s))}
        scores = summarize(part, skip_s) if entry["samples"] else {}
        for key in SEGMENT_KEYS:
            entry[key] = _finite(scores.get(key, float("nan")))
        out.append(entry)
    return out


FAULT_KEYS = ("est_pos_rmse_m", "trk_pos_rmse_m")


def fault_scores(record: FlightRecord, config: FlightConfig, skip_s: float = 0.0) -> tuple[list[dict], dict]:
    """([{kind, from_s, to_s, samples, est_pos_rmse_m, trk_pos_rmse_m}] per fault window, RMSEs outside all)."""
    from ea_bringup.plotting import fault_windows

    keep = record.time >= skip_s
    outside = keep.copy()
    out = []
    for kind, start, end in fault_windows(config):
        rows = keep & (record.time >= start - 1e-9) & (record.time < end - 1e-9)
        outside &= ~((record.time >= start - 1e-9) & (record.time < end - 1e-9))
        entry: dict[str, Any] = {"kind": kind, "from_s": start, "to_s": end, "samples": int(rows.sum())}
        scores = summarize(slice_record(record, rows)) if rows.any() else {}
        entry.update({key: _finite(scores.get(key, float("nan"))) for key in FAULT_KEYS})
        out.append(entry)
    scores = summarize(slice_record(record, outside)) if outside.any() else {}
    rest = {"samples": int(outside.sum()), **{key: _finite(scores.get(key, float("nan"))) for key in FAULT_KEYS}}
    return out, rest


def max_load_factor(record: FlightRecord, config: FlightConfig, skip_s: float = 0.0) -> float | None:
    """max ‖n̄‖ (eq:load_factor) over the steps with a finite delivered wrench u_act; None if none."""
    keep = (record.time >= skip_s) & np.all(np.isfinite(record.u_act), axis=1)
    if not np.any(keep):
        return None
    return float(max(np.linalg.norm(load_factor(x, u, config.vehicle))
                     for x, u in zip(record.x_true[keep], record.u_act[keep], strict=True)))


def _events(bag_dir: Path) -> tuple[str, list[dict[str, Any]]]:
    """(stop reason of the final /sim/step manifest, controller.mode changes in /parameter_events).

    A parameter event carries the node, the new value and its stamp (the node's clock: sim time).
    """
    final = None
    changes = []
    for topic, _type, _t, m in read_bag(bag_dir, topics=("/sim/step", "/parameter_events")):
        if topic == "/sim/step":
            final = m
        elif topic == "/parameter_events":
            for p in m.changed_parameters:
                if p.name == "controller.mode":
                    changes.append({"node": m.node, "value": p.value.string_value,
                                    "stamp_s": int(m.stamp.sec) + int(m.stamp.nanosec) * 1e-9})
    reason = {kv.key: kv.value for kv in final.status[0].values}.get("reason", "") if final and final.status else ""
    return reason, changes


def score_bag(bag_path: Path | str, skip_s: float = 0.0, data: dict[str, dict[int, Any]] | None = None
              ) -> dict[str, Any]:
    """The score dict of one run (see the module doc); raises ScoreError for a path that is not a bag.

    ``data``: the bag's per-step topics as already read by ``graph_record.bag_arrays`` (saves a read).
    """
    bag_dir = resolve_bag_dir(bag_path)
    if not bag_is_complete(bag_dir):
        raise ScoreError(f"{bag_dir}: the bag is incomplete (its recorder did not close it: no MCAP summary); "
                         f"make it whole first with: ./scripts/repair.py {bag_path}")
    config, overrides = config_from_bag(bag_dir)
    record = record_from_bag(bag_dir, config, data)
    if len(record.time) == 0:
        raise ScoreError(f"{bag_path}: bag holds no complete control step")
    record.stopped_reason, parameter_events = _events(bag_dir)
    ref = reference_summary(config.reference)
    summary = summarize(record, skip_s)
    segments = segment_scores(record, skip_s)
    faults, outside_faults = fault_scores(record, config, skip_s)
    modes = {s["mode"] for s in segments}
    out: dict[str, Any] = {
        "bag": str(bag_dir),
        "preset": config.preset,
        "overrides": overrides,
        "seed": config.settings.seed,
        "mode": modes.pop() if len(modes) == 1 else "mixed",
        "configured_mode": config.controller.mode,
        "reference": ref["kind"],
        "period_s": ref["period_s"],
        "mean_speed_mps": ref["mean_speed_mps"],
        "max_speed_mps": ref["max_speed_mps"],
        "skip_s": float(skip_s),
        **{k: _finite(v) for k, v in summary.items()},
        "max_load_factor": max_load_factor(record, config, skip_s),
        "segments": segments,
        "mode_switches": [{"at_s": s["from_s"], "from": p["mode"], "to": s["mode"]}
                          for p, s in pairwise(segments)],
        "parameter_events": parameter_events,
        "faults": faults,
        "outside_faults": outside_faults,
        "message_counts": topic_message_counts(bag_dir),
        "stopped": record.stopped_reason or None,
        "git_revision": read_bag_metadata(bag_dir).get(RUN_CONFIG_METADATA_NAME, {}).get("git_revision",
                                                                                         "unrecorded"),
    }
    return out
