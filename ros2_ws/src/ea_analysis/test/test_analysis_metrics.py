"""RMSE columns on tracks with known errors, yaw wrapping, the horizontal/vertical split, the load factor; the numpy
forms of the rotation and load-factor kernels against the kernels, the light vector layouts against the kernels'."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_analysis.metrics import (
    RMSE_KEYS,
    RmseScores,
    euler_state12,
    flight_duration,
    flight_errors,
    horizontal_rmse,
    load_factors,
    max_load_factor,
    nees_band,
    position_rmse,
    quat_to_rotmat_rows,
    rms,
    rmse_scores,
    setpoint_state12,
    vertical_rmse,
    wrap_angle,
    yaw_rmse_deg,
)
from ea_controller.diagnostics import D_SATURATED
from ea_flight.flight_config import flight_config
from ea_flight.record import FlightRecord
from ea_model import reference_state, rotations, state
from ea_model.dynamics import load_factor
from ea_model.params import DampingLaw, VehicleParams
from ea_model.rotations import quat_from_euler_zyx
from ea_model.state import state_from_odometry_into, state_to_odometry_into, to_euler_state


def synthetic_record(true_positions: np.ndarray, hat_positions: np.ndarray, ref_positions: np.ndarray,
                     true_yaw: np.ndarray, hat_yaw: np.ndarray, ref_yaw: np.ndarray, dt: float = 0.01
                     ) -> FlightRecord:
    """A FlightRecord at rest with the given positions and headings (level attitude, no motion)."""
    n = len(true_positions)
    record = FlightRecord.allocate(n, dt)
    record.step[:] = np.arange(n)
    record.diagnostics[:] = 0.0
    for i in range(n):
        x_true = np.zeros(13)
        x_true[0:3] = true_positions[i]
        x_true[6:10] = quat_from_euler_zyx(np.array([0.0, 0.0, true_yaw[i]]))
        record.x_true[i] = x_true
        x_hat = np.zeros(13)
        x_hat[0:3] = hat_positions[i]
        x_hat[6:10] = quat_from_euler_zyx(np.array([0.0, 0.0, hat_yaw[i]]))
        state_to_odometry_into(x_hat, record.odometry[i])
        q = quat_from_euler_zyx(np.array([0.0, 0.0, ref_yaw[i]]))
        record.setpoint[i] = [*ref_positions[i], q[1], q[2], q[3], q[0], *np.zeros(12)]
    return record


def test_rmse_of_a_known_constant_offset() -> None:
    n = 50
    true = np.tile([1.0, -2.0, 3.0], (n, 1))
    hat = true + np.array([0.3, 0.4, 0.0])  # 0.5 m away, all in the ground plane
    ref = true + np.array([0.0, 0.0, 0.2])  # 0.2 m below the reference
    zeros = np.zeros(n)
    scores = rmse_scores(flight_errors(synthetic_record(true, hat, ref, zeros, zeros, zeros)))
    assert scores["est_pos_rmse_m"] == pytest.approx(0.5, abs=1e-12)
    assert scores["trk_pos_rmse_m"] == pytest.approx(0.2, abs=1e-12)
    assert scores["trk_horizontal_rmse_m"] == pytest.approx(0.0, abs=1e-12)
    assert scores["trk_vertical_rmse_m"] == pytest.approx(0.2, abs=1e-12)
    assert scores["perceived_trk_pos_rmse_m"] == pytest.approx(math.sqrt(0.3**2 + 0.4**2 + 0.2**2), abs=1e-12)
    assert scores["perceived_trk_horizontal_rmse_m"] == pytest.approx(0.5, abs=1e-12)
    assert scores["perceived_trk_vertical_rmse_m"] == pytest.approx(0.2, abs=1e-12)
    assert scores["est_yaw_rmse_deg"] == pytest.approx(0.0, abs=1e-9)
    assert scores["saturation_fraction"] == 0.0


def test_yaw_error_wraps_across_pi() -> None:
    n = 10
    positions = np.zeros((n, 3))
    true_yaw = np.full(n, math.radians(179.0))
    ref_yaw = np.full(n, math.radians(-179.0))  # 2 degrees away across ±180°, not 358
    hat_yaw = np.full(n, math.radians(178.0))
    scores = rmse_scores(flight_errors(synthetic_record(positions, positions, positions, true_yaw, hat_yaw, ref_yaw)))
    assert scores["trk_yaw_rmse_deg"] == pytest.approx(2.0, abs=1e-9)
    assert scores["est_yaw_rmse_deg"] == pytest.approx(1.0, abs=1e-9)
    assert yaw_rmse_deg(np.array([math.pi - 0.01]), np.array([-math.pi + 0.01])) == pytest.approx(
        math.degrees(0.02), abs=1e-9)


def test_rms_of_alternating_errors_and_empty_tracks() -> None:
    assert rms(np.array([3.0, -3.0, 3.0, -3.0])) == pytest.approx(3.0)
    assert math.isnan(rms(np.array([])))
    assert math.isnan(position_rmse(np.empty((0, 3)), np.empty((0, 3))))


def test_horizontal_and_vertical_squares_add_up_to_the_total() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(0.0, 1.0, (1000, 3))
    b = a + rng.normal(0.0, [0.3, 0.1, 0.7], (1000, 3))
    total, horizontal, vertical = position_rmse(a, b), horizontal_rmse(a, b), vertical_rmse(a, b)
    assert horizontal**2 + vertical**2 == pytest.approx(total**2, rel=1e-12)
    assert vertical == pytest.approx(0.7, rel=0.1) and horizontal == pytest.approx(math.hypot(0.3, 0.1), rel=0.1)


def test_rmse_split_on_a_flight_record_and_subsets() -> None:
    rng = np.random.default_rng(4)
    n = 400
    true = rng.normal(0.0, 1.0, (n, 3))
    ref = true + rng.normal(0.0, 0.2, (n, 3))
    zeros = np.zeros(n)
    record = synthetic_record(true, true, ref, zeros, zeros, zeros)
    record.diagnostics[::4, D_SATURATED] = 1.0
    errors = flight_errors(record)
    rows = errors.time >= 1.0
    scores = rmse_scores(errors, rows)
    assert scores["trk_horizontal_rmse_m"] ** 2 + scores["trk_vertical_rmse_m"] ** 2 == pytest.approx(
        scores["trk_pos_rmse_m"] ** 2, rel=1e-12)
    direct = math.sqrt(np.mean(np.sum((true[rows] - ref[rows]) ** 2, axis=1)))
    assert scores["trk_pos_rmse_m"] == pytest.approx(direct, rel=1e-12)
    assert rmse_scores(errors)["saturation_fraction"] == pytest.approx(0.25)
    assert math.isnan(rmse_scores(errors, np.zeros(n, dtype=bool))["trk_pos_rmse_m"])
    assert flight_duration(record) == pytest.approx(n * 0.01)


def test_load_factor_is_one_g_at_hover_and_unknown_without_u_act() -> None:
    n = 5
    zeros = np.zeros(n)
    record = synthetic_record(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), zeros, zeros, zeros)
    vehicle = flight_config("paper_text").vehicle
    assert max_load_factor(record, vehicle) is None  # u_act NaN: no delivered wrench recorded
    record.u_act[:] = [vehicle.mass * vehicle.gravity, 0.0, 0.0, 0.0]
    assert max_load_factor(record, vehicle) == pytest.approx(1.0, abs=1e-3)  # hover thrust at rest: 1 g
    record.u_act[2] = [1.5 * vehicle.mass * vehicle.gravity, 0.0, 0.0, 0.0]  # below the 4 k_T Ω_max² cap
    assert max_load_factor(record, vehicle) == pytest.approx(1.5, abs=2e-3)
    assert max_load_factor(record, vehicle, skip_s=0.03) == pytest.approx(1.0, abs=1e-3)  # the 1.5 g row skipped


def test_nees_band_of_the_mean_matches_chi_square_quantiles() -> None:
    low, high = nees_band(6, 1)
    assert round(low, 3) == 1.237 and round(high, 2) == 14.45
    low, high = nees_band(6, 50)  # the mean of 50 runs concentrates around 6
    assert 4.5 < low < 6.0 < high < 7.6


# --- the numpy forms against the compiled kernels ------------------------------------------------------------------


def random_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 13) states: positions, velocities up to ~10 m/s, rates, unit quaternions of either sign."""
    x = rng.normal(0.0, 3.0, (n, 13))
    q = rng.normal(size=(n, 4))
    x[:, 6:10] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return x


