"""Filter consistency of flown flights: the NEES of /odom against the simulator's truth (not the filter's model).

Flights: the ROS-free closed loop (``fly(config, 20 s, "core")``: ea_sim's plant and sensors, the filter,
the controller) on the paper_text preset, hover and the T = 20 s lemniscate, seeds 0-9 each (even
seeds baseline, odd seeds EA: the controller only shapes the trajectory, the filter knows the
command, so E[NEES] = 6 either way), for every ``estimator.kind`` (ekf, ukf, iekf: each publishes the same
/odom, so the same check applies; the paradigms study gives the lemniscate's over 20 seeds per kind); and one
short graph flight through the real processes.

The NEES is computed here, independently of ea_analysis: from each row's truth and its /odom
vector (estimate + 6x6 pose and twist covariances) with scipy's rotations. Pose block: position and
the attitude error about the *world* axes, Log(R R̂ᵀ) (/odom's pose covariance is about world
axes); twist block: v^B − v̂^B and ω^B − ω̂^B (base_link). A marginal block of a consistent
Gaussian estimate is χ²₆ at every step: mean 6, variance 12.

The band of a run-averaged NEES. The steps of a flight are strongly correlated: the position and
velocity errors of paper_text (10 Hz fixes at σ 1.5 m, velocity process noise 1e-4 m/s per step)
have integrated autocorrelation times of 1.5-6 s (measured), about one independent draw per 20 s
flight; attitude and rate errors decorrelate in 0.1-0.2 s. So the average over 20000 steps of one flight is
far from χ²(6·20000)/20000 (a band of ±0.05 around 6), and treating steps as independent would fail
a consistent filter. What holds for any correlation: the average ε̄_s of one flight has mean 6 and
variance ≤ 12 (the variance of a mean is at most the square of the mean standard deviation,
Cauchy-Schwarz; equality for fully correlated steps), and the seeds are independent. We therefore
take the per-seed means as the sample: their mean over N seeds has mean 6 and variance ≤ 12 / N,
that of χ²(6N)/N, and the 95 % band used is [χ²_{6N}(0.025), χ²_{6N}(0.975)] / N — the band of the
mean of N independent χ²₆ draws, i.e. one effective sample per seed ([4.05, 8.33] for N = 10,
narrower than the per-step band [1.24, 14.45] by about √N; conservative, since a flight is worth at least
one sample: the spread of the per-seed means measured here, 12 / variance, is worth 3-5 samples per seed).

The graph flight is one seed, so its band is that of N = 1 (numerically the per-step band: one flight
is the one sample we can claim without modelling the correlation). It checks that the covariances
the estimator node publishes, as recorded in the bag and read back, are those of a consistent filter.
ROS_DOMAIN_ID 88: the ids 255-259 this file was given are above Fast DDS's limit of 232
(ea_bringup.graph.MAX_DOMAIN_ID).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ea_analysis.consistency import record_block_nees
from ea_analysis.recording import load_recording
from ea_bringup.flight import fly
from ea_flight.flight_config import flight_config
from ea_flight.record import FlightRecord
from ea_model.state import (
    ODOM_ANGULAR,
    ODOM_LINEAR,
    ODOM_ORIENTATION_XYZW,
    ODOM_POSE_COVARIANCE,
    ODOM_POSITION,
    ODOM_TWIST_COVARIANCE,
)
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

PRESET = "paper_text"
SEEDS = tuple(range(10))
DURATION_S = 20.0
BLOCK_DOF = 6
CONFIDENCE = 0.95
KINDS = ("ekf", "ukf", "iekf")
REFERENCES: dict[str, dict[str, Any]] = {"hover": {"reference.kind": "hover"},
              "lemniscate_T20": {"reference.kind": "lemniscate", "reference.period_s": 20.0}}
GRAPH_DOMAIN_ID = 88
GRAPH_DURATION_S = 0.3


def band_of_mean(samples: int, dof: int = BLOCK_DOF, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Two-sided band of the mean of ``samples`` independent χ²_dof values: χ²_{dof·samples} quantiles / samples."""
    tail = 0.5 * (1.0 - confidence)
    return (float(chi2.ppf(tail, dof * samples)) / samples, float(chi2.ppf(1.0 - tail, dof * samples)) / samples)


def quadratic_forms(errors: np.ndarray, covariances: np.ndarray) -> np.ndarray:
    """e_kᵀ P_k⁻¹ e_k for (N, d) errors and (N, d, d) covariances."""
    return np.einsum("ni,ni->n", errors, np.linalg.solve(covariances, errors[..., None])[..., 0])


