"""Scores of a flight (ROS-free, plain numpy): the paper's RMSE columns (Table t:err_1), saturation, load factor.

est = ground truth vs estimate (x̃, eq:x_tilde); trk = ground truth vs reference (true tracking
error ε, eq:epsilon_x); perceived = estimate vs reference (ε̂, eq:err_perc).

Everything works on whole flights at once: :func:`flight_errors` turns a FlightRecord into per-row
error arrays in one batched pass (ZYX Euler angles of every row, the reference's 12-state from its
setpoint vectors), and the RMSE functions reduce any subset of rows. The horizontal (world x–y) and
vertical (world z) parts of a position RMSE split its square: horizontal² + vertical² = total².

No compiled kernel is used (a process that only scores a recording never imports numba): the rotation
functions below are the numpy forms of ``ea_model.rotations``' kernels and :func:`load_factors` that of
``ea_model.dynamics.load_factor``, operation for operation, so they give the same numbers
(``test_analysis_metrics.py`` compares them with the kernels).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
from ea_flight.record import FlightRecord
from ea_model.params import VehicleParams
from ea_model.reference_state import SETPOINT_BODY_RATES, SETPOINT_POSITION, SETPOINT_VELOCITY, setpoint_quaternions
from ea_model.state import POS, QUAT, RATE, VEL

# Columns of the paper's 12-state (ξ^I, v^B, Θ = (φ, θ, ψ) ZYX Euler angles, ω^B) that FlightErrors holds.
POSITION12 = slice(0, 3)
VELOCITY12 = slice(3, 6)
EULER12 = slice(6, 9)
RATES12 = slice(9, 12)
YAW = 8  # ψ
# Components of a world (ENU) position: the ground plane and the altitude.
HORIZONTAL = slice(0, 2)
VERTICAL = 2


# ------------------------------------------------------------------------------------ rotations (numpy)


def quat_to_rotmat_rows(quaternions: np.ndarray) -> np.ndarray:
    """(N, 3, 3) R(q) (body to world, eq:quat_def) of (N, 4) unit quaternions (w, x, y, z), C-contiguous;
    ``ea_model.rotations.quat_to_rotmat_many`` in numpy."""
    w, x, y, z = (quaternions[:, i] for i in range(4))
    out = np.empty((quaternions.shape[0], 3, 3))
    out[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[:, 0, 1] = 2.0 * (x * y - w * z)
    out[:, 0, 2] = 2.0 * (x * z + w * y)
    out[:, 1, 0] = 2.0 * (x * y + w * z)
    out[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[:, 1, 2] = 2.0 * (y * z - w * x)
    out[:, 2, 0] = 2.0 * (x * z - w * y)
    out[:, 2, 1] = 2.0 * (y * z + w * x)
    out[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return out


def euler_zyx_rows(quaternions: np.ndarray) -> np.ndarray:
    """(N, 3) ZYX Euler angles (φ, θ, ψ) of (N, 4) unit quaternions, R = Rz(ψ) Ry(θ) Rx(φ): θ in [-π/2, π/2],
    φ and ψ in (-π, π]; ``ea_model.rotations.euler_zyx_from_quat_many`` in numpy."""
    rotation = quat_to_rotmat_rows(quaternions)
    out = np.empty((quaternions.shape[0], 3))
    out[:, 1] = np.arcsin(np.clip(-rotation[:, 2, 0], -1.0, 1.0))
    out[:, 0] = np.arctan2(rotation[:, 2, 1], rotation[:, 2, 2])
    out[:, 2] = np.arctan2(rotation[:, 1, 0], rotation[:, 0, 0])
    return out


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-π, π]."""
    return np.arctan2(np.sin(angle), np.cos(angle))


def euler_state12(states: np.ndarray) -> np.ndarray:
    """The paper's 12-states (ξ^I, v^B, Θ, ω^B) of (N, 13) states (``ea_model.state.to_euler_state``)."""
    states = np.atleast_2d(np.asarray(states, dtype=float))
    quaternions = np.ascontiguousarray(states[:, QUAT])
    return np.concatenate([states[:, POS], states[:, VEL], euler_zyx_rows(quaternions), states[:, RATE]], axis=1)


