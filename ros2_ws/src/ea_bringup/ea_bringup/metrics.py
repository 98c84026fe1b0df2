"""Scores of a flight (ROS-free): the paper's RMSE columns (Table t:err_1), saturation, load factor.

est = ground truth vs estimate (x̃, eq:x_tilde); trk = ground truth vs reference (true tracking
error ε, eq:epsilon_x); perceived = estimate vs reference (ε̂, eq:err_perc).
"""

from __future__ import annotations

import math

import numpy as np
from ea_model.rotations import wrap_angle


def rms(values: np.ndarray) -> float:
    """Root mean square of a 1-D array (nan for an empty one)."""
    values = np.asarray(values, dtype=float)
    return float(math.sqrt(np.mean(values**2))) if values.size else float("nan")


def position_rmse(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the Euclidean distance between two (N, 3) position tracks [m]."""
    return rms(np.linalg.norm(np.asarray(a) - np.asarray(b), axis=1))


def yaw_rmse_deg(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of the wrapped yaw difference of two (N,) yaw tracks [deg]."""
    return math.degrees(rms(wrap_angle(np.asarray(a) - np.asarray(b))))


def nees_band(dof: int, runs: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided χ² band of the mean NEES of ``runs`` independent samples of dimension ``dof``."""
    from scipy.stats import chi2

    tail = 0.5 * (1.0 - confidence)
    return (chi2.ppf(tail, dof * runs) / runs, chi2.ppf(1.0 - tail, dof * runs) / runs)
