"""Scores of a flight (ROS-free): the paper's RMSE columns (Table t:err_1), saturation, load factor.

est = ground truth vs estimate (x̃, eq:x_tilde); trk = ground truth vs reference (true tracking
error ε, eq:epsilon_x); perceived = estimate vs reference (ε̂, eq:err_perc).

Everything works on whole flights at once: :func:`flight_errors` turns a FlightRecord into per-row
error arrays in one batched pass (ZYX Euler angles of every row through
``ea_model.state.to_euler_state`` on (N, 13), the reference's 12-state through
``ea_model.reference_state.setpoint_state12``), and the RMSE functions reduce any subset of rows.
The horizontal (world x–y) and vertical (world z) parts of a position RMSE split its square:
horizontal² + vertical² = total².
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ea_flight.record import FlightRecord
from ea_model.dynamics import specific_force_into
from ea_model.jit import kernel
from ea_model.params import P_GRAVITY, VehicleParams
from ea_model.reference_state import setpoint_state12
from ea_model.rotations import wrap_angle
from ea_model.state import to_euler_state

YAW = 8  # ψ in the paper's 12-state (ξ, v^B, Θ = (φ, θ, ψ), ω^B)


def rms(values: np.ndarray) -> float:
    """Root mean square of a 1-D array (nan for an empty one)."""
    values = np.asarray(values, dtype=float)
    return float(math.sqrt(np.mean(values**2))) if values.size else float("nan")


def position_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the Euclidean distance between two (N, 3) position tracks [m]."""
    return rms(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1))


def horizontal_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the world x–y distance between two (N, 3) position tracks [m] (ENU: the ground plane)."""
    return rms(np.linalg.norm(np.asarray(a)[:, 0:2] - np.asarray(b)[:, 0:2], axis=1))


def vertical_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the world z difference (altitude) of two (N, 3) position tracks [m]."""
    return rms(np.asarray(a)[:, 2] - np.asarray(b)[:, 2])


