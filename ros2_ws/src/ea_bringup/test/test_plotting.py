"""Figures are written, non-empty and of the documented pixel size."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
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