def independent_block_nees(record: FlightRecord) -> tuple[np.ndarray, np.ndarray]:
    """Per-row (pose NEES, twist NEES) of a record from its truth and /odom vectors, with scipy's rotations."""
    n = len(record)
    truth, odometry = record.x_true, record.odometry
    true_rotation = Rotation.from_quat(truth[:, [7, 8, 9, 6]])  # state quaternion is (w, x, y, z)
    estimated_rotation = Rotation.from_quat(odometry[:, ODOM_ORIENTATION_XYZW])
    world_attitude_error = (true_rotation * estimated_rotation.inv()).as_rotvec()  # R = Exp(φ) R̂
    pose_error = np.hstack([truth[:, 0:3] - odometry[:, ODOM_POSITION], world_attitude_error])
    twist_error = np.hstack([truth[:, 3:6] - odometry[:, ODOM_LINEAR], truth[:, 10:13] - odometry[:, ODOM_ANGULAR]])
    pose_cov = odometry[:, ODOM_POSE_COVARIANCE].reshape(n, BLOCK_DOF, BLOCK_DOF)
    twist_cov = odometry[:, ODOM_TWIST_COVARIANCE].reshape(n, BLOCK_DOF, BLOCK_DOF)
    return quadratic_forms(pose_error, pose_cov), quadratic_forms(twist_error, twist_cov)


@dataclass(frozen=True)
class FlownNees:
    """Run-averaged pose and twist NEES of one flight."""

    seed: int
    mode: str
    pose: float
    twist: float


def fly_seed(reference: str, seed: int, kind: str = "ekf") -> tuple[FlownNees, FlightRecord]:
    """One 20 s core flight of the preset with filter ``kind`` (even seeds baseline, odd seeds EA) and its
    run-averaged NEES."""
    mode = "baseline" if seed % 2 == 0 else "ea"
    config = flight_config(PRESET, {**REFERENCES[reference], "seed": seed, "controller.mode": mode,
                                    "estimator.kind": kind})
    record = fly(config, DURATION_S, "core").record
    assert record is not None
    assert record.stopped_reason == "", record.stopped_reason
    assert len(record) == round(DURATION_S / config.settings.dt)
    pose, twist = independent_block_nees(record)
    assert np.all(np.isfinite(pose)) and np.all(np.isfinite(twist))
    return FlownNees(seed, mode, float(pose.mean()), float(twist.mean())), record


@functools.cache
def monte_carlo(reference: str, kind: str = "ekf") -> tuple[tuple[FlownNees, ...], FlightRecord]:
    """The run-averaged NEES of every seed, and the record of the first seed (the others are not kept)."""
    first, first_record = fly_seed(reference, SEEDS[0], kind)
    return (first, *(fly_seed(reference, seed, kind)[0] for seed in SEEDS[1:])), first_record


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("reference", sorted(REFERENCES))
def test_mean_nees_over_seeds_lies_in_the_band_of_that_mean(reference: str, kind: str) -> None:
    flights = monte_carlo(reference, kind)[0]
    low, high = band_of_mean(len(flights))
    pose = np.array([f.pose for f in flights])
    twist = np.array([f.twist for f in flights])
    # figures (the spread of the per-seed means gives the effective samples per seed, 12 / variance)
    print(f"{PRESET} {reference} {kind}, {len(flights)} seeds: pose NEES {pose.mean():.3f} (per seed {pose.min():.2f}-"
          f"{pose.max():.2f}, sd {pose.std(ddof=1):.2f}), twist NEES {twist.mean():.3f} (per seed {twist.min():.2f}-"
          f"{twist.max():.2f}, sd {twist.std(ddof=1):.2f}); band of the mean [{low:.2f}, {high:.2f}]")
    assert low <= pose.mean() <= high, (reference, kind, "pose", pose.mean(), (low, high), pose)
    assert low <= twist.mean() <= high, (reference, kind, "twist", twist.mean(), (low, high), twist)


def test_ea_analysis_nees_equals_the_independent_computation() -> None:
    """The library's batched NEES (ea_model rotations, stacked solve) agrees with scipy's rotations here."""
    first_record = monte_carlo("lemniscate_T20", "ekf")[1]
    mine_pose, mine_twist = independent_block_nees(first_record)
    library_pose, library_twist = record_block_nees(first_record)
    np.testing.assert_allclose(library_pose, mine_pose, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(library_twist, mine_twist, rtol=1e-6, atol=1e-9)


def test_graph_flight_nees_lies_in_its_band(tmp_path: Path) -> None:
    """One flight through the real processes: the bag's /odom against the bag's ground truth."""
    config = flight_config(PRESET, {"seed": 0})
    result = fly(config, GRAPH_DURATION_S, "graph", tmp_path / "run", domain_id=GRAPH_DOMAIN_ID)
    assert result.recording is not None
    record = load_recording(result.recording)
    assert len(record) == round(GRAPH_DURATION_S / config.settings.dt)
    pose_steps, twist_steps = independent_block_nees(record)
    pose, twist = float(pose_steps.mean()), float(twist_steps.mean())
    low, high = band_of_mean(1)
    print(f"graph {PRESET} {GRAPH_DURATION_S} s: pose NEES {pose:.3f}, twist NEES {twist:.3f}, "
          f"band of one flight [{low:.2f}, {high:.2f}]")
    assert low <= pose <= high, ("graph pose NEES", pose, (low, high))
    assert low <= twist <= high, ("graph twist NEES", twist, (low, high))