def setpoint_state12(setpoints: np.ndarray) -> np.ndarray:
    """(N, 12) paper reference states (ξ, v^B = Rᵀ ξ̇, Θ, ω^B) of (N, 19) setpoint vectors
    (``ea_model.reference_state.setpoint_state12``)."""
    setpoints = np.atleast_2d(setpoints)
    quaternions = setpoint_quaternions(setpoints)
    body_velocity = np.einsum("nji,nj->ni", quat_to_rotmat_rows(quaternions), setpoints[:, SETPOINT_VELOCITY])
    return np.concatenate([setpoints[:, SETPOINT_POSITION], body_velocity, euler_zyx_rows(quaternions),
                           setpoints[:, SETPOINT_BODY_RATES]], axis=1)


# ------------------------------------------------------------------------------------ RMSE columns


def rms(values: np.ndarray) -> float:
    """Root mean square of a 1-D array (nan for an empty one)."""
    values = np.asarray(values, dtype=float)
    return float(math.sqrt(np.mean(values**2))) if values.size else float("nan")


def position_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the Euclidean distance between two (N, 3) position tracks [m]."""
    return rms(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1))


def horizontal_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the world x–y distance between two (N, 3) position tracks [m] (ENU: the ground plane)."""
    return rms(np.linalg.norm(np.asarray(a)[:, HORIZONTAL] - np.asarray(b)[:, HORIZONTAL], axis=1))


def vertical_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the world z difference (altitude) of two (N, 3) position tracks [m]."""
    return rms(np.asarray(a)[:, VERTICAL] - np.asarray(b)[:, VERTICAL])


def yaw_rmse_deg(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the wrapped yaw difference of two (N,) yaw tracks [deg]."""
    return math.degrees(rms(wrap_angle(np.asarray(a) - np.asarray(b))))


def one_minus_det(det_correlation: np.ndarray, floor: float = 1e-16) -> np.ndarray:
    """1 − det Σ̄ per row (eq:corr): 0 when Σ̄ = I, towards 1 as the correlations grow; floored at ``floor``
    so a log axis shows Σ̄ = I as the floor (NaN rows stay NaN)."""
    return np.maximum(1.0 - det_correlation, floor)


