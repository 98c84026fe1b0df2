"""The ``paper_code_literal`` preset against the public code *as published*: the sharp, noise-free comparison.

The oracle is ``paper_code_port.py`` (this folder), an independent numpy port of the paper's public MATLAB code
(``ansfl/Estimation-Aware-Control``, ``code/*.m``) that matches the code as run in GNU Octave 7.3 (issue #24:
≤ 1e-9 mm RMS at T = 20 s, ≤ 2e-7 mm over five T = 10 s cycles). Here it runs with none of its comparison options:
its own ``f_Trajectory.m`` reference, first update at sample 1, unwrapped yaw residual (``PortSettings()``
defaults) and no noise (``zero_noise``: w = v = 0, the filter keeps W and V). Ours flies the preset as it is
(``reference.construction: paper_code``, ``estimator.first_update_step: 1``, ``estimator.attitude_residual:
paper_code_unwrapped_yaw``), noise-free the same way: ``sim.process_noise_std`` = 0 and a ``noise_scale`` fault
of 1e-300 over the whole flight, so the sensors add nothing but still report the code's V to the EKF.

Without noise the estimate equals the truth in both, so the baseline trajectories see no filter at all: they
agree to rounding (measured 4.7e-12 m RMS at T = 20 s and 1.7e-10 m over five T = 10 s cycles, the open-loop
lateral drift notwithstanding), which checks the reference construction, the initial state x_0 = x_ref(0), the
zero initial command, the order of operations of a step and the plant numerics: nothing else differs. Before
the three options (flatness reference, update at t = 0, wrap-free yaw residual) the same comparison gave
16.6 mm RMS (T = 20 s) and 1113 mm RMS (five T = 10 s cycles).

EA mode reads the covariance, which is the one remaining deviation: our filter is a quaternion error-state
EKF whose covariance lives on the body rotation vector, the code's a linear Euler-angle KF, and with the
code's P = F P Fᵀ + W (continuous Jacobian, no identity) their correlation matrices Σ̄ differ. Measured:
0.63 µm RMS (1.1 µm max) at T = 20 s; 1.70 mm RMS (3.56 mm max) over five T = 10 s cycles, the difference
growing smoothly from 0.049 mm at 1 s (0.11 mm at 5 s, 0.26 mm at 10 s, 0.77 mm at 20 s) to 3.56 mm at 50 s.
The EA effects on the true tracking RMSE: T = 20 s −0.19 % ours and port (Octave −0.19 %); T = 10 s, five
cycles −9.38 % ours, −9.34 % port (Octave −9.3 %).

The port needs ~0.8–2 ms of CPU per step (numpy on tiny arrays): ~40–100 s for the five T = 10 s cycles. Its
results depend only on its source and settings, so they are kept in pytest's cache directory (``.pytest_cache``,
keyed by a hash of ``paper_code_port.py`` and the settings) and recomputed whenever either changes; without the
cache plugin (``-p no:cacheprovider``) they are recomputed every time.

The graph test flies in ROS_DOMAIN_ID 26 with LOCALHOST discovery: the ids 260-264 this file was given are above
Fast DDS's limit of 232 (ea_bringup.graph.MAX_DOMAIN_ID).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import paper_code_port as pc  # the port beside this file (pytest puts the test directory on sys.path)
import pytest
from ea_analysis.recording import load_recording
from ea_bringup.closed_loop import run_closed_loop
from ea_bringup.flight import fly, with_duration
from ea_controller.config import Mode
from ea_flight.flight_config import flight_config
from ea_flight.record import FlightRecord
from ea_reference.reference import SetpointTable, make_reference
from scipy.spatial.transform import Rotation

PRESET = "paper_code_literal"
MODES = (Mode.BASELINE, Mode.EA)
CASES = {"one T = 20 s cycle": (20.0, 1.0), "five T = 10 s cycles": (10.0, 5.0)}
RMS_BOUND_M = {"one T = 20 s cycle": 1.0e-3, "five T = 10 s cycles": 1.0e-2}  # issue #24
BASELINE_RMS_BOUND_M = 1.0e-8  # measured 4.7e-12 / 1.7e-10 m; a lag factor 1 - e^-0.2 for 0.2 moves it 5e-5 m
TRACKING_RELATIVE_BOUND = 2.0e-3  # measured 0 (baseline), 2e-6 and 3.9e-4 (EA)
REFERENCE_BOUND = 1.0e-10  # measured 1.3e-15 (v^B), 8.9e-16 rad (Θ), 1.0e-11 rad/s (ω^B: differences of 1/dt)
GRAPH_DOMAIN_ID = 26  # the ids 260-264 given to this file are above Fast DDS's limit (graph.MAX_DOMAIN_ID)
GRAPH_DURATION_S = 0.3
GRAPH_ARRAYS = ("step", "x_true", "odometry", "setpoint", "u_cmd", "u_act", "diagnostics")


def noise_free(duration_s: float) -> dict[str, Any]:
    """Overrides that remove the plant and sensor noise but keep the EKF's W and V (the code's w = v = 0)."""
    return {"sim.process_noise_std": [0.0, 0.0, 0.0, 0.0], "sim.faults": f"noise_scale:0-{duration_s + 1.0:g}:1e-300"}


def code_positions(record: FlightRecord) -> np.ndarray:
    """(N, 3) true positions of our flight (ξ^I: the same coordinates in the code)."""
    return record.x_true[:, 0:3]


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


# ---------------------------------------------------------------------------------------------------------
# the port as published, cached by source and settings


def _port_key(settings: list[Any]) -> str:
    digest = hashlib.sha256(Path(pc.__file__).read_bytes())
    digest.update(repr(settings).encode())
    return digest.hexdigest()[:20]


def port_positions(request: pytest.FixtureRequest, period_s: float, cycles: float) -> np.ndarray:
    """(2, N, 3) true positions of the port as published, noise-free, baseline and EA (one batch)."""
    settings = [pc.PortSettings(period_s=period_s, cycles=cycles, ea=mode == Mode.EA) for mode in MODES]
    cache = getattr(request.config, "cache", None)
    case_name = f"T{period_s:g}x{cycles:g}"
    directory = None if cache is None else Path(cache.mkdir("paper_code_port"))
    path = None if directory is None else directory / f"{case_name}-{_port_key(settings)}.npy"
    if path is not None and path.is_file():
        return np.load(path)
    results = pc.run_port_batch(settings, [pc.zero_noise(settings[0])] * len(settings))
    assert all(r.first_nonfinite_step is None for r in results)
    positions = np.stack([r.x_true[:, 0:3] for r in results])
    if directory is not None and path is not None:
        for stale in directory.glob(f"{case_name}-*.npy"):  # an older port source or setting
            stale.unlink(missing_ok=True)
        partial = directory / f"{case_name}.{os.getpid()}.partial"
        with open(partial, "wb") as handle:
            np.save(handle, positions)
        os.replace(partial, path)
    return positions


@dataclass(frozen=True)
class Case:
    """One case flown by both, noise-free: per mode our record and the port's true positions."""

    name: str
    period_s: float
    cycles: float
    ours: dict[Mode, FlightRecord]
    port: dict[Mode, np.ndarray]  # (N, 3)
    reference: np.ndarray  # (N, 3): f_Trajectory.m's positions

    def difference(self, mode: Mode) -> np.ndarray:
        """(N,) |ξ_port − ξ_ours| per sample [m]."""
        return np.linalg.norm(self.port[mode] - code_positions(self.ours[mode]), axis=1)

    def tracking(self, mode: Mode) -> tuple[float, float]:
        """True position tracking RMSE [m] of (ours, port) over the flight."""
        ours = _rms(np.linalg.norm(code_positions(self.ours[mode]) - self.reference, axis=1))
        return ours, _rms(np.linalg.norm(self.port[mode] - self.reference, axis=1))


