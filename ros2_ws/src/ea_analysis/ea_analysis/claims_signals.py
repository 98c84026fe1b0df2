"""Per-step signals of a flight that the paper's claims are about, and the per-flight numbers made of them (ROS-free).

The paper's three errors (eq:epsilon_x, eq:err_perc, eq:x_tilde), in world position and velocity:

* true tracking error ε = x − x_ref,
* perceived tracking error ε̂ = x̂ − x_ref (what the controller acts on),
* estimation error x̃ = x − x̂,

so that ε = ε̂ + x̃ exactly and ‖ε‖² = ‖ε̂‖² + ‖x̃‖² + 2 ε̂ᵀx̃. Under linear separation (an unbiased optimal
estimate is orthogonal to its error, and the reference is deterministic) the cross term vanishes in expectation;
:func:`separation_numbers` measures the ratio ‖ε‖² / (‖ε̂‖² + ‖x̃‖²) and the normalized cross term
E[ε̂ᵀx̃] / √(E‖ε̂‖² E‖x̃‖²) (a correlation in [−1, 1]) over a flight (prop:fallacy). Over position the time
averages are fixed by the three RMSEs a sweep's rows already hold (:func:`separation_from_rmse`).

Also: each input over its rotor limit (the control effort of fig:comp_ctrl_2), the load factor against the
centripetal acceleration (eq:load_factor, fig:load), the inertial norms of fig:inertial and 1 − det Σ̄
(eq:corr, fig:EA_2). Plain numpy; no kernel is compiled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
from ea_controller.diagnostics import D_DET_CORRELATION
from ea_flight.record import FlightRecord
from ea_model.params import VehicleParams
from ea_model.reference_state import SETPOINT_ACCELERATION, SETPOINT_POSITION, SETPOINT_VELOCITY
from ea_model.state import POS, QUAT, RATE, VEL

from ea_analysis.metrics import load_factors, quat_to_rotmat_rows
from ea_analysis.plotting import input_limits

INPUTS = ("thrust", "tau_x", "tau_y", "tau_z")
"""The four inputs of eq:u_com, in the order of a record's u_cmd columns."""


@dataclass(frozen=True)
class ErrorSignals:
    """A flight's three errors per control step, world frame: position (N, 3) and velocity (N, 3) of each."""

    time: np.ndarray
    trk_pos: np.ndarray  # ε_ξ = x − x_ref
    perceived_pos: np.ndarray  # ε̂_ξ = x̂ − x_ref
    est_pos: np.ndarray  # x̃_ξ = x − x̂
    trk_vel: np.ndarray
    perceived_vel: np.ndarray
    est_vel: np.ndarray

    @property
    def perceived(self) -> np.ndarray:
        """(N, 6) ε̂ = (ε̂_ξ, ε̂_v): position and world velocity."""
        return np.hstack([self.perceived_pos, self.perceived_vel])

    @property
    def est(self) -> np.ndarray:
        """(N, 6) x̃ = (x̃_ξ, x̃_v)."""
        return np.hstack([self.est_pos, self.est_vel])

    @property
    def trk(self) -> np.ndarray:
        """(N, 6) ε = (ε_ξ, ε_v)."""
        return np.hstack([self.trk_pos, self.trk_vel])


def world_velocity(states: np.ndarray) -> np.ndarray:
    """(N, 3) R(q) v^B of (N, 13) states (eq:trans_kin)."""
    rotation = quat_to_rotmat_rows(np.ascontiguousarray(states[:, QUAT]))
    return np.einsum("nij,nj->ni", rotation, states[:, VEL])


def error_signals(record: FlightRecord) -> ErrorSignals:
    """The three errors of every row of ``record`` (see the module docstring)."""
    truth, estimate = record.x_true, record.x_hat
    ref_pos, ref_vel = record.setpoint[:, SETPOINT_POSITION], record.setpoint[:, SETPOINT_VELOCITY]
    true_vel, hat_vel = world_velocity(truth), world_velocity(estimate)
    return ErrorSignals(time=record.time, trk_pos=truth[:, POS] - ref_pos, perceived_pos=estimate[:, POS] - ref_pos,
                        est_pos=truth[:, POS] - estimate[:, POS], trk_vel=true_vel - ref_vel,
                        perceived_vel=hat_vel - ref_vel, est_vel=true_vel - hat_vel)


# ------------------------------------------------------------------------------------ separation (prop:fallacy)


class SeparationNumbers(TypedDict):
    """The separation test of one flight (position): ratio ‖ε‖² / (‖ε̂‖² + ‖x̃‖²) of the time means and the
    normalized cross term E[ε̂ᵀx̃] / √(E‖ε̂‖² E‖x̃‖²)."""

    separation_ratio: float
    cross_term: float


def separation_numbers(perceived: np.ndarray, est: np.ndarray) -> SeparationNumbers:
    """The separation test over rows of ε̂ and x̃ (any dimension; ε = ε̂ + x̃): NaN when either error is zero."""
    perceived_sq = float(np.mean(np.sum(perceived * perceived, axis=1)))
    est_sq = float(np.mean(np.sum(est * est, axis=1)))
    cross = float(np.mean(np.sum(perceived * est, axis=1)))
    total = perceived_sq + est_sq
    scale = math.sqrt(perceived_sq * est_sq)
    return SeparationNumbers(separation_ratio=(total + 2.0 * cross) / total if total > 0 else math.nan,
                             cross_term=cross / scale if scale > 0 else math.nan)