def nees_band(dof: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided χ² band of the mean NEES of ``runs`` independent samples of dimension ``dof``."""
    from scipy.stats import chi2  # heavy (~1 s to import); only the reports that draw the band need it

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
        true12=euler_state12(record.x_true).reshape(-1, 12),
        hat12=euler_state12(record.x_hat).reshape(-1, 12),
        ref12=setpoint_state12(record.setpoint).reshape(-1, 12),
        saturated=record.saturated,
    )


class RmseScores(TypedDict):
    """The RMSE columns of :func:`rmse_scores` (nan for an empty selection)."""

    est_pos_rmse_m: float
    est_yaw_rmse_deg: float
    trk_pos_rmse_m: float
    trk_horizontal_rmse_m: float
    trk_vertical_rmse_m: float
    trk_yaw_rmse_deg: float
    perceived_trk_pos_rmse_m: float
    perceived_trk_horizontal_rmse_m: float
    perceived_trk_vertical_rmse_m: float
    saturation_fraction: float


#: The RMSE columns of :func:`rmse_scores`, in report order.
RMSE_KEYS = tuple(RmseScores.__annotations__)


def rmse_scores(errors: FlightErrors, rows: np.ndarray | slice = slice(None)) -> RmseScores:
    """The paper's RMSE columns over ``rows`` (a boolean mask or a slice), plus the horizontal/vertical split
    of the true and perceived tracking errors and the saturated fraction; nan for an empty selection."""
    true, hat, ref = errors.true12[rows], errors.hat12[rows], errors.ref12[rows]
    saturated = errors.saturated[rows]
    true_pos, hat_pos, ref_pos = true[:, POSITION12], hat[:, POSITION12], ref[:, POSITION12]
    return {
        "est_pos_rmse_m": position_rmse(true_pos, hat_pos),
        "est_yaw_rmse_deg": yaw_rmse_deg(true[:, YAW], hat[:, YAW]),
        "trk_pos_rmse_m": position_rmse(true_pos, ref_pos),
        "trk_horizontal_rmse_m": horizontal_rmse(true_pos, ref_pos),
        "trk_vertical_rmse_m": vertical_rmse(true_pos, ref_pos),
        "trk_yaw_rmse_deg": yaw_rmse_deg(true[:, YAW], ref[:, YAW]),
        "perceived_trk_pos_rmse_m": position_rmse(hat_pos, ref_pos),
        "perceived_trk_horizontal_rmse_m": horizontal_rmse(hat_pos, ref_pos),
        "perceived_trk_vertical_rmse_m": vertical_rmse(hat_pos, ref_pos),
        "saturation_fraction": float(np.mean(saturated)) if saturated.size else float("nan"),
    }


def flight_duration(record: FlightRecord) -> float:
    """Simulated time the rows cover: last instant plus one row interval [s] (0 for fewer than two rows)."""
    time = record.time
    return float(time[-1] + (time[1] - time[0])) if len(time) > 1 else 0.0


# ------------------------------------------------------------------------------------ load factor


def load_factors(x: np.ndarray, u: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """n̄ = (T^B + f_aero^B) / (m g) of every row (eq:load_factor): (N, 3) load factors in g of (N, 13) states and
    (N, 4) delivered wrenches u = (thrust, τx, τy, τz).

    The body force of eq:wrench: the rotor thrust along z^B, after the induced-drag correction
    T̂_i = k_T Ω_i² − k_V v^B_z Ω_i when k_V > 0 (eq:thrust_single, ``ea_model.mixer.effective_wrench_into``),
    plus the parasitic drag f_aero^B = −c_V ∘ (‖v^B‖ v^B) (eq:aero_thrust); the vehicle's own parameters carry
    no external force. ``ea_model.dynamics.load_factor`` row by row, in the kernels' order of operations.
    """
    vx, vy, vz = x[:, VEL].T  # v^B
    thrust = u[:, 0]
    k_v = vehicle.induced_drag_coefficient
    if k_v != 0.0:
        inverse, allocation, k_t = vehicle.allocation_inverse, vehicle.allocation, vehicle.thrust_constant
        omega = []  # rotor speeds Ω_i = sqrt(T_i / k_T) of the delivered wrench (T_i floored at 1e-12 N)
        for i in range(4):
            total = np.zeros(len(u))
            for j in range(4):
                total = total + inverse[i, j] * u[:, j]
            omega.append(np.sqrt(np.maximum(total, 1e-12) / k_t))
        inflow = np.zeros(len(u))
        for j in range(4):
            inflow = inflow + allocation[0, j] * omega[j]
        thrust = thrust - k_v * vz * inflow
    drag = vehicle.translational_drag
    speed = np.sqrt(vx * vx + vy * vy + vz * vz)
    mass, gravity = vehicle.mass, vehicle.gravity
    out = np.empty((len(u), 3))
    out[:, 0] = -drag[0] * speed * vx / mass / gravity
    out[:, 1] = -drag[1] * speed * vy / mass / gravity
    out[:, 2] = (-drag[2] * speed * vz + thrust) / mass / gravity
    return out


def max_load_factor(record: FlightRecord, vehicle: VehicleParams, skip_s: float = 0.0) -> float | None:
    """max ‖n̄‖ (eq:load_factor) over the rows at or after ``skip_s`` with a finite delivered wrench u_act;
    None if there is none (e.g. a graph run without /sim/applied_wrench)."""
    keep = (record.time >= skip_s) & np.all(np.isfinite(record.u_act), axis=1)
    if not np.any(keep):
        return None
    n = load_factors(record.x_true[keep], record.u_act[keep], vehicle)
    a, b, c = n[:, 0], n[:, 1], n[:, 2]
    return float(np.max(np.sqrt(a * a + b * b + c * c)))