def test_rotations_and_euler_states_equal_the_kernels_bit_for_bit() -> None:
    rng = np.random.default_rng(21)
    x = random_states(5000, rng)
    x[:3, 6:10] = [[0.5, 0.5, 0.5, 0.5], [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0], [1.0, 0.0, 0.0, 0.0]]  # θ = ±90°
    q = np.ascontiguousarray(x[:, 6:10])
    assert np.array_equal(quat_to_rotmat_rows(q), rotations.quat_to_rotmat_many(q))
    assert np.array_equal(euler_state12(x), to_euler_state(x))
    setpoints = rng.normal(0.0, 2.0, (5000, reference_state.SETPOINT_SIZE))
    setpoints[:, 3:7] = q[:, [1, 2, 3, 0]]
    assert np.array_equal(setpoint_state12(setpoints), reference_state.setpoint_state12(setpoints))
    angles = rng.uniform(-20.0, 20.0, 1000)
    assert np.array_equal(wrap_angle(angles), rotations.wrap_angle(angles))


@pytest.mark.parametrize(("induced_drag", "damping"), [(0.0, DampingLaw.LINEAR), (2e-4, DampingLaw.LINEAR),
                                                       (5e-4, DampingLaw.SPEED_SCALED)])
def test_load_factors_equal_the_kernel_row_by_row(induced_drag: float, damping: DampingLaw) -> None:
    vehicle = VehicleParams(induced_drag_coefficient=induced_drag, rotational_damping_law=damping,
                            drag_area_xy=0.03, drag_area_z=0.07)  # drag well above rounding
    rng = np.random.default_rng(22)
    x = random_states(2000, rng)
    u = np.column_stack([rng.uniform(0.0, vehicle.max_collective_thrust, 2000),
                         rng.normal(0.0, 0.3, (2000, 3))])
    u[:5, 0] = 0.0  # no thrust: the rotor speeds floor at 1e-12 N
    expected = np.array([load_factor(x[i], u[i], vehicle) for i in range(len(x))])
    np.testing.assert_allclose(load_factors(x, u, vehicle), expected, rtol=1e-12, atol=1e-15)


def test_states_from_odometry_is_the_kernel() -> None:
    rng = np.random.default_rng(23)
    odometry = rng.normal(size=(10, state.ODOM_SIZE))
    kernel = np.empty((10, state.STATE_DIM))
    for i in range(10):
        state_from_odometry_into(odometry[i], kernel[i])
    assert np.array_equal(state.states_from_odometry(odometry), kernel)


def test_rmse_keys_are_the_typed_columns() -> None:
    n = 4
    zeros = np.zeros(n)
    record = synthetic_record(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), zeros, zeros, zeros)
    scores: RmseScores = rmse_scores(flight_errors(record))
    assert tuple(scores) == RMSE_KEYS == tuple(RmseScores.__annotations__)
