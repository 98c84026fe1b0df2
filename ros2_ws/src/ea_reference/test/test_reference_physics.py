"""Trajectories and flatness: derivatives vs finite differences, flatness identities, speeds, start modes.

Finite differences appear only here, to check the analytic derivatives of the implementation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ea_model.params import VehicleParams
from ea_model.rotations import euler_zyx_from_rotmat, wrap_angle
from ea_reference import (
    ReferenceConfig,
    lemniscate_arc_length,
    lemniscate_max_speed,
    lemniscate_mean_speed,
    lemniscate_period_for_speed,
    make_reference,
    reference_summary,
)
from ea_reference.reference import Reference
from ea_reference.smoothstep import smoothstep, smoothstep_derivatives, smoothstep_integral
from hypothesis import assume, given, settings
from hypothesis import strategies as st

TEXT_AMPLITUDE = (5.0, 2.5, 2.5)  # paper: 2R x R x R box, R = 5 m
CODE_AMPLITUDE = (5.0, 2.0, 0.75)  # public code's f_Trajectory.m
PARAMS = VehicleParams()
E_Z = np.array([0.0, 0.0, 1.0])


def reference(**kwargs: object) -> Reference:
    """make_reference of a ReferenceConfig with the given fields."""
    return make_reference(ReferenceConfig(**kwargs), PARAMS)  # type: ignore[arg-type]


def assert_close_scaled(approx: np.ndarray, exact: np.ndarray, tol: float, what: str) -> None:
    """max |approx - exact| <= tol * max |exact| (error relative to the signal's scale)."""
    approx, exact = np.asarray(approx), np.asarray(exact)
    scale = max(float(np.max(np.abs(exact))), 1e-12)
    err = float(np.max(np.abs(approx - exact)))
    assert err <= tol * scale, f"{what}: max error {err:.3e} > {tol:.0e} * scale {scale:.3e}"


def vee(m: np.ndarray) -> np.ndarray:
    """(N, 3, 3) skew-symmetric -> (N, 3)."""
    return np.stack([m[:, 2, 1], m[:, 0, 2], m[:, 1, 0]], axis=-1)


# Each case: reference, times to check, finite-difference step. Steps are chosen so that the
# truncation error (~h^2 f''' / 6) and the rounding error (~1e-16 |f| / h) are both << 1e-6.
CASES = {
    "lemniscate_T10_text": (
        dict(period_s=10.0, amplitude=TEXT_AMPLITUDE), np.linspace(-3.0, 23.0, 1501), 2e-4,
    ),
    "lemniscate_T20_code": (
        dict(period_s=20.0, amplitude=CODE_AMPLITUDE), np.linspace(0.0, 40.0, 1501), 2e-4,
    ),
    "lemniscate_T46_center": (
        dict(period_s=46.3, amplitude=TEXT_AMPLITUDE, center=(1.0, -2.0, 3.0)),
        np.linspace(0.0, 50.0, 801), 1e-3,
    ),
    "lemniscate_zero_yaw": (
        dict(period_s=15.0, amplitude=(4.0, 0.0, 1.0), yaw_mode="zero"), np.linspace(0.0, 30.0, 801), 1e-3,
    ),
    "from_hover_T10": (
        dict(period_s=10.0, amplitude=TEXT_AMPLITUDE, start="from_hover", ramp_duration_s=5.0),
        np.concatenate([np.linspace(-1.0, 16.0, 1701), [0.0, 5.0, 2.5]]), 2e-4,
    ),
    "from_hover_T15_short_ramp": (
        dict(period_s=15.0, amplitude=CODE_AMPLITUDE, start="from_hover", ramp_duration_s=1.5),
        np.linspace(-0.5, 20.0, 1501), 2e-4,
    ),
    "lateral_step_8": (
        dict(kind="lateral_step", step_velocity_mps=8.0, step_start_s=2.0, step_duration_s=2.0,
             step_rise_s=0.5),
        np.concatenate([np.linspace(0.0, 6.0, 3001), [1.75, 2.25, 3.75, 4.25]]), 3e-5,
    ),
    "lateral_step_negative": (
        dict(kind="lateral_step", step_velocity_mps=-2.0, step_start_s=1.0, step_duration_s=0.4,
             step_rise_s=0.4),
        np.linspace(0.0, 3.0, 3001), 5e-5,
    ),
    "hover": (dict(kind="hover", center=(1.0, 2.0, 3.0)), np.linspace(0.0, 5.0, 11), 1e-3),
}


@pytest.fixture(params=sorted(CASES), name="case")
def _case(request: pytest.FixtureRequest):
    kwargs, times, h = CASES[request.param]
    ref = reference(**kwargs)
    return ref, ref.sample(times), ref.sample(times + h), ref.sample(times - h), h


def test_each_derivative_is_the_finite_difference_of_the_one_below(case) -> None:
    _, s0, sp, sm, h = case
    chain = [
        ("position", "velocity"),
        ("velocity", "acceleration"),
        ("acceleration", "jerk"),
        ("jerk", "snap"),
        ("yaw", "yaw_rate"),
        ("yaw_rate", "yaw_acceleration"),
        ("body_rates", "body_angular_acceleration"),
    ]
    for low, high in chain:
        fd = (getattr(sp, low) - getattr(sm, low)) / (2.0 * h)
        assert_close_scaled(fd, getattr(s0, high), 1e-6, f"d/dt {low} vs {high}")


def test_body_rates_are_the_finite_difference_of_the_rotation(case) -> None:
    _, s0, sp, sm, h = case
    r_dot = (sp.rotation - sm.rotation) / (2.0 * h)
    omega_fd = vee(np.einsum("nji,njk->nik", s0.rotation, r_dot))  # vee(R^T Rdot)
    assert_close_scaled(omega_fd, s0.body_rates, 1e-6, "omega vs vee(R^T Rdot)")
    if np.max(np.abs(s0.body_rates)) == 0.0:
        assert np.max(np.abs(omega_fd)) < 1e-12


def test_flatness_identities_on_the_grid(case) -> None:
    ref, s0, _, _, _ = case
    m, g_world = PARAMS.mass, PARAMS.gravity_world
    rotation = s0.rotation
    # R e_z T / m + g^I = xi'' (translational dynamics without drag).
    specific = rotation[:, :, 2] * (s0.thrust / m)[:, None] + g_world
    np.testing.assert_allclose(specific, s0.acceleration, rtol=0.0, atol=1e-9)
    # R in SO(3).
    eye = np.broadcast_to(np.eye(3), rotation.shape)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", rotation, rotation), eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-12)
    # ZYX yaw of R is psi (mod 2 pi); the Euler angles are those of R.
    for i in range(0, len(s0), max(1, len(s0) // 50)):
        euler = euler_zyx_from_rotmat(rotation[i])
        assert abs(wrap_angle(euler[2] - s0.yaw[i])) < 1e-12
        np.testing.assert_allclose(s0.euler[i], euler, atol=1e-12)
    # v^B = R^T xi'.
    np.testing.assert_allclose(np.einsum("nji,nj->ni", rotation, s0.velocity), s0.body_velocity, atol=1e-12)
    # Thrust = m |a + g e_z|.
    np.testing.assert_allclose(
        s0.thrust, m * np.linalg.norm(s0.acceleration + PARAMS.gravity * E_Z, axis=1), rtol=1e-12
    )
    del ref


def test_at_matches_sample(case) -> None:
    ref, s0, _, _, _ = case
    for i in range(0, len(s0), max(1, len(s0) // 20)):
        state = ref.at(float(s0.time[i]))
        batch = s0.state(i)
        for name in ("position", "velocity", "acceleration", "jerk", "snap", "rotation", "euler",
                     "body_velocity", "body_rates", "body_angular_acceleration"):
            np.testing.assert_allclose(getattr(state, name), getattr(batch, name), rtol=1e-12, atol=1e-12)
        for name in ("yaw", "yaw_rate", "yaw_acceleration", "thrust"):
            assert getattr(state, name) == pytest.approx(getattr(batch, name), rel=1e-12, abs=1e-12)


# --- random instants and shapes ----------------------------------------------------------------------

lemniscate_configs = st.builds(
    lambda period, ax, ay, az, start, ramp: ReferenceConfig(
        period_s=period, amplitude=(ax, ay, az), start=start, ramp_duration_s=ramp
    ),
    period=st.floats(8.0, 60.0),
    ax=st.floats(0.5, 6.0),
    ay=st.floats(0.5, 3.0),
    az=st.floats(0.0, 3.0),
    start=st.sampled_from(["on_reference", "from_hover"]),
    ramp=st.floats(0.5, 8.0),
)


@settings(max_examples=150, deadline=None)
@given(config=lemniscate_configs, t=st.floats(-5.0, 200.0))
def test_flatness_identities_at_random_instants(config: ReferenceConfig, t: float) -> None:
    state = make_reference(config, PARAMS).at(t)
    rotation = state.rotation
    np.testing.assert_allclose(
        rotation @ E_Z * state.thrust / PARAMS.mass + PARAMS.gravity_world, state.acceleration, atol=1e-9
    )
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    assert abs(wrap_angle(euler_zyx_from_rotmat(rotation)[2] - state.yaw)) < 1e-12
    np.testing.assert_allclose(rotation.T @ state.velocity, state.body_velocity, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(config=lemniscate_configs, t=st.floats(0.0, 100.0))
def test_derivatives_at_random_instants(config: ReferenceConfig, t: float) -> None:
    ref = make_reference(config, PARAMS)
    # Fourth-order central difference (error ~ h^4 f^(5) / 30): robust to the sharp heading turns of
    # narrow figure eights, where the 3-point stencil would need a much smaller step.
    h = 1e-4 * min(config.period_s / 8.0, config.ramp_duration_s)
    # The ramp joins the hold and the curve with a jump in the 6th derivative; a 5-point stencil
    # straddling a join loses its order there (the 3-point grid test covers the joins).
    if config.start == "from_hover":
        assume(min(abs(t), abs(t - config.ramp_duration_s)) > 3.0 * h)
    s = ref.sample(t + h * np.array([-2.0, -1.0, 0.0, 1.0, 2.0]))
    grid = ref.sample(np.linspace(0.0, config.period_s + config.ramp_duration_s, 2001))
    for low, high in [("position", "velocity"), ("velocity", "acceleration"), ("acceleration", "jerk"),
                      ("jerk", "snap"), ("yaw", "yaw_rate"), ("yaw_rate", "yaw_acceleration"),
                      ("body_rates", "body_angular_acceleration")]:
        f = getattr(s, low)
        fd = (f[0] - 8.0 * f[1] + 8.0 * f[3] - f[4]) / (12.0 * h)
        exact = getattr(s, high)[2]
        scale = float(np.max(np.abs(getattr(grid, high)))) + 1e-9
        assert np.max(np.abs(fd - exact)) <= 1e-6 * scale, (low, high, fd, exact)


# --- lemniscate geometry, speeds and yaw ---------------------------------------------------------------


@pytest.mark.parametrize("amplitude", [TEXT_AMPLITUDE, CODE_AMPLITUDE, (3.0, 0.0, 0.0), (0.0, 2.0, 0.0)])
def test_arc_length_known_cases(amplitude: tuple[float, float, float]) -> None:
    ax, ay, _ = amplitude
    length = lemniscate_arc_length(amplitude)
    if ay == 0.0:
        assert length == pytest.approx(4.0 * ax, rel=1e-12)  # a segment swept back and forth
    elif ax == 0.0:
        assert length == pytest.approx(8.0 * ay, rel=1e-12)  # y = ay sin 2wt: two full swings per cycle
    else:
        # Against an independent trapezoid quadrature of the implementation's own velocity.
        t = np.linspace(0.0, 20.0, 400_001)
        speed = np.linalg.norm(reference(period_s=20.0, amplitude=amplitude).sample(t).velocity, axis=1)
        assert length == pytest.approx(np.trapezoid(speed, t), rel=1e-9)


@pytest.mark.parametrize("amplitude", [TEXT_AMPLITUDE, CODE_AMPLITUDE])
@pytest.mark.parametrize("period", [46.3, 30.0, 20.0, 15.0, 10.0])
def test_mean_and_max_speed(period: float, amplitude: tuple[float, float, float]) -> None:
    t = np.linspace(0.0, period, 200_001)
    speed = np.linalg.norm(reference(period_s=period, amplitude=amplitude).sample(t).velocity, axis=1)
    mean = np.trapezoid(speed, t) / period
    assert lemniscate_mean_speed(period, amplitude) == pytest.approx(mean, rel=1e-9)
    assert lemniscate_max_speed(period, amplitude) == pytest.approx(speed.max(), rel=1e-9)
    assert speed.max() <= lemniscate_max_speed(period, amplitude) * (1.0 + 1e-12)


@settings(max_examples=50, deadline=None)
@given(speed=st.floats(0.1, 20.0), ax=st.floats(0.1, 8.0), ay=st.floats(0.0, 4.0), az=st.floats(0.0, 4.0))
def test_mean_speed_period_round_trip(speed: float, ax: float, ay: float, az: float) -> None:
    amplitude = (ax, ay, az)
    period = lemniscate_period_for_speed(speed, amplitude)
    assert lemniscate_mean_speed(period, amplitude) == pytest.approx(speed, rel=1e-12)
    assert lemniscate_period_for_speed(lemniscate_mean_speed(period, amplitude), amplitude) == pytest.approx(
        period, rel=1e-12
    )


def test_mean_speed_overrides_period() -> None:
    config = ReferenceConfig(period_s=20.0, mean_speed_mps=3.0, amplitude=CODE_AMPLITUDE)
    ref = make_reference(config)
    assert ref.period_s == pytest.approx(lemniscate_arc_length(CODE_AMPLITUDE) / 3.0, rel=1e-12)
    summary = reference_summary(config)
    assert summary["mean_speed_mps"] == pytest.approx(3.0, rel=1e-12)
    assert summary["period_s"] == pytest.approx(ref.period_s, rel=1e-15)
    # The curve really is periodic with that period.
    np.testing.assert_allclose(ref.at(1.0).position, ref.at(1.0 + ref.period_s).position, atol=1e-9)


def test_summary_of_other_kinds() -> None:
    assert reference_summary(ReferenceConfig(kind="hover"))["max_speed_mps"] == 0.0
    step = reference_summary(ReferenceConfig(kind="lateral_step", step_velocity_mps=-8.0))
    assert step["max_speed_mps"] == 8.0 and step["period_s"] is None


def test_lemniscate_shape() -> None:
    center = np.array([1.0, 2.0, 3.0])
    ref = reference(period_s=20.0, amplitude=TEXT_AMPLITUDE, center=tuple(center))
    p = ref.sample(np.linspace(0.0, 20.0, 20_001)).position - center
    np.testing.assert_allclose(p.max(axis=0), TEXT_AMPLITUDE, rtol=1e-6)  # the 2R x R x R box
    np.testing.assert_allclose(p.min(axis=0), -np.array(TEXT_AMPLITUDE), rtol=1e-6)
    np.testing.assert_allclose(p[:, 2], p[:, 0] * TEXT_AMPLITUDE[2] / TEXT_AMPLITUDE[0], atol=1e-12)  # tilt
    np.testing.assert_allclose(ref.at(0.0).position, center, atol=1e-15)


@pytest.mark.parametrize("amplitude", [TEXT_AMPLITUDE, CODE_AMPLITUDE, (1.0, 4.0, 0.0)])
def test_tangent_yaw_is_continuous_periodic_and_tangent(amplitude: tuple[float, float, float]) -> None:
    period = 12.0
    ref = reference(period_s=period, amplitude=amplitude)
    t = np.linspace(-period, 3.0 * period, 400_001)
    s = ref.sample(t)
    # Tangent to the horizontal velocity (mod 2 pi).
    np.testing.assert_allclose(wrap_angle(s.yaw - np.arctan2(s.velocity[:, 1], s.velocity[:, 0])), 0.0,
                               atol=1e-12)
    # Continuous: steps bounded by the yaw rate times the grid step.
    dt = t[1] - t[0]
    assert np.max(np.abs(np.diff(s.yaw))) <= 1.01 * np.max(np.abs(s.yaw_rate)) * dt
    # Periodic (winding number 0 of a figure eight).
    np.testing.assert_allclose(ref.sample(t + period).yaw, s.yaw, atol=1e-9)


# --- from_hover ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("ramp", [0.5, 5.0, 12.0])
def test_from_hover_starts_at_rest(ramp: float) -> None:
    ref = reference(period_s=10.0, amplitude=TEXT_AMPLITUDE, start="from_hover", ramp_duration_s=ramp)
    for t in (-1.0, 0.0):
        state = ref.at(t)
        for name in ("velocity", "acceleration", "jerk", "snap", "body_velocity", "body_rates",
                     "body_angular_acceleration"):
            np.testing.assert_allclose(getattr(state, name), 0.0, atol=1e-12, err_msg=name)
        assert state.yaw_rate == 0.0 and state.yaw_acceleration == 0.0
        np.testing.assert_allclose(state.position, (0.0, 0.0, 0.0), atol=1e-15)
        assert state.thrust == pytest.approx(PARAMS.hover_thrust, rel=1e-12)
        np.testing.assert_allclose(state.euler[:2], 0.0, atol=1e-12)  # level
    # Just after the start it is still nearly at rest: C^4 means |v| = O(t^5).
    assert np.linalg.norm(ref.at(1e-3 * ramp).velocity) < 1e-12
    # Speed builds up monotonically-ish: faster at the end of the ramp than early in it.
    assert np.linalg.norm(ref.at(ramp).velocity) > np.linalg.norm(ref.at(0.2 * ramp).velocity)


@pytest.mark.parametrize("ramp", [0.5, 5.0, 12.0])
def test_from_hover_matches_the_time_shifted_lemniscate_after_the_ramp(ramp: float) -> None:
    kwargs = dict(period_s=10.0, amplitude=CODE_AMPLITUDE, center=(0.5, -1.0, 2.0))
    ramped = reference(start="from_hover", ramp_duration_s=ramp, **kwargs)
    plain = reference(start="on_reference", **kwargs)
    t = np.linspace(ramp, ramp + 25.0, 501)
    a, b = ramped.sample(t), plain.sample(t - 0.5 * ramp)
    for name in ("position", "velocity", "acceleration", "jerk", "snap", "yaw", "yaw_rate",
                 "yaw_acceleration", "rotation", "body_rates", "body_angular_acceleration", "thrust"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)


def test_from_hover_ramp_is_c4_at_its_ends() -> None:
    ramp = 4.0
    ref = reference(period_s=10.0, amplitude=TEXT_AMPLITUDE, start="from_hover", ramp_duration_s=ramp)
    eps = 1e-7
    for edge in (0.0, ramp):
        before, after = ref.at(edge - eps), ref.at(edge + eps)
        for name in ("position", "velocity", "acceleration", "jerk", "snap", "body_angular_acceleration"):
            np.testing.assert_allclose(getattr(before, name), getattr(after, name), atol=1e-5, err_msg=name)


# --- hover and the lateral step ---------------------------------------------------------------------------


def test_hover() -> None:
    state = reference(kind="hover", center=(1.0, 2.0, 3.0)).at(7.0)
    np.testing.assert_allclose(state.position, (1.0, 2.0, 3.0))
    np.testing.assert_allclose(state.rotation, np.eye(3), atol=1e-15)
    assert state.thrust == pytest.approx(PARAMS.hover_thrust, rel=1e-15)
    assert state.yaw == 0.0


@pytest.mark.parametrize("velocity", [2.0, 5.0, 8.0, -3.0])
def test_lateral_step_velocity_profile(velocity: float) -> None:
    start, duration, rise = 2.0, 2.0, 0.5
    ref = reference(kind="lateral_step", step_velocity_mps=velocity, step_start_s=start,
                    step_duration_s=duration, step_rise_s=rise, center=(1.0, -1.0, 2.0))
    hover_before = np.linspace(0.0, start - rise / 2, 50)
    full_speed = np.linspace(start + rise / 2, start + duration - rise / 2, 50)
    hover_after = np.linspace(start + duration + rise / 2, 10.0, 50)
    for t in hover_before:
        s = ref.at(t)
        np.testing.assert_allclose(s.velocity, 0.0, atol=1e-15)
        np.testing.assert_allclose(s.position, (1.0, -1.0, 2.0), atol=1e-15)
    for t in full_speed:
        s = ref.at(t)
        np.testing.assert_allclose(s.velocity, (0.0, velocity, 0.0), atol=1e-12)
        np.testing.assert_allclose(s.acceleration, 0.0, atol=1e-9)
        np.testing.assert_allclose(s.rotation, np.eye(3), atol=1e-9)  # unaccelerated: level
        assert s.position[1] == pytest.approx(-1.0 + velocity * (t - start), abs=1e-12)
    for t in hover_after:
        s = ref.at(t)
        np.testing.assert_allclose(s.velocity, 0.0, atol=1e-12)
        np.testing.assert_allclose(s.position, (1.0, -1.0 + velocity * duration, 2.0), atol=1e-12)
    mid_rise = ref.at(start)
    assert mid_rise.velocity[1] == pytest.approx(velocity / 2.0, rel=1e-12)
    # Accelerating towards +y needs the thrust tilted to +y: negative roll in ZYX/ENU.
    assert np.sign(mid_rise.acceleration[1]) == np.sign(velocity)
    assert np.sign(mid_rise.euler[0]) == -np.sign(velocity)
    assert mid_rise.yaw == 0.0 and abs(mid_rise.euler[2]) < 1e-15


def test_lateral_step_edges_are_c4() -> None:
    ref = reference(kind="lateral_step", step_velocity_mps=8.0, step_rise_s=0.5)
    eps = 1e-8
    for edge in (1.75, 2.25, 3.75, 4.25):
        before, after = ref.at(edge - eps), ref.at(edge + eps)
        for name in ("velocity", "acceleration", "jerk", "snap", "body_rates", "body_angular_acceleration"):
            np.testing.assert_allclose(getattr(before, name), getattr(after, name), atol=1e-4, err_msg=name)


def test_smoothstep_polynomial() -> None:
    assert smoothstep(0.0) == 0.0 and smoothstep(1.0) == pytest.approx(1.0, abs=1e-13)
    assert smoothstep_integral(1.0) == pytest.approx(0.5, abs=1e-13)
    assert smoothstep(0.5) == pytest.approx(0.5, abs=1e-13)
    for end in (0.0, 1.0):
        assert smoothstep_derivatives(end) == (0.0, 0.0, 0.0)
    # 4th derivative also vanishes at the ends (C^4): sigma''' = O((u(1-u))^2).
    h = 1e-6
    assert abs(smoothstep_derivatives(h)[2] / h) < 1e-2
    assert abs(smoothstep_derivatives(1.0 - h)[2] / h) < 1e-2


def test_free_fall_is_reported() -> None:
    # Vertical oscillation with a peak downward acceleration above g: thrust vanishes somewhere.
    period, az = 2.0, 5.0
    omega = 2.0 * math.pi / period
    ref = reference(period_s=period, amplitude=(0.0, 0.0, az), yaw_mode="zero")
    t_free_fall = math.asin(PARAMS.gravity / (az * omega**2)) / omega
    with pytest.raises(ValueError, match="free fall"):
        ref.at(t_free_fall)


def test_params_override_per_call() -> None:
    ref = reference(kind="hover")
    heavy = VehicleParams(mass=2.0)
    assert ref.at(0.0, heavy).thrust == pytest.approx(2.0 * heavy.gravity)
    assert ref.at(0.0).thrust == pytest.approx(PARAMS.hover_thrust)
