"""Dead reckoning between position fixes (the Discussion's update-rate bound, fig:update_ratio), from a flight record.

The estimator fuses a position fix every 1/f s (sensors.position.rate_hz) and predicts in between. A row is a fix
when the filter's position variance tr P_ξ (the /odom pose covariance) falls from the row before; every row then
has a time since the last fix τ. Binned over τ (:data:`BINS` equal bins of the fix period), per flight:

* the estimation error ‖x̃_ξ‖ (RMS per bin): the paper's "position error drifts within these uncorrected
  intervals ... and recovers at measurement arrival";
* the filter's own predicted standard deviation √(tr P_ξ) per bin, and the textbook growth of a double
  integrator's position variance from the fix on, tr P_ξ(τ) = tr P_ξ(0) + tr P_v(0) τ² + q τ³ / 3 (q = 3 σ_v² / dt,
  σ_v the estimator's per-step velocity process noise; the position–velocity covariance at the fix taken as 0,
  since /odom does not carry it);
* the yaw input |u_ψ| = |τ_z| per bin: the caption's "aggressive corrections following update gaps".

:func:`fix_numbers` reduces them to a flight's numbers (the drift and yaw ratios); :func:`fix_bins` gives the
binned curves for the CSV the figure is drawn from. Plain numpy.
"""

from __future__ import annotations

import math
from typing import TypedDict

import numpy as np
from ea_flight.flight_config import FlightConfig
from ea_flight.record import FlightRecord
from ea_model.state import ODOM_POSE_COVARIANCE, ODOM_TWIST_COVARIANCE, POS

BINS = 10
"""Equal bins of the fix period over which the curves are averaged."""
_DIAGONAL3 = (0, 7, 14)  # the x, y, z variances in a flattened 6 × 6 covariance


def position_variance(record: FlightRecord) -> np.ndarray:
    """(N,) tr P_ξ: the filter's position variance per row [m²] (the /odom pose covariance)."""
    pose = record.odometry[:, ODOM_POSE_COVARIANCE]
    return np.sum(pose[:, _DIAGONAL3], axis=1)


def velocity_variance(record: FlightRecord) -> np.ndarray:
    """(N,) tr P_v: the filter's body-velocity variance per row [m²/s²] (rotation-invariant: the world's too)."""
    twist = record.odometry[:, ODOM_TWIST_COVARIANCE]
    return np.sum(twist[:, _DIAGONAL3], axis=1)


def fix_rows(variance: np.ndarray) -> np.ndarray:
    """(N,) bool: the rows at which tr P_ξ fell from the row before (a fix was fused); the first row counts as one."""
    out = np.zeros(variance.shape, dtype=bool)
    if variance.size:
        out[0] = True
        out[1:] = variance[1:] < variance[:-1] * (1.0 - 1e-9)
    return out


