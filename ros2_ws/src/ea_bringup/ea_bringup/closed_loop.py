"""The ROS-free closed loop: plant → sensors → EKF → reference → controller, step by step.

This is the exact sequence and stamping the node graph uses, so the graph can be checked against
it (to 1e-9). At step k, t_k = k dt:
  1. the plant's true state x_k and its sensor samples stamped t_k (ea_sim);
  2. the EKF, already predicted to t_k with cmd_{k-1}, fuses every sample stamped t_k → x̂_k, P_k;
  3. the reference at t_k;
  4. the controller turns (x̂_k, twist covariance of P_k, ref_k) into cmd_k (stamped t_k);
  5. the plant integrates to t_{k+1} under cmd_k and the EKF predicts to t_{k+1} with cmd_k.
The nominal start x0 is the reference state at t = 0 (the vehicle starts on it, in motion for a
lemniscate, as the paper does); the true vehicle starts at x0 ⊕ N(0, diag(sim.initial_error_std²)).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from ea_controller.indi import controller_init, controller_step
from ea_controller.virtual_input import lqr_gain
from ea_estimator.ekf import ekf_fuse, ekf_init, ekf_predict, nees, twist_covariance
from ea_model.randomness import stream
from ea_model.reference_state import ReferenceState, project_to_setpoint
from ea_model.state import POS, difference
from ea_reference.reference import make_reference
from ea_sim.plant import plant_init, plant_step
from ea_sim.sensors import make_sensor_suite, sample_sensors

from ea_bringup.loop_config import FlightConfig


def initial_wrench(reference: ReferenceState) -> np.ndarray:
    """Delivered wrench at t = 0: the reference's collective thrust, no torque."""
    return np.array([reference.thrust, 0.0, 0.0, 0.0])


@dataclass
class FlightRecord:
    """Per-step arrays of a flight (index k ↔ time t_k)."""

    time: np.ndarray
    x_true: np.ndarray  # (N, 13)
    x_hat: np.ndarray  # (N, 13)
    covariance_diag: np.ndarray  # (N, 12)
    reference12: np.ndarray  # (N, 12) position, v^B, Euler, omega^B
    u_cmd: np.ndarray  # (N, 4)
    u_act: np.ndarray  # (N, 4) delivered wrench at t_k
    det_correlation: np.ndarray  # (N,) det Σ̄
    awareness_norm: np.ndarray  # (N,) ‖Δ(η)‖
    ea_active: np.ndarray  # (N,) bool
    saturated: np.ndarray  # (N,) bool
    nees: np.ndarray  # (N,) NEES of (x_true, x̂, P) — nan where not computed
    stopped_reason: str = ""
    counters: dict = field(default_factory=dict)


