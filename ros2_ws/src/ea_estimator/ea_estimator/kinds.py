"""Which filter a flight runs (``estimator.kind``, ``estimator.disturbance_states``), built in one place.

Every kind is an :class:`ea_estimator.ekf.Estimator`: the same methods (``predict``, ``fuse``,
``count_stale``, ``odometry``, ``nees``, ``counters``), the same 12-dim error coordinates of
:mod:`ea_model.state` for its published covariance, the same measurement models and sensor schedule, so
the EA term, scoring, NEES, replay and the graph use any kind unchanged. A kind whose step is more than the
EKF's kernels (``fuses_in_kernel`` false) is stepped one step at a time by a real-time catch-up.
"""

from __future__ import annotations

from ea_model.params import VehicleParams
from ea_model.settings import InitialConditions

from ea_estimator.config import EstimatorConfig, EstimatorKind
from ea_estimator.ekf import Estimator


def make_estimator(dt: float, params: VehicleParams, config: EstimatorConfig,
                   initial: InitialConditions | None = None) -> Estimator:
    """The filter ``config`` asks for, started at ``initial`` (see the module docstring)."""
    if config.disturbance_states:
        from ea_estimator.ekf_disturbance import DisturbanceEstimator  # only when asked: its kernels are its own

        return DisturbanceEstimator(dt, params, config, initial)
    if config.kind == EstimatorKind.UKF:
        from ea_estimator.ukf import UnscentedEstimator  # only when asked: its kernels are its own

        return UnscentedEstimator(dt, params, config, initial)
    if config.kind == EstimatorKind.IEKF:
        from ea_estimator.iekf import InvariantEstimator  # only when asked: its kernels are its own

        return InvariantEstimator(dt, params, config, initial)
    return Estimator(dt, params, config, initial)