def since_fix(time: np.ndarray, fixes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(time since the last fix τ [s], index of that fix's row) of every row."""
    last = np.maximum.accumulate(np.where(fixes, np.arange(time.size), 0))
    return time - time[last], last


def double_integrator_variance(position: np.ndarray | float, velocity: np.ndarray | float, q: float,
                               tau: np.ndarray | float) -> np.ndarray:
    """tr P_ξ(τ) = tr P_ξ(0) + tr P_v(0) τ² + q τ³ / 3: the position variance of a double integrator ξ̈ = w driven by
    white noise of intensity q (summed over the axes) from a start with uncorrelated position and velocity."""
    tau = np.asarray(tau, dtype=float)
    return np.asarray(position) + np.asarray(velocity) * tau**2 + q * tau**3 / 3.0


def textbook_variance(record: FlightRecord, config: FlightConfig, fixes: np.ndarray) -> np.ndarray:
    """(N,) the double integrator's tr P_ξ(τ) from the last fix on (see the module docstring)."""
    position, velocity = position_variance(record), velocity_variance(record)
    tau, last = since_fix(record.time, fixes)
    sigma_v = float(config.estimator.process_noise_std[1])
    return double_integrator_variance(position[last], velocity[last], 3.0 * sigma_v * sigma_v / config.settings.dt,
                                      tau)


class FixBin(TypedDict):
    """One bin of time since the last fix of one flight."""

    bin: int
    tau_s: float  # bin centre [s]
    rows: int
    est_rms_m: float  # RMS of ‖x̃_ξ‖ over the bin's rows
    predicted_std_m: float  # √ mean tr P_ξ
    textbook_std_m: float  # √ mean textbook tr P_ξ(τ)
    yaw_input_mean_nm: float  # mean |τ_z|


def fix_period_s(config: FlightConfig) -> float:
    """1 / sensors.position.rate_hz [s]."""
    return 1.0 / float(config.sensors.position.rate_hz)


def fix_bins(record: FlightRecord, config: FlightConfig, skip_s: float = 1.0) -> list[FixBin]:
    """The binned curves of one flight over the rows at or after ``skip_s`` (the start-up transient left out)."""
    variance = position_variance(record)
    fixes = fix_rows(variance)
    tau, _ = since_fix(record.time, fixes)
    textbook = textbook_variance(record, config, fixes)
    error_sq = np.sum((record.x_true[:, POS] - record.x_hat[:, POS]) ** 2, axis=1)
    yaw = np.abs(record.u_cmd[:, 3])
    period = fix_period_s(config)
    keep = record.time >= skip_s
    index = np.minimum((tau / period * BINS).astype(int), BINS - 1)
    out = []
    for b in range(BINS):
        rows = keep & (index == b)
        count = int(np.sum(rows))
        if not count:
            continue
        out.append(FixBin(bin=b, tau_s=(b + 0.5) * period / BINS, rows=count,
                          est_rms_m=float(math.sqrt(np.mean(error_sq[rows]))),
                          predicted_std_m=float(math.sqrt(np.mean(variance[rows]))),
                          textbook_std_m=float(math.sqrt(np.mean(textbook[rows]))),
                          yaw_input_mean_nm=float(np.mean(yaw[rows]))))
    return out


def fix_numbers(bins: list[FixBin], record: FlightRecord, skip_s: float = 1.0) -> dict[str, float]:
    """A flight's numbers: ``fix_drift_ratio`` (RMS ‖x̃_ξ‖ in the last bin before a fix over the first bin after
    one: > 1 when the error drifts between fixes and recovers at them), ``fix_predicted_growth`` (the same for the
    filter's predicted std), ``fix_yaw_ratio`` (mean |τ_z| in the first bin after a fix over its mean over the
    flight: > 1 when fixes are followed by larger yaw inputs) and ``fixes_fused`` (the rows that are fixes)."""
    if not bins:
        return {"fix_drift_ratio": math.nan, "fix_predicted_growth": math.nan, "fix_yaw_ratio": math.nan,
                "fixes_fused": 0.0}
    first, last = bins[0], bins[-1]
    keep = record.time >= skip_s
    overall = float(np.mean(np.abs(record.u_cmd[keep, 3])))
    return {"fix_drift_ratio": last["est_rms_m"] / first["est_rms_m"] if first["est_rms_m"] > 0 else math.nan,
            "fix_predicted_growth": (last["predicted_std_m"] / first["predicted_std_m"]
                                     if first["predicted_std_m"] > 0 else math.nan),
            "fix_yaw_ratio": first["yaw_input_mean_nm"] / overall if overall > 0 else math.nan,
            "fixes_fused": float(np.sum(fix_rows(position_variance(record))[keep]))}


def yaw_excess_ratio(record: FlightRecord, config: FlightConfig, reference: FlightRecord, skip_s: float = 1.0
                     ) -> float:
    """Mean |τ_z| over the rows in the first bin after a fix of ``record`` over the mean |τ_z| of ``reference`` (the
    same flight, seed and trajectory at the preset's 10 Hz) over the same rows: > 1 when the yaw input after a fix
    exceeds what the same instants ask with fixes ten times a second (the trajectory's own yaw demand, which a
    per-flight ratio would confound with the fixes' phase, cancels). NaN when the rows do not line up."""
    rows = min(len(record), len(reference))
    if rows == 0 or not np.array_equal(record.step[:rows], reference.step[:rows]):
        return math.nan
    tau, _ = since_fix(record.time[:rows], fix_rows(position_variance(record)[:rows]))
    first = (record.time[:rows] >= skip_s) & (tau < fix_period_s(config) / BINS)
    denominator = float(np.mean(np.abs(reference.u_cmd[:rows][first, 3]))) if np.any(first) else math.nan
    if not denominator > 0:
        return math.nan
    return float(np.mean(np.abs(record.u_cmd[:rows][first, 3]))) / denominator
