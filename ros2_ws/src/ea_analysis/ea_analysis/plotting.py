"""Figures of recorded flights (matplotlib, headless): trajectory, error norms, inputs, EA diagnostics.

Works on FlightRecords (``ea_flight.record``), whichever backend flew them: a core run's
record file and a graph run's bag both load with ``ea_analysis.recording.load_recording``. Colours
follow the paper: baseline brown, EA green; a flight takes the colour of the mode of its first
control step. Mode switches (dotted lines) and fault windows of ``sim.faults`` (red bands) are shaded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from ea_controller.diagnostics import D_DELTA_NORM, D_DET_CORRELATION
from ea_flight.flight_config import config_from_params_text
from ea_flight.record import FlightRecord
from ea_model.faults import fault_windows
from ea_model.mixer import wrench_to_rotor_thrusts
from ea_model.params import VehicleParams
from ea_model.reference_state import setpoint_quaternions, setpoint_state12
from ea_model.state import difference_many

from ea_analysis.metrics import one_minus_det
from ea_analysis.recording import find_recording, load_recording

MODE_COLOURS = {"baseline": "#8c564b", "ea": "#2ca02c"}
EXTRA_COLOURS = ("#1f77b4", "#ff7f0e", "#9467bd", "#d62728", "#17becf")
FIGURE_SIZE = (10.0, 7.5)  # inches
DPI = 100  # → 1000 x 750 pixels
FIGURE_NAMES = ("trajectory", "errors", "inputs", "diagnostics")

FaultWindow = tuple[str, float, float]  # (kind, from_s, to_s)


@dataclass
class LabelledFlight:
    """A flight with what the figures need to name and shade it."""

    label: str
    record: FlightRecord
    vehicle: VehicleParams
    fault_windows: Sequence[FaultWindow] = field(default_factory=tuple)


def labelled_flight(record: FlightRecord, name: str, source: str = "record") -> LabelledFlight:
    """A LabelledFlight from a record's own resolved parameters: vehicle, fault windows, label ``name (mode)``.

    Raises ea_model.config.ConfigError (naming ``source``) when the record carries no usable parameters.
    """
    config = config_from_params_text(record.params_text, source)
    return LabelledFlight(f"{name} ({config.controller.mode})", record, config.vehicle,
                          fault_windows(config.plant.faults))


def load_flight(path: Path | str) -> LabelledFlight:
    """The LabelledFlight of a run dir, bag dir or record file (labelled by the run's directory name)."""
    path = Path(path)
    record = load_recording(path)
    return labelled_flight(record, path.parent.name if path.is_file() else path.name, str(path))


def default_figure_dir(path: Path | str) -> Path:
    """``figures/`` beside the recording ``path`` means: <run dir>/figures for a run dir, bag dir or record file."""
    return find_recording(path).parent / "figures"


def starting_mode(record: FlightRecord) -> str:
    """'ea' when the first control step ran in EA mode, else 'baseline'."""
    return "ea" if len(record) and bool(record.ea_active[0]) else "baseline"


def flight_colours(flights: Sequence[LabelledFlight]) -> list[str]:
    """Baseline brown, EA green; further flights of an already-used mode get distinct colours."""
    used: set[str] = set()
    colours = []
    for i, flight in enumerate(flights):
        mode = starting_mode(flight.record)
        if mode not in used:
            colours.append(MODE_COLOURS[mode])
            used.add(mode)
        else:
            colours.append(EXTRA_COLOURS[i % len(EXTRA_COLOURS)])
    return colours


def mode_switch_times(record: FlightRecord) -> np.ndarray:
    """Times [s] of the control steps at which the mode differs from the step before."""
    switches = np.flatnonzero(np.diff(record.ea_active.astype(int)) != 0) + 1
    return record.time[switches]


def _shade(ax: plt.Axes, flight: LabelledFlight) -> None:
    """Dotted lines at the mode switches and red bands over the fault windows."""
    for t in mode_switch_times(flight.record):
        ax.axvline(t, color="0.3", linestyle=":", linewidth=1.0)
    for _kind, start, end in flight.fault_windows:
        ax.axvspan(start, end, color="#d62728", alpha=0.12, linewidth=0)


def reference_states(record: FlightRecord) -> np.ndarray:
    """(N, 13) reference as states: position, v^B = Rᵀ ξ̇, the setpoint's quaternion, ω^B."""
    reference12 = setpoint_state12(record.setpoint)
    return np.concatenate([reference12[:, 0:6], setpoint_quaternions(record.setpoint), reference12[:, 9:12]], axis=1)


def estimation_error(record: FlightRecord) -> np.ndarray:
    """(N, 12) x ⊖ x̂ in the EKF's error coordinates (position, v^B, attitude, ω^B)."""
    return difference_many(np.ascontiguousarray(record.x_true), record.x_hat)


def perceived_error(record: FlightRecord) -> np.ndarray:
    """(N, 12) x̂ ⊖ x_ref: the tracking error the controller perceives."""
    return difference_many(np.ascontiguousarray(record.x_hat), reference_states(record))


def plot_trajectory(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """3-D path: reference dashed black, truth solid, estimate dotted."""
    fig = plt.figure(figsize=FIGURE_SIZE, dpi=DPI)
    ax = fig.add_subplot(projection="3d")
    reference = setpoint_state12(flights[0].record.setpoint)
    ax.plot(*reference[:, 0:3].T, "k--", linewidth=1.2, label="reference")
    for flight, colour in zip(flights, flight_colours(flights), strict=True):
        ax.plot(*flight.record.x_true[:, 0:3].T, color=colour, linewidth=1.5, label=f"{flight.label} truth")
        ax.plot(*flight.record.x_hat[:, 0:3].T, color=colour, linewidth=1.0, linestyle=":",
                label=f"{flight.label} estimate")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def plot_errors(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """Estimation error ‖x̃‖ (left) and perceived tracking error ‖ε̂‖ (right) per state group."""
    fig, axes = plt.subplots(4, 2, figsize=FIGURE_SIZE, dpi=DPI, sharex=True)
    names = (("position", "m"), ("velocity", "m/s"), ("attitude", "rad"), ("rates", "rad/s"))
    for flight, colour in zip(flights, flight_colours(flights), strict=True):
        estimation = estimation_error(flight.record)
        perceived = perceived_error(flight.record)
        for row, (name, unit) in enumerate(names):
            group = slice(3 * row, 3 * row + 3)
            axes[row, 0].plot(flight.record.time, np.linalg.norm(estimation[:, group], axis=1), color=colour,
                              linewidth=0.8, label=flight.label)
            axes[row, 1].plot(flight.record.time, np.linalg.norm(perceived[:, group], axis=1), color=colour,
                              linewidth=0.8, label=flight.label)
            axes[row, 0].set_ylabel(f"‖x̃ {name}‖ [{unit}]", fontsize=8)
            axes[row, 1].set_ylabel(f"‖ε̂ {name}‖ [{unit}]", fontsize=8)
    for ax in axes.flat:
        _shade(ax, flights[0])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    return _save(fig, path)


def input_limits(vehicle: VehicleParams) -> list[tuple[float, float]]:
    """Thrust range [0, 4 T_max]; each torque's range at hover thrust with the other torques zero."""
    hover = vehicle.hover_thrust
    out = [(0.0, vehicle.max_collective_thrust)]
    for axis in (1, 2, 3):
        unit = np.zeros(4)
        unit[axis] = 1.0
        per_rotor = wrench_to_rotor_thrusts(unit, vehicle)
        base = hover / 4.0
        room = [(vehicle.max_rotor_thrust - base) / p if p > 0 else -base / p for p in per_rotor if p != 0]
        magnitude = min(abs(v) for v in room)
        out.append((-magnitude, magnitude))
    return out


def plot_inputs(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """The four commanded inputs with the rotor-limit envelope of each (hover-centred for torques)."""
    fig, axes = plt.subplots(2, 2, figsize=FIGURE_SIZE, dpi=DPI, sharex=True)
    labels = ("u_z [N]", "τ_x [N m]", "τ_y [N m]", "τ_z [N m]")
    limits = input_limits(flights[0].vehicle)
    for flight, colour in zip(flights, flight_colours(flights), strict=True):
        for i, ax in enumerate(axes.flat):
            ax.plot(flight.record.time, flight.record.u_cmd[:, i], color=colour, linewidth=0.8, label=flight.label)
    for i, ax in enumerate(axes.flat):
        low, high = limits[i]
        ax.axhline(low, color="0.4", linestyle="--", linewidth=0.8)
        ax.axhline(high, color="0.4", linestyle="--", linewidth=0.8)
        ax.set_ylabel(labels[i])
        ax.grid(alpha=0.3)
        _shade(ax, flights[0])
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return _save(fig, path)


def plot_diagnostics(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """EA diagnostics: 1 − det Σ̄ (0 when Σ̄ = I; log scale), ‖Δ(η)‖ and the active mode over time."""
    fig, axes = plt.subplots(3, 1, figsize=FIGURE_SIZE, dpi=DPI, sharex=True)
    for flight, colour in zip(flights, flight_colours(flights), strict=True):
        record = flight.record
        axes[0].semilogy(record.time, one_minus_det(record.diagnostics[:, D_DET_CORRELATION]), color=colour,
                         linewidth=0.8, label=flight.label)
        axes[1].plot(record.time, record.diagnostics[:, D_DELTA_NORM], color=colour, linewidth=0.8,
                     label=flight.label)
        axes[2].step(record.time, record.ea_active.astype(float), color=colour, where="post", label=flight.label)
    axes[0].set_ylabel("1 − det Σ̄")
    axes[1].set_ylabel("‖Δ(η)‖")
    axes[2].set_ylabel("mode (1 = EA)")
    axes[2].set_yticks([0, 1], ["baseline", "ea"])
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
        _shade(ax, flights[0])
    axes[0].legend(fontsize=7)
    return _save(fig, path)


def _save(fig: plt.Figure, path: Path) -> Path:
    """Lay out, write at DPI and close."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_all(flights: Sequence[LabelledFlight], out_dir: Path | str) -> list[Path]:
    """Every figure for ``flights`` into ``out_dir`` (trajectory, errors, inputs, diagnostics .png); their paths."""
    if not flights:
        raise ValueError("plot_all: flights is empty; at least one flight is needed")
    out = Path(out_dir)
    return [
        plot_trajectory(flights, out / "trajectory.png"),
        plot_errors(flights, out / "errors.png"),
        plot_inputs(flights, out / "inputs.png"),
        plot_diagnostics(flights, out / "diagnostics.png"),
    ]


def plot_recordings(paths: Sequence[Path | str], out_dir: Path | str | None = None) -> list[Path]:
    """Load every recording (run dir, bag dir or record file) and draw them overlaid; the PNG paths.

    ``out_dir`` None: ``figures/`` in the first recording's run directory. Raises
    ea_analysis.recording.RecordingError (not a recording) or ea_model.config.ConfigError (no usable
    parameters in it), naming the path.
    """
    if not paths:
        raise ValueError("plot_recordings: paths is empty; give at least one run dir, bag dir or record file")
    flights = [load_flight(path) for path in paths]
    return plot_all(flights, default_figure_dir(paths[0]) if out_dir is None else out_dir)