def yaw_rmse_deg(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the wrapped yaw difference of two (N,) yaw tracks [deg]."""
    return math.degrees(rms(np.asarray(wrap_angle(np.asarray(a) - np.asarray(b)))))


def one_minus_det(det_correlation: np.ndarray, floor: float = 1e-16) -> np.ndarray:
    """1 − det Σ̄ per row (eq:corr): 0 when Σ̄ = I, towards 1 as the correlations grow; floored at ``floor``
    so a log axis shows Σ̄ = I as the floor (NaN rows stay NaN)."""
    return np.maximum(1.0 - det_correlation, floor)


def nees_band(dof: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided χ² band of the mean NEES of ``runs`` independent samples of dimension ``dof``."""
    from scipy.stats import chi2

    tail = 0.5 * (1.0 - confidence)
    return (chi2.ppf(tail, dof * runs) / runs, chi2.ppf(1.0 - tail, dof * runs) / runs)


@dataclass(frozen=True)
class FlightErrors:
    """Per-row tracks of a flight in the paper's 12-state coordinates (ξ^I, v^B, Θ = ZYX Euler, ω^B).

    ``true12`` is the ground truth, ``hat12`` the estimate (/odom), ``ref12`` the reference (/reference).
    """

    time: np.ndarray  # (N,) t_k [s]
    true12: np.ndarray  # (N, 12)
    hat12: np.ndarray  # (N, 12)
    ref12: np.ndarray  # (N, 12)
    saturated: np.ndarray  # (N,) bool

    def __len__(self) -> int:
        return int(self.time.shape[0])


def flight_errors(record: FlightRecord) -> FlightErrors:
    """The 12-state tracks of every row of ``record`` (batched: no per-row Python loop)."""
    return FlightErrors(
        time=record.time,
        true12=to_euler_state(record.x_true).reshape(-1, 12),
        hat12=to_euler_state(record.x_hat).reshape(-1, 12),
        ref12=setpoint_state12(record.setpoint).reshape(-1, 12),
        saturated=record.saturated,
    )


#: The RMSE columns of :func:`rmse_scores`, in report order.
RMSE_KEYS = (
    "est_pos_rmse_m",
    "est_yaw_rmse_deg",
    "trk_pos_rmse_m",
    "trk_horizontal_rmse_m",
    "trk_vertical_rmse_m",
    "trk_yaw_rmse_deg",
    "perceived_trk_pos_rmse_m",
    "perceived_trk_horizontal_rmse_m",
    "perceived_trk_vertical_rmse_m",
    "saturation_fraction",
)


def rmse_scores(errors: FlightErrors, rows: np.ndarray | slice = slice(None)) -> dict[str, float]:
    """The paper's RMSE columns over ``rows`` (a boolean mask or a slice), plus the horizontal/vertical split
    of the true and perceived tracking errors and the saturated fraction; nan for an empty selection."""
    true, hat, ref = errors.true12[rows], errors.hat12[rows], errors.ref12[rows]
    saturated = errors.saturated[rows]
    return {
        "est_pos_rmse_m": position_rmse(true[:, 0:3], hat[:, 0:3]),
        "est_yaw_rmse_deg": yaw_rmse_deg(true[:, YAW], hat[:, YAW]),
        "trk_pos_rmse_m": position_rmse(true[:, 0:3], ref[:, 0:3]),
        "trk_horizontal_rmse_m": horizontal_rmse(true[:, 0:3], ref[:, 0:3]),
        "trk_vertical_rmse_m": vertical_rmse(true[:, 0:3], ref[:, 0:3]),
        "trk_yaw_rmse_deg": yaw_rmse_deg(true[:, YAW], ref[:, YAW]),
        "perceived_trk_pos_rmse_m": position_rmse(hat[:, 0:3], ref[:, 0:3]),
        "perceived_trk_horizontal_rmse_m": horizontal_rmse(hat[:, 0:3], ref[:, 0:3]),
        "perceived_trk_vertical_rmse_m": vertical_rmse(hat[:, 0:3], ref[:, 0:3]),
        "saturation_fraction": float(np.mean(saturated)) if saturated.size else float("nan"),
    }


def flight_duration(record: FlightRecord) -> float:
    """Simulated time the rows cover: last instant plus one row interval [s] (0 for fewer than two rows)."""
    time = record.time
    return float(time[-1] + (time[1] - time[0])) if len(time) > 1 else 0.0


@kernel
def load_factor_norms(
    x: np.ndarray, u: np.ndarray, packed: np.ndarray, allocation: np.ndarray, inverse: np.ndarray
) -> np.ndarray:
    """‖n̄‖ = ‖T^B + f_aero^B‖ / (m g) of every row of (N, 13) states and (N, 4) delivered wrenches."""
    n = x.shape[0]
    out = np.empty(n)
    force = np.empty(3)
    gravity = packed[P_GRAVITY]
    for i in range(n):
        specific_force_into(x[i], u[i], packed, allocation, inverse, force)
        a, b, c = force[0] / gravity, force[1] / gravity, force[2] / gravity
        out[i] = math.sqrt(a * a + b * b + c * c)
    return out


def max_load_factor(record: FlightRecord, vehicle: VehicleParams, skip_s: float = 0.0) -> float | None:
    """max ‖n̄‖ (eq:load_factor) over the rows at or after ``skip_s`` with a finite delivered wrench u_act;
    None if there is none (e.g. a graph run without /sim/applied_wrench)."""
    keep = (record.time >= skip_s) & np.all(np.isfinite(record.u_act), axis=1)
    if not np.any(keep):
        return None
    norms = load_factor_norms(np.ascontiguousarray(record.x_true[keep]), np.ascontiguousarray(record.u_act[keep]),
                              vehicle.packed, vehicle.allocation, vehicle.allocation_inverse)
    return float(np.max(norms))
