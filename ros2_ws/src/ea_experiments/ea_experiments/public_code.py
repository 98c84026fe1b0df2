"""What the paper's public code itself says about EA: the literal preset flown noise-free (the page is ea_analysis').

The ``paper_code_literal`` preset reproduces the public MATLAB code (``ansfl/Estimation-Aware-Control``)
as published. Without noise (plant process noise zero, sensor noise scaled to zero; the filter keeps its
W and V, as the code's w = v = 0), one cycle of T = 20 s and five cycles of T = 10 s give the code's own EA
effect on tracking: :func:`fly_noise_free` flies both modes of each case and scores them into the rows of
:mod:`ea_analysis.public_code_page`, which writes ``docs/public_code.md`` and ``results/public_code.csv``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from ea_analysis.public_code_page import PRESET, NoiseFreeRow
from ea_analysis.scoring import score_record
from ea_bringup.flight import fly
from ea_flight.flight_config import flight_config

#: (period [s], cycles) of the noise-free comparison, as in issue 24.
CASES: tuple[tuple[float, int], ...] = ((20.0, 1), (10.0, 5))


def noise_free_overrides(duration_s: float) -> dict[str, object]:
    """No plant process noise and sensor noise scaled to zero over the flight (the filter keeps W and V)."""
    return {"sim.process_noise_std": [0.0, 0.0, 0.0, 0.0], "sim.faults": f"noise_scale:0-{duration_s + 1.0:g}:1e-300"}


def fly_noise_free(cases: Sequence[tuple[float, int]] = CASES) -> list[NoiseFreeRow]:
    """Both modes of every case on the ROS-free loop (bit-identical to the graph), scored like any flight."""
    rows = []
    for period, cycles in cases:
        duration = period * cycles
        trk: dict[str, float] = {}
        for mode in ("baseline", "ea"):
            config = flight_config(PRESET, {"reference.period_s": period, "reference.mean_speed_mps": 0.0,
                                            "controller.mode": mode, **noise_free_overrides(duration)})
            result = fly(config, duration, "core")
            if result.record is None:
                raise RuntimeError(f"the core flight of T = {period:g} s, {mode} returned no record")
            tracking = score_record(result.record)["trk_pos_rmse_m"]
            trk[mode] = math.nan if tracking is None else tracking  # None: not finite
        rows.append(NoiseFreeRow(period, cycles, trk["baseline"], trk["ea"]))
    return rows
