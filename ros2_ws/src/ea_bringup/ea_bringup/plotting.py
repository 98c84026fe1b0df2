"""Figures of flights (matplotlib, headless): trajectory, error norms, inputs, EA diagnostics.

Works on FlightRecords, whether they come from the ROS-free loop or from a bag
(ea_bringup.graph_record.record_from_bag). Colours follow the paper: baseline brown, EA green;
mixed-mode flights use the colour of their first mode. Mode switches and fault windows are shaded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from ea_model.mixer import wrench_to_rotor_thrusts
from ea_model.params import VehicleParams
from ea_model.state import difference

from ea_bringup.closed_loop import FlightRecord, estimation_error

MODE_COLOURS = {"baseline": "#8c564b", "ea": "#2ca02c"}
EXTRA_COLOURS = ("#1f77b4", "#ff7f0e", "#9467bd", "#d62728", "#17becf")
FIGURE_SIZE = (10.0, 7.5)  # inches
DPI = 100  # → 1000 x 750 pixels


def fault_windows(config) -> list[tuple[str, float, float]]:
    """[(kind, from_s, to_s)] of a FlightConfig's ``sim.faults`` (for LabelledFlight.fault_windows)."""
    from ea_sim.faults import fault_windows as windows

    return windows(config.plant.faults)


@dataclass
class LabelledFlight:
    """A flight with what the figures need to name and shade it."""

    label: str
    record: FlightRecord
    vehicle: VehicleParams
    fault_windows: Sequence[tuple[str, float, float]] = field(default_factory=tuple)  # (kind, from, to)


def flight_colours(flights: Sequence[LabelledFlight]) -> list[str]:
    """Baseline brown, EA green; further flights of an already-used mode get distinct colours."""
    used: set[str] = set()
    colours = []
    for i, flight in enumerate(flights):
        mode = "ea" if len(flight.record.ea_active) and flight.record.ea_active[0] else "baseline"
        if mode not in used:
            colours.append(MODE_COLOURS[mode])
            used.add(mode)
        else:
            colours.append(EXTRA_COLOURS[i % len(EXTRA_COLOURS)])
    return colours


def _shade(ax: plt.Axes, flight: LabelledFlight) -> None:
    record = flight.record
    switches = np.flatnonzero(np.diff(record.ea_active.astype(int)) != 0) + 1
    for index in switches:
        ax.axvline(record.time[index], color="0.3", linestyle=":", linewidth=1.0)
    for _kind, start, end in flight.fault_windows:
        ax.axvspan(start, end, color="#d62728", alpha=0.12, linewidth=0)


def plot_trajectory(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """3-D path: reference dashed black, truth solid, estimate dotted."""
    fig = plt.figure(figsize=FIGURE_SIZE, dpi=DPI)
    ax = fig.add_subplot(projection="3d")
    reference = flights[0].record.reference12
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


def _perceived_error(record: FlightRecord) -> np.ndarray:
    from ea_model.rotations import quat_from_euler_zyx
    from ea_model.state import make_state

    out = []
    for x_hat, ref in zip(record.x_hat, record.reference12, strict=True):
        ref13 = make_state(ref[0:3], ref[3:6], quat_from_euler_zyx(ref[6:9]), ref[9:12])
        out.append(difference(x_hat, ref13))
    return np.array(out)


def plot_errors(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """Estimation error ‖x̃‖ (left) and perceived tracking error ‖ε̂‖ (right) per state group."""
    fig, axes = plt.subplots(4, 2, figsize=FIGURE_SIZE, dpi=DPI, sharex=True)
    names = (("position", "m"), ("velocity", "m/s"), ("attitude", "rad"), ("rates", "rad/s"))
    for flight, colour in zip(flights, flight_colours(flights), strict=True):
        estimation = estimation_error(flight.record)
        perceived = _perceived_error(flight.record)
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


def plot_inputs(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """The four commanded inputs with the rotor-limit envelope of each (hover-centred for torques)."""
    fig, axes = plt.subplots(2, 2, figsize=FIGURE_SIZE, dpi=DPI, sharex=True)
    labels = ("u_z [N]", "τ_x [N m]", "τ_y [N m]", "τ_z [N m]")
    vehicle = flights[0].vehicle
    limits = _input_limits(vehicle)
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


def _input_limits(vehicle: VehicleParams) -> list[tuple[float, float]]:
    """Thrust range [0, 4 T_max]; torque range at hover thrust with the other torques zero."""
    hover = vehicle.hover_thrust
    out = [(0.0, vehicle.max_collective_thrust)]
    for axis in (1, 2, 3):
        unit = np.zeros(4)
        unit[axis] = 1.0
        per_rotor = wrench_to_rotor_thrusts(unit, vehicle)
        base = hover / 4.0
        positive = [(vehicle.max_rotor_thrust - base) / p if p > 0 else -base / p for p in per_rotor if p != 0]
        magnitude = min(abs(v) for v in positive)
        out.append((-magnitude, magnitude))
    return out


def plot_diagnostics(flights: Sequence[LabelledFlight], path: Path) -> Path:
    """EA diagnostics: det Σ̄, ‖Δ(η)‖ and the active mode over time."""
    fig, axes = plt.subplots(3, 1, figsize=FIGURE_SIZE, dpi=DPI, sharex=True)
    for flight, colour in zip(flights, flight_colours(flights), strict=True):
        record = flight.record
        axes[0].plot(record.time, record.det_correlation, color=colour, linewidth=0.8, label=flight.label)
        axes[1].plot(record.time, record.awareness_norm, color=colour, linewidth=0.8, label=flight.label)
        axes[2].step(record.time, record.ea_active.astype(float), color=colour, where="post", label=flight.label)
    axes[0].set_ylabel("det Σ̄")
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
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_all(flights: Sequence[LabelledFlight], out_dir: Path) -> list[Path]:
    """Every figure for ``flights`` into ``out_dir``; returns the PNG paths."""
    out_dir = Path(out_dir)
    return [
        plot_trajectory(flights, out_dir / "trajectory.png"),
        plot_errors(flights, out_dir / "errors.png"),
        plot_inputs(flights, out_dir / "inputs.png"),
        plot_diagnostics(flights, out_dir / "diagnostics.png"),
    ]