@pytest.fixture(scope="module", params=list(CASES))
def case(request: pytest.FixtureRequest) -> Case:
    """Both modes, noise-free, flown by the stack (literal preset) and by the port as published."""
    period_s, cycles = CASES[request.param]
    duration = period_s * cycles
    ours = {}
    for mode in MODES:
        config = flight_config(PRESET, {"reference.period_s": period_s, "controller.mode": str(mode),
                                        **noise_free(duration)})
        ours[mode] = run_closed_loop(config, duration + config.settings.dt)  # rows t_k = k dt, k = 0 … N − 1
        assert ours[mode].stopped_reason == ""
    positions = port_positions(request, period_s, cycles)
    reference = pc.reference_trajectory(pc.PortSettings(period_s=period_s, cycles=cycles))[:, 0:3]
    return Case(request.param, period_s, cycles, ours, dict(zip(MODES, positions, strict=True)), reference)


# ---------------------------------------------------------------------------------------------------------
# tests


@pytest.mark.parametrize("period_s", [20.0, 10.0])
def test_reference_is_f_trajectory(period_s: float) -> None:
    """Our paper_code setpoints are f_Trajectory.m's x_ref (the port's) on every sample but the last (its one-sided
    end difference drives no step), and the nominal start is x_ref(0) with u = 0."""
    config = flight_config(PRESET, {"reference.period_s": period_s})
    settings = pc.PortSettings(period_s=period_s)
    expected = pc.reference_trajectory(settings)[:-1]
    table = SetpointTable(make_reference(config.reference, config.vehicle), config.settings.dt)
    setpoints = np.array([table.at(k) for k in range(len(expected))])
    rotation = Rotation.from_quat(setpoints[:, 3:7])
    euler = rotation.as_euler("ZYX")[:, ::-1]
    np.testing.assert_allclose(setpoints[:, 0:3], expected[:, 0:3], rtol=0.0, atol=REFERENCE_BOUND)
    np.testing.assert_allclose(rotation.inv().apply(setpoints[:, 7:10]), expected[:, 3:6], rtol=0.0,
                               atol=REFERENCE_BOUND)
    np.testing.assert_allclose(euler[:, 0:2], expected[:, 6:8], rtol=0.0, atol=REFERENCE_BOUND)
    yaw_error = np.arctan2(np.sin(euler[:, 2] - expected[:, 8]), np.cos(euler[:, 2] - expected[:, 8]))
    assert float(np.abs(yaw_error).max()) <= REFERENCE_BOUND
    np.testing.assert_allclose(setpoints[:, 10:13], expected[:, 9:12], rtol=0.0, atol=REFERENCE_BOUND)
    start = np.array(config.initial.state)  # (ξ, v^B, q (w, x, y, z), ω^B)
    np.testing.assert_allclose(start[0:6], expected[0, 0:6], rtol=0.0, atol=REFERENCE_BOUND)
    start_euler = Rotation.from_quat([*start[7:10], start[6]]).as_euler("ZYX")[::-1]
    np.testing.assert_allclose(start_euler, expected[0, 6:9], rtol=0.0, atol=REFERENCE_BOUND)
    np.testing.assert_allclose(start[10:13], expected[0, 9:12], rtol=0.0, atol=REFERENCE_BOUND)
    assert list(config.initial.command) == [0.0, 0.0, 0.0, 0.0]