def run_closed_loop(
    config: FlightConfig,
    duration_s: float | None = None,
    mode_schedule: Sequence[tuple[float, str]] = (),
    compute_nees: bool = True,
) -> FlightRecord:
    """Fly ``config`` for ``duration_s`` (default sim.duration_s); optional [(t, mode)] switches."""
    dt = config.settings.dt
    seed = config.settings.seed
    params = config.vehicle
    steps = round((config.plant.duration_s if duration_s is None else duration_s) / dt)
    reference = make_reference(config.reference)
    ref0 = reference.at(0.0, params)
    x_nominal = ref0.state13()
    u0 = initial_wrench(ref0)

    plant_rng = stream(seed, "plant.process")
    plant = plant_init(x_nominal, u0, config.plant, stream(seed, "plant.initial"))
    suite = make_sensor_suite(config.sensors, dt, seed, config.plant.fault_schedule())
    ekf = ekf_init(x_nominal, u0, config.estimator, 0.0)
    controller_config = config.controller
    gain = lqr_gain(controller_config.lqr)
    ctrl = controller_init(u0, controller_config.mode)
    schedule = sorted(mode_schedule)

    rec = {name: [] for name in ("x_true", "x_hat", "pdiag", "ref", "u_cmd", "u_act", "det", "dnorm",
                                 "ea", "sat", "nees")}
    stopped = ""
    for k in range(steps):
        t = k * dt
        while schedule and schedule[0][0] <= t + 1e-12:
            controller_config = dataclasses.replace(controller_config, mode=schedule.pop(0)[1])
        samples = sample_sensors(suite, k, plant.x, plant.u_act, params)
        ekf = ekf_fuse(ekf, samples, params, config.estimator, now=t)  # late (delayed) samples: stale
        ref = project_to_setpoint(reference.at(t, params), params)  # what the controller node sees
        u_cmd, ctrl, diag = controller_step(
            ctrl, ekf.x, twist_covariance(ekf), ref, controller_config, params, dt, gain
        )
        rec["x_true"].append(plant.x)
        rec["x_hat"].append(ekf.x.copy())
        rec["pdiag"].append(np.diag(ekf.covariance).copy())
        rec["ref"].append(ref.state12())
        rec["u_cmd"].append(u_cmd)
        rec["u_act"].append(plant.u_act)
        rec["det"].append(diag.det_correlation)
        rec["dnorm"].append(diag.awareness_norm)
        rec["ea"].append(diag.mode == "ea")
        rec["sat"].append(diag.saturated)
        rec["nees"].append(nees(ekf, plant.x) if compute_nees else np.nan)
        true_error = np.linalg.norm(plant.x[POS] - ref.position)
        perceived_error = np.linalg.norm(ekf.x[POS] - ref.position)
        if not (np.all(np.isfinite(plant.x)) and np.all(np.isfinite(ekf.x))):
            stopped = f"non-finite state at t = {t:.3f} s"
            break
        if max(true_error, perceived_error) > config.plant.divergence_bound_m:
            stopped = (f"diverged at t = {t:.3f} s: true position error {true_error:.2f} m, perceived "
                       f"{perceived_error:.2f} m (bound sim.divergence_bound_m = "
                       f"{config.plant.divergence_bound_m} m)")
            break
        plant = plant_step(plant, u_cmd, dt, params, config.plant, plant_rng)
        ekf = ekf_predict(ekf, u_cmd, dt, params, config.estimator)

    n = len(rec["x_true"])
    return FlightRecord(
        time=np.arange(n) * dt,
        x_true=np.array(rec["x_true"]).reshape(n, 13),
        x_hat=np.array(rec["x_hat"]).reshape(n, 13),
        covariance_diag=np.array(rec["pdiag"]).reshape(n, 12),
        reference12=np.array(rec["ref"]).reshape(n, 12),
        u_cmd=np.array(rec["u_cmd"]).reshape(n, 4),
        u_act=np.array(rec["u_act"]).reshape(n, 4),
        det_correlation=np.array(rec["det"], dtype=float),
        awareness_norm=np.array(rec["dnorm"], dtype=float),
        ea_active=np.array(rec["ea"], dtype=bool),
        saturated=np.array(rec["sat"], dtype=bool),
        nees=np.array(rec["nees"], dtype=float),
        stopped_reason=stopped,
        counters=getattr(ekf, "counters", {}),
    )


def summarize(record: FlightRecord, skip_s: float = 0.0) -> dict[str, float]:
    """The paper's four RMSE columns plus perceived tracking error (see ea_bringup.metrics)."""
    from ea_model.state import to_euler_state

    from ea_bringup.metrics import position_rmse, yaw_rmse_deg

    keep = record.time >= skip_s
    true12 = np.array([to_euler_state(x) for x in record.x_true[keep]])
    hat12 = np.array([to_euler_state(x) for x in record.x_hat[keep]])
    ref12 = record.reference12[keep]
    return {
        "duration_s": float(record.time[-1] + (record.time[1] - record.time[0])) if len(record.time) > 1 else 0.0,
        "samples": int(keep.sum()),
        "est_pos_rmse_m": position_rmse(true12[:, 0:3], hat12[:, 0:3]),
        "est_yaw_rmse_deg": yaw_rmse_deg(true12[:, 8], hat12[:, 8]),
        "trk_pos_rmse_m": position_rmse(true12[:, 0:3], ref12[:, 0:3]),
        "trk_yaw_rmse_deg": yaw_rmse_deg(true12[:, 8], ref12[:, 8]),
        "perceived_trk_pos_rmse_m": position_rmse(hat12[:, 0:3], ref12[:, 0:3]),
        "saturation_fraction": float(np.mean(record.saturated[keep])),
        "mean_nees": float(np.nanmean(record.nees[keep])) if np.any(np.isfinite(record.nees[keep])) else float("nan"),
    }


def estimation_error(record: FlightRecord) -> np.ndarray:
    """(N, 12) error x ⊖ x̂ in the EKF's coordinates."""
    return np.array([difference(x, xh) for x, xh in zip(record.x_true, record.x_hat, strict=True)])
