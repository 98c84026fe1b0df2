"""Figures are written, non-empty and of the documented pixel size."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from ea_bringup.closed_loop import run_closed_loop
from ea_bringup.loop_config import flight_config
from ea_bringup.plotting import DPI, FIGURE_SIZE, LabelledFlight, flight_colours, plot_all


def test_plots_of_two_flights_have_expected_size_and_content(tmp_path: Path) -> None:
    flights = []
    for mode in ("baseline", "ea"):
        config = flight_config("paper_text", {"controller.mode": mode})
        record = run_closed_loop(config, 0.3, mode_schedule=[(0.15, "ea")] if mode == "baseline" else (),
                                 compute_nees=False)
        flights.append(LabelledFlight(mode, record, config.vehicle, [("position_outage", 0.1, 0.2)]))
    assert flight_colours(flights) == ["#8c564b", "#2ca02c"]
    paths = plot_all(flights, tmp_path)
    assert [p.name for p in paths] == ["trajectory.png", "errors.png", "inputs.png", "diagnostics.png"]
    for path in paths:
        image = mpimg.imread(path)
        assert image.shape[:2] == (round(FIGURE_SIZE[1] * DPI), round(FIGURE_SIZE[0] * DPI))
        # not blank: many distinct colours are drawn
        assert len(np.unique(image.reshape(-1, image.shape[2]), axis=0)) > 50


def test_plot_cli_on_a_recorded_flight(tmp_path: Path) -> None:
    """scripts/plot.py on a real graph bag writes the four PNGs; a non-bag path exits 2."""
    import os
    import subprocess
    import sys

    from ea_bringup.graph import run_graph

    root = Path(__file__).resolve().parents[4]
    run_graph("paper_text", {"sim.faults": "position_outage:0.1-0.2"}, 0.3, tmp_path / "run", 202)
    env = dict(os.environ, EA_BOOTSTRAPPED="1")
    done = subprocess.run([sys.executable, str(root / "scripts" / "plot.py"), str(tmp_path / "run"), "--out",
                           str(tmp_path / "png")], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    for name in ("trajectory", "errors", "inputs", "diagnostics"):
        image = mpimg.imread(tmp_path / "png" / f"{name}.png")
        assert image.shape[:2] == (round(FIGURE_SIZE[1] * DPI), round(FIGURE_SIZE[0] * DPI))
    bad = subprocess.run([sys.executable, str(root / "scripts" / "plot.py"), str(tmp_path)], capture_output=True,
                         text=True, env=env, timeout=60)
    assert bad.returncode == 2 and "not a bag" in bad.stderr


def test_maneuver_demand_of_the_lateral_step_against_closed_forms() -> None:
    from ea_bringup.loop_config import flight_config
    from ea_bringup.results_page import maneuver_demand

    for velocity, rise in ((2.0, 0.5), (8.0, 0.25)):
        config = flight_config("paper_text", {"reference.kind": "lateral_step", "reference.step_velocity_mps": velocity,
                                              "reference.step_rise_s": rise})
        demand = maneuver_demand(config, 8.0)  # the mid-rise instants (t = 2 s, 4 s) lie on its 1 ms grid
        # the C^4 smoothstep's steepest slope is 630 (1/2 · 1/2)^4 = 2.4609 at mid-rise
        assert demand["peak_demand_mps2"] == pytest.approx(velocity * 630.0 / 256.0 / rise, rel=1e-6)
        vehicle = config.vehicle
        budget = 0.9 * 4.0 * vehicle.thrust_constant * (vehicle.max_rotor_speed_rpm * 2.0 * np.pi / 60.0) ** 2
        holdable = np.sqrt(budget**2 - (vehicle.mass * vehicle.gravity) ** 2) / vehicle.mass
        assert demand["available_mps2"] == pytest.approx(holdable, rel=1e-9)
