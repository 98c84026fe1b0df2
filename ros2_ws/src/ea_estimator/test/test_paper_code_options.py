"""The two estimator options that reproduce the public code's filter (``config/paper_code_literal.yaml``).

* ``estimator.first_update_step``: the code's first measurement update is at its sample 1 (S_Solve.m's loop
  starts at k = 2), so with 1 the samples of step 0 are dropped: not fused, not counted;
* ``estimator.attitude_residual: paper_code_unwrapped_yaw``: the code's yaw residual y − x̂ is a difference of
  Euler yaws wrapped at the previous step, not wrapped itself (S_Solve.m 34). Away from ±π the filter is the
  default one bit for bit; when the previous measurement and the previous estimate lie on opposite sides of
  ±π the residual carries an extra ∓2π (a rotation about the world z axis), and the update kicks the yaw by
  ∓2π K. Checked against the Kalman gain and scipy's rotations.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from ea_estimator.config import AttitudeResidual, EstimatorConfig
from ea_estimator.ekf import Estimator
from ea_model.params import VehicleParams
from ea_model.settings import InitialConditions
from ea_model.state import make_state
from scipy.spatial.transform import Rotation

PARAMS = VehicleParams()
DT = 1e-3
HOVER = np.array([PARAMS.hover_thrust, 0.0, 0.0, 0.0])
ATTITUDE_VARIANCE = 3.0e-4  # σ² of the AHRS; P_att = 1e-4 below, so K = 1/4 at the first update
UNWRAPPED = AttitudeResidual.PAPER_CODE_UNWRAPPED_YAW


def _quaternion_wxyz(roll: float, pitch: float, yaw: float) -> np.ndarray:
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    return np.array([w, x, y, z])


def _euler(q_wxyz: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) of a quaternion (w, x, y, z), by scipy."""
    return Rotation.from_quat([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]]).as_euler("ZYX")[::-1]


def _estimator(attitude_residual: AttitudeResidual = AttitudeResidual.ROTATION_VECTOR, first_update_step: int = 0,
               yaw: float = 0.3) -> Estimator:
    config = EstimatorConfig(process_noise_std=(0.0, 0.0, 0.0, 0.0), initial_std=(0.1, 0.1, 0.01, 0.1),
                             gating_enabled=False, attitude_residual=attitude_residual,
                             first_update_step=first_update_step)
    x0 = make_state(np.zeros(3), np.zeros(3), _quaternion_wxyz(0.1, -0.2, yaw), np.zeros(3))
    return Estimator(DT, PARAMS, config, InitialConditions(state=tuple(x0), command=tuple(HOVER)))


def _step_messages(messages: SimpleNamespace, k: int, yaw: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IMU (gyro + attitude), position and velocity vectors of step k (small deterministic offsets)."""
    wiggle = 1e-4 * math.sin(0.7 * k + 0.3)
    imu = messages.imu_message(gyro=np.array([wiggle, -wiggle, 0.5 * wiggle]), gyro_variance=1e-6,
                               quaternion_wxyz=_quaternion_wxyz(0.1 + wiggle, -0.2, yaw + wiggle),
                               attitude_variance=ATTITUDE_VARIANCE)
    return (imu, messages.position_message(np.array([wiggle, 0.0, -wiggle]), 1e-4),
            messages.velocity_message(np.array([0.0, wiggle, 0.0]), 1e-4))


def test_first_update_step_drops_the_samples_before_it(messages: SimpleNamespace) -> None:
    """first_update_step = 1: step 0's samples leave x and P untouched and uncounted; from step 1 the filter is
    the default one that was never given step 0's samples."""
    late = _estimator(first_update_step=1)
    never = _estimator()
    x0, p0 = late.x.copy(), late.covariance.copy()
    late.fuse(*_step_messages(messages, 0, 0.3))
    assert np.array_equal(late.x, x0) and np.array_equal(late.covariance, p0)
    assert all(c == {"accepted": 0, "rejected": 0, "stale": 0} for c in late.counters.values())
    for k in range(1, 6):
        for estimator in (late, never):
            estimator.predict(HOVER)
            estimator.fuse(*_step_messages(messages, k, 0.3))
    assert np.array_equal(late.x, never.x) and np.array_equal(late.covariance, never.covariance)
    assert late.counters["attitude"]["accepted"] == 5 and late.counters["position"]["accepted"] == 5
    default = _estimator()
    default.fuse(*_step_messages(messages, 0, 0.3))
    assert not np.array_equal(default.x, x0)  # the default fuses at t = 0


def test_unwrapped_yaw_residual_equals_the_default_away_from_the_cut(messages: SimpleNamespace) -> None:
    """Yaw far from ±π: the code's residual is the wrap-free one, so x and P are the default's bit for bit."""
    code, default = _estimator(UNWRAPPED), _estimator()
    for k in range(20):
        for estimator in (code, default):
            if k:
                estimator.predict(HOVER)
            estimator.fuse(*_step_messages(messages, k, 0.3 + 0.01 * k))
    assert np.array_equal(code.x, default.x) and np.array_equal(code.covariance, default.covariance)


def test_unwrapped_yaw_residual_kicks_the_yaw_across_the_cut(messages: SimpleNamespace) -> None:
    """Estimate just below +π, measurement just across it: step 0 is an ordinary update (the code's measured yaw
    is its previous truth, π − 1e-4, plus the step's change); at step 1 the previous measurement (−π + 1e-4) and
    the previous estimate (< π) straddle the cut, the residual is −2π + 2e-4 about the world z axis, and the
    yaw jumps by −2π K (K = P_att / (P_att + σ²)) with roll and pitch kept; the default filter does not move."""
    below, across = math.pi - 1e-4, -math.pi + 1e-4
    code, default = _estimator(UNWRAPPED, yaw=below), _estimator(yaw=below)
    imu = messages.imu_message(quaternion_wxyz=_quaternion_wxyz(0.1, -0.2, across),
                               attitude_variance=ATTITUDE_VARIANCE)
    for estimator in (code, default):
        estimator.fuse(imu)
    np.testing.assert_array_equal(code.x, default.x)  # step 0: no straddle yet
    assert 0.0 < _euler(code.x[6:10])[2] < math.pi  # the estimate moved a quarter of the way: still below +π
    for estimator in (code, default):
        estimator.predict(HOVER)
    attitude_variance = np.diag(code.covariance)[6:9]
    gain = attitude_variance / (attitude_variance + ATTITUDE_VARIANCE)
    np.testing.assert_allclose(gain, 0.2, rtol=1e-3)  # (0.75 P) / (0.75 P + 3 P)
    before = _euler(code.x[6:10])
    for estimator in (code, default):
        estimator.fuse(imu)
    after = _euler(code.x[6:10])
    kick = math.remainder(after[2] - before[2], 2.0 * math.pi)
    assert kick == pytest.approx(-2.0 * math.pi * float(gain.mean()), abs=2e-3)
    np.testing.assert_allclose(after[0:2], before[0:2], atol=2e-3)  # a rotation about the world z axis
    default_kick = math.remainder(_euler(default.x[6:10])[2] - before[2], 2.0 * math.pi)
    assert abs(default_kick) < 1e-4
    assert code.counters["attitude"] == default.counters["attitude"] == {"accepted": 2, "rejected": 0, "stale": 0}