def separation_from_rmse(trk: float, perceived: float, est: float) -> SeparationNumbers:
    """The same numbers from a flight's three position RMSEs over the same rows (trk² = perceived² + est² +
    2 E[ε̂ᵀx̃]): what a sweep's rows already determine."""
    total = perceived * perceived + est * est
    scale = perceived * est
    return SeparationNumbers(separation_ratio=trk * trk / total if total > 0 else math.nan,
                             cross_term=(trk * trk - total) / (2.0 * scale) if scale > 0 else math.nan)


# ------------------------------------------------------------------------------------ control effort (fig:comp_ctrl)


def effort_numbers(record: FlightRecord, vehicle: VehicleParams) -> dict[str, float]:
    """Each commanded input over its limit (``ea_analysis.plotting.input_limits``: thrust over the rotors' total,
    each torque over its range at hover): ``effort_{input}_rms`` and ``_peak``, and ``effort_total_rms``, the mean of
    the four normalized RMS values (the 'total expenditure' of fig:comp_ctrl_2); NaN for an input whose limit is 0."""
    limits = [max(abs(low), abs(high)) for low, high in input_limits(vehicle)]
    out: dict[str, float] = {}
    for i, name in enumerate(INPUTS):
        if not limits[i] > 0:  # a vehicle with no such range (the public code's wrench box): nothing to divide by
            out[f"effort_{name}_rms"] = out[f"effort_{name}_peak"] = math.nan
            continue
        normalized = record.u_cmd[:, i] / limits[i]
        out[f"effort_{name}_rms"] = float(math.sqrt(np.mean(normalized**2)))
        out[f"effort_{name}_peak"] = float(np.max(np.abs(normalized)))
    out["effort_total_rms"] = float(np.mean([out[f"effort_{name}_rms"] for name in INPUTS]))
    return out


# ------------------------------------------------------------------------------------ load factor, inertial norms


def centripetal_acceleration(velocity: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
    """(N,) ‖a − (a·v̂) v̂‖: the part of the acceleration normal to the velocity (0 where the speed is 0)."""
    speed = np.linalg.norm(velocity, axis=1)
    unit = np.divide(velocity, speed[:, None], out=np.zeros_like(velocity), where=speed[:, None] > 1e-9)
    tangential = np.sum(acceleration * unit, axis=1)
    return np.linalg.norm(acceleration - tangential[:, None] * unit, axis=1)


def load_numbers(record: FlightRecord, vehicle: VehicleParams) -> dict[str, float]:
    """The load factor ‖n̄‖ (eq:load_factor, from the true state and the delivered wrench): peak and mean; the
    reference's peak centripetal acceleration; the peak specific-force and body-rate norms (fig:inertial)."""
    keep = np.all(np.isfinite(record.u_act), axis=1)
    load = np.linalg.norm(load_factors(record.x_true[keep], record.u_act[keep], vehicle), axis=1)
    centripetal = centripetal_acceleration(record.setpoint[:, SETPOINT_VELOCITY],
                                           record.setpoint[:, SETPOINT_ACCELERATION])
    rates = np.linalg.norm(record.x_true[:, RATE], axis=1)
    return {"load_factor_peak": float(np.max(load)) if load.size else math.nan,
            "load_factor_mean": float(np.mean(load)) if load.size else math.nan,
            "centripetal_peak_mps2": float(np.max(centripetal)),
            "specific_force_peak_mps2": float(np.max(load)) * vehicle.gravity if load.size else math.nan,
            "body_rate_peak_radps": float(np.max(rates))}


def load_series(record: FlightRecord, vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(centripetal acceleration of the reference [m/s²], ‖n̄‖) per row with a delivered wrench (fig:load)."""
    keep = np.all(np.isfinite(record.u_act), axis=1)
    load = np.linalg.norm(load_factors(record.x_true[keep], record.u_act[keep], vehicle), axis=1)
    centripetal = centripetal_acceleration(record.setpoint[keep][:, SETPOINT_VELOCITY],
                                           record.setpoint[keep][:, SETPOINT_ACCELERATION])
    return centripetal, load


def level_turn_load_factor(centripetal: np.ndarray, gravity: float) -> np.ndarray:
    """‖n̄‖ = √(1 + (a_c / g)²): the load factor of a level turn at centripetal acceleration a_c, the closed form
    fig:load draws (thrust balances gravity and supplies a_c)."""
    return np.sqrt(1.0 + (np.asarray(centripetal) / gravity) ** 2)


# ------------------------------------------------------------------------------------ awareness (eq:corr)


def awareness_numbers(record: FlightRecord, settle_s: float = 1.0) -> dict[str, float]:
    """1 − det Σ̄ over the rows after ``settle_s`` (the filter's start-up transient left out): mean and max."""
    det = record.diagnostics[record.time >= settle_s, D_DET_CORRELATION]
    det = det[np.isfinite(det)]
    if not det.size:
        return {"one_minus_det_mean": math.nan, "one_minus_det_max": math.nan}
    return {"one_minus_det_mean": float(np.mean(1.0 - det)), "one_minus_det_max": float(np.max(1.0 - det))}
