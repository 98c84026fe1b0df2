"""Everything the claims page takes from one flight's record: the numbers of its row in ``results/claims/flights.csv``
and the binned curves between position fixes (``fix_bins.csv``), computed once, where the record is (ROS-free).

The numbers are those of :mod:`ea_analysis.claims_signals` (the separation test over position and over position
and velocity, control effort, load factor, 1 − det Σ̄), :mod:`ea_analysis.claims_tube` (the tube, for the
flatness law, whose nominal error dynamics the paper's F stands for; NaN for the public code's LQR) and
:mod:`ea_analysis.claims_fixes` (dead reckoning between fixes). Nothing here flies.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from ea_flight.flight_config import FlightConfig
from ea_flight.record import FlightRecord

from ea_analysis.claims_fixes import FixBin, fix_bins, fix_numbers
from ea_analysis.claims_signals import (
    awareness_numbers,
    effort_numbers,
    error_signals,
    load_numbers,
    separation_numbers,
)
from ea_analysis.claims_tube import TubeNumbers, TubeSeries, error_dynamics, tube

SKIP_S = 1.0
"""The start-up transient left out of the tube, the fix bins and 1 − det Σ̄ [s] (the separation test and the
effort use the whole flight, like the sweep's RMSEs)."""

TUBE_KEYS = tuple(TubeNumbers.__annotations__)


def tube_of(record: FlightRecord, config: FlightConfig) -> tuple[TubeNumbers, TubeSeries] | None:
    """The tube of a flatness-law flight longer than :data:`SKIP_S` (None otherwise: the public code's LQR has no
    per-axis (K_p, K_v) error dynamics to take F from)."""
    if config.controller.virtual_input != "flatness" or record.time[-1] <= 2.0 * SKIP_S:
        return None
    flatness = config.controller.flatness
    return tube(error_signals(record), error_dynamics(flatness.position_gain, flatness.velocity_gain), SKIP_S)


def record_numbers(record: FlightRecord, config: FlightConfig) -> tuple[dict[str, float], list[FixBin]]:
    """(the claims' numbers of one flight, its binned curves between fixes: none without position fixes)."""
    signals = error_signals(record)
    position = separation_numbers(signals.perceived_pos, signals.est_pos)
    full = separation_numbers(signals.perceived, signals.est)
    out: dict[str, float] = {"separation_ratio": position["separation_ratio"], "cross_term": position["cross_term"],
                             "separation_ratio_pos_vel": full["separation_ratio"],
                             "cross_term_pos_vel": full["cross_term"]}
    out.update(effort_numbers(record, config.vehicle))
    out.update(load_numbers(record, config.vehicle))
    out.update(awareness_numbers(record, SKIP_S))
    found = tube_of(record, config)
    tube_numbers: Mapping[str, float] = (dict(zip(TUBE_KEYS, (found[0][k] for k in TUBE_KEYS), strict=True))  # type: ignore[literal-required]
                                         if found else dict.fromkeys(TUBE_KEYS, math.nan))
    out.update(tube_numbers)
    bins = fix_bins(record, config, SKIP_S) if config.sensors.position.enabled else []
    out.update(fix_numbers(bins, record, SKIP_S))
    return out, bins