def test_true_positions_agree_with_the_code(case: Case) -> None:
    """Noise-free, both modes: ≤ 1 mm RMS over one T = 20 s cycle, ≤ 10 mm over five T = 10 s cycles (the
    baseline to rounding: ≤ 1e-8 m)."""
    for mode in MODES:
        distance = case.difference(mode)
        rms, largest = _rms(distance), float(distance.max())
        growth = ", ".join(f"{t:g} s {1e3 * distance[min(round(t / 1e-3), len(distance) - 1)]:.3g}"
                           for t in (1.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0) if t <= case.period_s * case.cycles)
        print(f"\n{case.name}, {mode}: true-position difference ours vs port as published over {len(distance)} "
              f"samples: RMS {1e3 * rms:.3g} mm, max {1e3 * largest:.3g} mm; at {growth} mm")
        assert math.isfinite(rms) and len(distance) == round(case.period_s * case.cycles / 1e-3) + 1
        assert rms <= RMS_BOUND_M[case.name]
        if mode == Mode.BASELINE:
            assert rms <= BASELINE_RMS_BOUND_M


def test_tracking_and_ea_effect_agree_with_the_code(case: Case) -> None:
    """The true tracking RMSE of each mode within 0.2 % of the port's, so the EA effect matches the code's."""
    (ours_base, port_base), (ours_ea, port_ea) = case.tracking(Mode.BASELINE), case.tracking(Mode.EA)
    effect_ours, effect_port = (ours_base - ours_ea) / ours_base, (port_base - port_ea) / port_base
    print(f"\n{case.name}: tracking RMSE baseline → EA ours {ours_base:.5f} → {ours_ea:.5f} m "
          f"(EA {100 * effect_ours:+.2f} %), port {port_base:.5f} → {port_ea:.5f} m (EA {100 * effect_port:+.2f} %)")
    assert ours_base > 0.2  # a real (open-loop lateral) tracking error, not a hover
    assert abs(ours_base / port_base - 1.0) <= TRACKING_RELATIVE_BOUND
    assert abs(ours_ea / port_ea - 1.0) <= TRACKING_RELATIVE_BOUND


def test_graph_equals_core_with_the_literal_options(tmp_path: Path) -> None:
    """The three options reach the reference and estimator nodes through the schema: the lockstep graph's
    recorded flight (noise on, EA) equals the ROS-free loop's exactly."""
    config = flight_config(PRESET, {"controller.mode": "ea", "seed": 3})
    result = fly(config, GRAPH_DURATION_S, "graph", tmp_path / "run", domain_id=GRAPH_DOMAIN_ID)
    assert result.recording is not None
    graph = load_recording(result.recording)
    core = run_closed_loop(with_duration(config, GRAPH_DURATION_S))
    assert len(core) == round(GRAPH_DURATION_S / config.settings.dt) and not core.stopped_reason
    for name in GRAPH_ARRAYS:
        np.testing.assert_array_equal(getattr(core, name), getattr(graph, name), err_msg=name)
    assert core.counters["attitude"]["accepted"] == len(core) - 1  # step 0 is not fused (first_update_step 1)

