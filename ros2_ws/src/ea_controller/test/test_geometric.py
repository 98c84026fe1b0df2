"""The geometric SE(3) controller (Lee, Leok & McClamroch 2010; controller.law = geometric).

Checked against outside references only: RotorPy 3.0.0's SE3Control (run in its own interpreter, given by
EA_ROTORPY_PYTHON; skipped otherwise), Lee's closed forms for e_R and e_Ω (with finite differences), the
hover equilibrium, the paper's Δ(η) = (I - Σ̄) ẋ̂ computed here with numpy, the mixer's saturation and the
actuator lag's closed form, and a noise-free closed-loop flight of the ROS-free loop.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
from typing import Any

import numpy as np
import pytest
from ea_controller.config import Awareness, ControlLaw, ControllerConfig, ControllerModelConfig, GeometricConfig, Mode
from ea_controller.diagnostics import (
    D_DELTA_NORM,
    D_DET_CORRELATION,
    D_EA,
    D_EA_CHANGE,
    D_GAIN_SCALE,
    D_RHO_VV_MAX,
    D_RHO_VV_MEAN,
    D_RHO_VW_MAX,
    D_RHO_VW_MEAN,
    D_RHO_WW_MAX,
    D_RHO_WW_MEAN,
    D_SATURATED,
    D_THRUST_CAPPED,
)
from ea_controller.geometric import GeometricController, geometric_wrench
from ea_controller.geometric_kernels import attitude_error_into, rate_error_into
from ea_controller.laws import make_controller
from ea_model.dynamics import acceleration_rows
from ea_model.integrator import actuator_step
from ea_model.mixer import saturate_wrench
from ea_model.params import VehicleParams
from ea_model.reference_state import (
    SETPOINT_ACCELERATION,
    SETPOINT_BODY_ANGULAR_ACCELERATION,
    SETPOINT_BODY_RATES,
    SETPOINT_ORIENTATION_XYZW,
    SETPOINT_POSITION,
    SETPOINT_SIZE,
    SETPOINT_VELOCITY,
)
from ea_model.rotations import quat_from_euler_zyx, rotmat_from_euler_zyx, rotmat_to_quat, so3_exp
from ea_model.state import ODOM_SIZE, ODOM_TWIST_COVARIANCE, make_state, state_to_odometry_into

DT = 1e-3
ROTORPY_ENV = "EA_ROTORPY_PYTHON"

# RotorPy's SE3Control in its own interpreter: json {"quad_params", "cases": [{gains, state, flat}]} on stdin,
# [{"thrust", "moment", "q"}] on stdout. Its position gains are attributes, its attitude gains scalars.
ROTORPY_SCRIPT = """
import json, sys
import numpy as np
from rotorpy.controllers.quadrotor_control import SE3Control
job = json.load(sys.stdin)
params = dict(job["quad_params"])
params["rotor_pos"] = {k: np.array(v) for k, v in params["rotor_pos"].items()}
params["rotor_directions"] = np.array(params["rotor_directions"])
out = []
for case in job["cases"]:
    gains = case["gains"]
    control = SE3Control({**params, "kp_att": gains["kp_att"], "kd_att": gains["kd_att"]})
    control.kp_pos, control.kd_pos = np.array(gains["kp_pos"]), np.array(gains["kd_pos"])
    state = {k: np.array(v) for k, v in case["state"].items()}
    flat = {k: (np.array(v) if isinstance(v, list) else v) for k, v in case["flat"].items()}
    result = control.update(0.0, state, flat)
    out.append({"thrust": float(result["cmd_thrust"]), "moment": [float(m) for m in result["cmd_moment"]],
                "q": [float(v) for v in result["cmd_q"]]})
json.dump(out, sys.stdout)
"""


def rotorpy_quad_params(params: VehicleParams) -> dict[str, Any]:
    """RotorPy's quad_params for our vehicle: mass and inertia (what SE3Control's law uses); the rotor layout,
    coefficients and limits of our x-frame (rotor 1 front-right, 2 rear-right, 3 rear-left, 4 front-left,
    reaction torque (-1)^i k_M Ω²) only because its constructor builds an allocation from them."""
    arm = params.arm_length / math.sqrt(2.0)
    return {
        "mass": params.mass, "Ixx": params.inertia[0], "Iyy": params.inertia[1], "Izz": params.inertia[2],
        "Ixy": 0.0, "Ixz": 0.0, "Iyz": 0.0, "c_Dx": 0.0, "c_Dy": 0.0, "c_Dz": 0.0, "num_rotors": 4,
        "rotor_pos": {"r1": [arm, -arm, 0.0], "r2": [-arm, -arm, 0.0], "r3": [-arm, arm, 0.0],
                      "r4": [arm, arm, 0.0]},
        "rotor_directions": [-1, 1, -1, 1], "rotor_speed_min": 0.0, "rotor_speed_max": params.max_rotor_speed,
        "k_eta": params.thrust_constant, "k_m": params.torque_constant, "k_d": 0.0, "k_z": 0.0, "k_flap": 0.0,
        "tau_m": params.actuator_time_constant,
    }


def run_rotorpy(python: str, params: VehicleParams, cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    job = json.dumps({"quad_params": rotorpy_quad_params(params), "cases": cases})
    done = subprocess.run([python, "-c", ROTORPY_SCRIPT], input=job, capture_output=True, text=True, timeout=120,
                          check=False)
    assert done.returncode == 0, f"RotorPy ({python}) failed:\n{done.stderr}"
    result: list[dict[str, Any]] = json.loads(done.stdout)
    return result


def odometry_of(x: np.ndarray, covariance: np.ndarray | None = None) -> np.ndarray:
    odometry = np.zeros(ODOM_SIZE)
    state_to_odometry_into(x, odometry)
    odometry[ODOM_TWIST_COVARIANCE] = (np.eye(6) if covariance is None else covariance).reshape(36)
    return odometry


def setpoint_of(position: np.ndarray, rotation: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray,
                rates: np.ndarray | None = None, angular_acceleration: np.ndarray | None = None) -> np.ndarray:
    setpoint = np.zeros(SETPOINT_SIZE)
    setpoint[SETPOINT_POSITION] = position
    q = rotmat_to_quat(np.ascontiguousarray(rotation))
    setpoint[SETPOINT_ORIENTATION_XYZW] = (q[1], q[2], q[3], q[0])
    setpoint[SETPOINT_VELOCITY] = velocity
    setpoint[SETPOINT_ACCELERATION] = acceleration
    setpoint[SETPOINT_BODY_RATES] = np.zeros(3) if rates is None else rates
    setpoint[SETPOINT_BODY_ANGULAR_ACCELERATION] = np.zeros(3) if angular_acceleration is None else angular_acceleration
    return setpoint


def geometric_config(gains: GeometricConfig | None = None, **fields: Any) -> ControllerConfig:
    return dataclasses.replace(ControllerConfig(), law=ControlLaw.GEOMETRIC, geometric=gains or GeometricConfig(),
                               **fields)


def unsaturated_wrench(params: VehicleParams, config: ControllerConfig, x: np.ndarray, setpoint: np.ndarray,
                       covariance: np.ndarray | None = None, mode: Mode = Mode.BASELINE,
                       u_act0: np.ndarray | None = None) -> tuple[np.ndarray, GeometricController]:
    controller = GeometricController(DT, params, dataclasses.replace(config, mode=mode), u_act0=u_act0)
    controller.step(odometry_of(x, covariance), setpoint)
    return controller.unsaturated.copy(), controller


def rz(yaw: float) -> np.ndarray:
    return rotmat_from_euler_zyx(np.array([0.0, 0.0, yaw]))


def hat(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# ------------------------------------------------------------------------------------------ RotorPy oracle

ROTORPY_GAINS = ({"kp_pos": [6.5, 6.5, 15.0], "kd_pos": [4.0, 4.0, 9.0], "kp_att": 310.0, "kd_att": 57.0},
                 {"kp_pos": [3.0, 2.0, 4.0], "kd_pos": [3.5, 2.5, 5.0], "kp_att": 150.0, "kd_att": 20.0})
"""RotorPy's default gains, and a second set with unequal axes (scalar attitude gains: RotorPy's convention)."""


def config_of(gains: dict[str, Any]) -> ControllerConfig:
    return geometric_config(GeometricConfig(
        position_gain=tuple(gains["kp_pos"]), velocity_gain=tuple(gains["kd_pos"]),
        attitude_gain=(gains["kp_att"],) * 3, rate_gain=(gains["kd_att"],) * 3))


def random_case(rng: np.random.Generator, params: VehicleParams, gains: dict[str, Any], tilted_reference: bool
                ) -> dict[str, Any]:
    """A state and flat outputs whose thrust vector A stays well inside the cap and off the b_1d singularity."""
    limit = 0.8 * GeometricConfig().max_thrust_fraction * 4.0 * params.max_rotor_thrust
    while True:
        euler = np.array([rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7), rng.uniform(-math.pi, math.pi)])
        rotation = rotmat_from_euler_zyx(euler)
        position, velocity = rng.uniform(-2.0, 2.0, 3), rng.uniform(-2.0, 2.0, 3)
        reference_position = position - rng.uniform(-0.3, 0.3, 3)
        reference_velocity = velocity - rng.uniform(-0.5, 0.5, 3)
        acceleration = rng.uniform(-2.0, 2.0, 3)
        rates = rng.uniform(-1.5, 1.5, 3)
        yaw = rng.uniform(-math.pi, math.pi)
        reference_rotation = (rotmat_from_euler_zyx(np.array([*rng.uniform(-0.5, 0.5, 2), yaw]))
                              if tilted_reference else rz(yaw))
        thrust_vector = params.mass * (-np.array(gains["kp_pos"]) * (position - reference_position)
                                       - np.array(gains["kd_pos"]) * (velocity - reference_velocity)
                                       + acceleration + np.array([0.0, 0.0, params.gravity]))
        b3 = thrust_vector / np.linalg.norm(thrust_vector)
        if (np.linalg.norm(thrust_vector) < limit and b3[2] > 0.5
                and np.linalg.norm(np.cross(b3, reference_rotation[:, 0])) > 0.5):
            break
    return {"rotation": rotation, "position": position, "velocity": velocity, "rates": rates,
            "reference_position": reference_position, "reference_velocity": reference_velocity,
            "acceleration": acceleration, "reference_rotation": reference_rotation, "b3d": b3, "gains": gains,
            "yaw": yaw, "tilted": tilted_reference}


def effective_yaw(case: dict[str, Any]) -> float:
    """The yaw ψ' whose level heading c_1(ψ') RotorPy projects to our R_d: b_2d ∝ b_3d × b_1d is the normal of
    the plane {b_3d, b_1d}, whose horizontal line (∝ b_2d × e_3) gives c_1 (sign: along b_1d)."""
    b3, b1 = case["b3d"], case["reference_rotation"][:, 0]
    line = np.cross(np.cross(b3, b1), np.array([0.0, 0.0, 1.0]))
    if line @ b1 < 0.0:
        line = -line
    return math.atan2(line[1], line[0])


def rotorpy_case(case: dict[str, Any], yaw: float) -> dict[str, Any]:
    q = rotmat_to_quat(np.ascontiguousarray(case["rotation"]))
    return {"gains": case["gains"],
            "state": {"x": case["position"].tolist(), "v": case["velocity"].tolist(),
                      "q": [q[1], q[2], q[3], q[0]], "w": case["rates"].tolist()},
            "flat": {"x": case["reference_position"].tolist(), "x_dot": case["reference_velocity"].tolist(),
                     "x_ddot": case["acceleration"].tolist(), "x_dddot": [0.0] * 3, "x_ddddot": [0.0] * 3,
                     "yaw": yaw, "yaw_dot": 0.0}}


def ours(params: VehicleParams, case: dict[str, Any], rates_d: np.ndarray | None = None,
         angular_acceleration_d: np.ndarray | None = None) -> tuple[np.ndarray, GeometricController]:
    rotation = case["rotation"]
    x = make_state(case["position"], rotation.T @ case["velocity"], rotmat_to_quat(np.ascontiguousarray(rotation)),
                   case["rates"])
    setpoint = setpoint_of(case["reference_position"], case["reference_rotation"], case["reference_velocity"],
                           case["acceleration"], rates_d, angular_acceleration_d)
    wrench, controller = unsaturated_wrench(params, config_of(case["gains"]), x, setpoint)
    assert controller.diagnostics[D_THRUST_CAPPED] == 0.0
    return wrench, controller


def test_thrust_and_moments_equal_rotorpy_se3control(params: VehicleParams) -> None:
    """Where the laws coincide (Ω_d = Ω̇_d = 0) f and M equal RotorPy's, for level references (R_ref = Rz(ψ):
    our b_1d = RotorPy's c_1(ψ)) and tilted ones (RotorPy given the yaw ψ' of :func:`effective_yaw`). With
    reference rates the difference is exactly the terms RotorPy omits: its e_Ω = Ω - (0, 0, ψ̇) has no Rᵀ R_d
    and it has no -J(Ω^ Rᵀ R_d Ω_d - Rᵀ R_d Ω̇_d), so M_ours - M_RotorPy = J K_Ω C Ω_d - J(Ω × C Ω_d) + J C Ω̇_d,
    C = Rᵀ R_d (RotorPy's own R_d, from cmd_q)."""
    python = os.environ.get(ROTORPY_ENV)
    if not python:
        pytest.skip(f"{ROTORPY_ENV} is not set (an interpreter with rotorpy 3.0.0; rotorpy is no project dependency)")
    rng = np.random.default_rng(7)
    cases = [random_case(rng, params, gains, tilted) for gains in ROTORPY_GAINS for tilted in (False, True)
             for _ in range(12)]
    omitted = [random_case(rng, params, gains, False) for gains in ROTORPY_GAINS for _ in range(6)]
    jobs = [rotorpy_case(case, effective_yaw(case) if case["tilted"] else case["yaw"]) for case in cases]
    jobs += [rotorpy_case(case, case["yaw"]) for case in omitted]
    results = run_rotorpy(python, params, jobs)
    scale = np.array([params.hover_thrust, 0.01, 0.01, 0.01])  # 1 % of hover thrust, 0.01 N m
    largest = np.zeros(4)
    for case, result in zip(cases, results[:len(cases)], strict=True):
        wrench, controller = ours(params, case)
        theirs = np.array([result["thrust"], *result["moment"]])
        np.testing.assert_allclose(wrench, theirs, rtol=0.0, atol=1e-9 * scale.max())
        largest = np.maximum(largest, np.abs(wrench - theirs))
        q = result["q"]  # RotorPy's R_d
        np.testing.assert_allclose(controller.desired_attitude, rotmat_from_quat_xyzw(q), atol=1e-10)
    inertia = np.diag(params.inertia)
    biggest_omitted = 0.0
    for case, result in zip(omitted, results[len(cases):], strict=True):
        gains = case["gains"]
        rates_d, angular_acceleration_d = rng.uniform(-1.0, 1.0, 3), rng.uniform(-3.0, 3.0, 3)
        wrench, _ = ours(params, case, rates_d, angular_acceleration_d)
        relative = case["rotation"].T @ rotmat_from_quat_xyzw(result["q"])  # C = Rᵀ R_d
        omega_c = relative @ rates_d
        expected_gap = (gains["kd_att"] * inertia @ omega_c - inertia @ np.cross(case["rates"], omega_c)
                        + inertia @ relative @ angular_acceleration_d)
        assert np.linalg.norm(expected_gap) > 1e-3  # the case shows the omitted terms
        biggest_omitted = max(biggest_omitted, float(np.linalg.norm(expected_gap)))
        assert wrench[0] == pytest.approx(result["thrust"], abs=1e-9)
        np.testing.assert_allclose(wrench[1:] - np.array(result["moment"]), expected_gap, rtol=0.0, atol=1e-10)
    print(f"\nRotorPy SE3Control vs geometric ({len(cases)} cases): largest |Δf| = {largest[0]:.3g} N, "
          f"|ΔM| = {largest[1:].max():.3g} N m; omitted reference-rate terms up to {biggest_omitted:.3g} N m")


def rotmat_from_quat_xyzw(q: list[float]) -> np.ndarray:
    w, x, y, z = q[3], q[0], q[1], q[2]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


# ------------------------------------------------------------------------------------------ closed forms


@pytest.mark.parametrize("mass_scale", [1.0, 1.2])
def test_hover_is_an_exact_equilibrium(params: VehicleParams, mass_scale: float) -> None:
    """Zero error at rest: f = m g (the controller's model mass), M = 0, R_d = R_ref, e_R = e_Ω = 0."""
    yaw = 0.7
    position = np.array([1.0, -2.0, 3.0])
    x = make_state(position, np.zeros(3), quat_from_euler_zyx(np.array([0.0, 0.0, yaw])), np.zeros(3))
    config = geometric_config(model=ControllerModelConfig(mass_scale=mass_scale))
    wrench, controller = unsaturated_wrench(params, config, x, setpoint_of(position, rz(yaw), np.zeros(3),
                                                                            np.zeros(3)))
    np.testing.assert_allclose(wrench, [mass_scale * params.mass * params.gravity, 0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(controller.u_cmd, wrench, atol=1e-12)  # feasible: the saturation passes it
    np.testing.assert_allclose(controller.desired_attitude, rz(yaw), atol=1e-12)
    np.testing.assert_allclose(controller.attitude_error, 0.0, atol=1e-15)
    np.testing.assert_allclose(controller.rate_error, 0.0, atol=1e-15)
    assert controller.diagnostics[D_SATURATED] == 0.0 and controller.diagnostics[D_THRUST_CAPPED] == 0.0


def psi(rotation: np.ndarray, desired: np.ndarray) -> float:
    """Lee's attitude error function Ψ = ½ tr(I - R_dᵀ R)."""
    return 0.5 * float(np.trace(np.eye(3) - desired.T @ rotation))


def relative_attitude(rotation: np.ndarray, omega: np.ndarray, desired: np.ndarray, omega_d: np.ndarray,
                      t: float) -> np.ndarray:
    """R_d(t)ᵀ R(t) with R(t) = R Exp(tΩ), R_d(t) = R_d Exp(tΩ_d) (body rates held)."""
    return (desired @ so3_exp(t * omega_d)).T @ (rotation @ so3_exp(t * omega))


def test_attitude_and_rate_errors_match_lees_closed_forms() -> None:
    """e_R = sin φ m for R_dᵀ R = Exp(φ m); e_R is the gradient of Ψ = ½ tr(I - R_dᵀ R); and with R(t) =
    R Exp(tΩ), R_d(t) = R_d Exp(tΩ_d): d/dt (R_dᵀ R) = R_dᵀ R e_Ω^ (Lee's error kinematics), by central differences."""
    rng = np.random.default_rng(3)
    relative, error, rate = np.empty((3, 3)), np.empty(3), np.empty(3)
    for _ in range(20):
        desired = so3_exp(rng.normal(size=3))
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, 3.0)
        rotation = desired @ so3_exp(angle * axis)
        attitude_error_into(rotation, desired, relative, error)
        np.testing.assert_allclose(error, math.sin(angle) * axis, atol=1e-12)
        np.testing.assert_allclose(relative, rotation.T @ desired, atol=1e-15)

        h = 1e-6
        direction = rng.normal(size=3)
        gradient = (psi(rotation @ so3_exp(h * direction), desired)
                    - psi(rotation @ so3_exp(-h * direction), desired)) / (2 * h)
        assert gradient == pytest.approx(float(error @ direction), abs=1e-8)

        omega, omega_d = rng.normal(size=3), rng.normal(size=3)
        rate_error_into(relative, omega, omega_d, rate)
        np.testing.assert_allclose(rate, omega - rotation.T @ desired @ omega_d, atol=1e-14)

        derivative = (relative_attitude(rotation, omega, desired, omega_d, h)
                      - relative_attitude(rotation, omega, desired, omega_d, -h)) / (2 * h)
        np.testing.assert_allclose(derivative, desired.T @ rotation @ hat(rate), atol=1e-8)


def test_the_law_reads_the_setpoint_feed_forward(params: VehicleParams) -> None:
    """On the reference with R = R_ref (and A along R_ref e_3): f = m |a_d + g e_3|, R_d = R_ref, and
    M = J Ω̇_d + Ω_d × J Ω_d: Lee's feed-forward is the rigid body's inverse dynamics."""
    acceleration = np.array([1.5, -0.8, 0.6])
    thrust_vector = acceleration + np.array([0.0, 0.0, params.gravity])
    b3 = thrust_vector / np.linalg.norm(thrust_vector)
    yaw = 0.4
    y_c = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    b1 = np.cross(y_c, b3)
    b1 /= np.linalg.norm(b1)
    reference_rotation = np.column_stack([b1, np.cross(b3, b1), b3])  # the flatness construction (ZYX yaw)
    rates, angular_acceleration = np.array([0.3, -0.5, 0.8]), np.array([2.0, 1.0, -1.5])
    position, velocity = np.array([0.5, 1.0, 2.0]), np.array([2.0, -1.0, 0.5])
    x = make_state(position, reference_rotation.T @ velocity, rotmat_to_quat(reference_rotation), rates)
    setpoint = setpoint_of(position, reference_rotation, velocity, acceleration, rates, angular_acceleration)
    wrench, controller = unsaturated_wrench(params, geometric_config(), x, setpoint)
    inertia = np.diag(params.inertia)
    assert wrench[0] == pytest.approx(params.mass * np.linalg.norm(thrust_vector), rel=1e-13)
    np.testing.assert_allclose(controller.desired_attitude, reference_rotation, atol=1e-12)
    np.testing.assert_allclose(wrench[1:], inertia @ angular_acceleration + np.cross(rates, inertia @ rates),
                               atol=1e-12)
    direct, desired, capped = geometric_wrench(x, setpoint, params)  # the allocating API: the same law
    np.testing.assert_array_equal(direct, wrench)
    np.testing.assert_array_equal(desired, controller.desired_attitude)
    assert not capped


# ------------------------------------------------------------------------------------------ awareness


def correlation_numpy(covariance: np.ndarray) -> np.ndarray:
    std = np.sqrt(np.diag(covariance))
    return covariance / np.outer(std, std)


def block_covariance(rng: np.random.Generator, block: str) -> np.ndarray:
    """A valid Σ correlated only inside the vv (or ωω) block."""
    a = rng.normal(size=(3, 3))
    inner = a @ a.T + 0.2 * np.eye(3)
    covariance = np.diag(rng.uniform(0.5, 2.0, 6))
    rows = slice(0, 3) if block == "vv" else slice(3, 6)
    covariance[rows, rows] = inner
    return covariance


def moving_state(rng: np.random.Generator) -> np.ndarray:
    return make_state(rng.normal(size=3), rng.normal(size=3), quat_from_euler_zyx(rng.uniform(-0.4, 0.4, 3)),
                      rng.normal(size=3) * 0.5)


def test_additive_awareness_is_the_paper_delta_in_the_feed_forward(params: VehicleParams) -> None:
    """Δ = (I - Σ̄) ẋ̂ with ẋ̂ = the model's (v̇^B, ω̇^B) at (x̂, u_{k-1}): an ωω-only correlation changes the
    command by exactly (0, J Δ_ω); a vv-only one as a feed-forward acceleration R̂ Δ_v would (a baseline step
    with a_d + R̂ Δ_v gives the same command), the thrust by m Δ_v,z. Diagnostics: det Σ̄, ‖Δ‖, ρ statistics."""
    rng = np.random.default_rng(11)
    config = geometric_config()
    inertia = np.diag(params.inertia)
    for block in ("ww", "vv"):
        x = moving_state(rng)
        u_act = np.array([params.hover_thrust * 1.1, 0.01, -0.02, 0.005])
        setpoint = setpoint_of(x[0:3] + rng.uniform(-0.2, 0.2, 3), rz(0.3), rng.normal(size=3), rng.normal(size=3))
        covariance = block_covariance(rng, block)
        baseline, _ = unsaturated_wrench(params, config, x, setpoint, covariance, Mode.BASELINE, u_act)
        aware, controller = unsaturated_wrench(params, config, x, setpoint, covariance, Mode.EA, u_act)
        correlation = correlation_numpy(covariance)
        delta = (np.eye(6) - correlation) @ acceleration_rows(x, u_act, params)  # eq:EA_act
        d = controller.diagnostics
        np.testing.assert_allclose(d[D_EA_CHANGE:D_EA_CHANGE + 4], aware - baseline, atol=1e-12)
        assert d[D_DELTA_NORM] == pytest.approx(np.linalg.norm(delta), rel=1e-12)
        assert d[D_DET_CORRELATION] == pytest.approx(np.linalg.det(correlation), rel=1e-10)
        assert d[D_EA] == 1.0 and d[D_GAIN_SCALE] == 1.0
        upper = np.abs(correlation[np.triu_indices(3, 1)])
        lower = np.abs(correlation[3:, 3:][np.triu_indices(3, 1)])
        cross = np.abs(correlation[0:3, 3:6])
        np.testing.assert_allclose([d[D_RHO_VV_MEAN], d[D_RHO_VV_MAX], d[D_RHO_VW_MEAN], d[D_RHO_VW_MAX],
                                    d[D_RHO_WW_MEAN], d[D_RHO_WW_MAX]],
                                   [upper.mean(), upper.max(), cross.mean(), cross.max(), lower.mean(), lower.max()],
                                   atol=1e-14)
        if block == "ww":
            assert np.allclose(delta[0:3], 0.0) and np.linalg.norm(delta[3:]) > 1e-3
            np.testing.assert_allclose(aware - baseline, [0.0, *(inertia @ delta[3:])], atol=1e-12)
        else:
            assert np.allclose(delta[3:], 0.0) and np.linalg.norm(delta[0:3]) > 1e-3
            rotation = controller._frames[0]
            shifted = setpoint.copy()
            shifted[SETPOINT_ACCELERATION] += rotation @ delta[0:3]
            equivalent, _ = unsaturated_wrench(params, config, x, shifted, covariance, Mode.BASELINE, u_act)
            np.testing.assert_allclose(aware, equivalent, atol=1e-12)
            assert aware[0] - baseline[0] == pytest.approx(params.mass * delta[2], abs=1e-12)


def test_ea_needs_a_valid_covariance_but_baseline_tolerates_a_bad_one(params: VehicleParams) -> None:
    x = moving_state(np.random.default_rng(2))
    setpoint = setpoint_of(x[0:3], rz(0.0), np.zeros(3), np.zeros(3))
    bad = np.eye(6)
    bad[4, 4] = 0.0
    controller = GeometricController(DT, params, geometric_config(mode=Mode.EA))
    before = controller.u_act.copy()
    with pytest.raises(ValueError, match=r"variance \[4, 4\] = 0\.0 \(omega_y\) must be positive"):
        controller.step(odometry_of(x, bad), setpoint)
    np.testing.assert_array_equal(controller.u_act, before)
    controller.mode = Mode.BASELINE
    controller.step(odometry_of(x, bad), setpoint)
    assert math.isnan(controller.diagnostics[D_DET_CORRELATION]) and controller.diagnostics[D_EA] == 0.0


def test_parametric_awareness_scales_the_translational_gains(params: VehicleParams) -> None:
    """EA parametric = the plain law with K_p, K_v scaled by s(η) = max(s_min, 1/(1 + η/η_ref)),
    η = sqrt(tr Σ_vv / 3) (closed form here), the attitude gains untouched and no Δ."""
    rng = np.random.default_rng(5)
    x = moving_state(rng)
    setpoint = setpoint_of(x[0:3] + rng.uniform(-0.5, 0.5, 3), rz(-0.4), rng.normal(size=3), rng.normal(size=3))
    covariance = np.diag([0.01, 0.02, 0.03, 1e-4, 1e-4, 1e-4])
    config = geometric_config(awareness=Awareness.PARAMETRIC)
    aware, controller = unsaturated_wrench(params, config, x, setpoint, covariance, Mode.EA)
    eta = math.sqrt((0.01 + 0.02 + 0.03) / 3.0)
    scale = max(config.parametric.minimum_scale, 1.0 / (1.0 + eta / config.parametric.reference_std))
    nominal = config.geometric
    scaled = dataclasses.replace(nominal, position_gain=tuple(scale * k for k in nominal.position_gain),
                                 velocity_gain=tuple(scale * k for k in nominal.velocity_gain))
    expected, _ = unsaturated_wrench(params, geometric_config(scaled), x, setpoint, covariance)
    np.testing.assert_allclose(aware, expected, atol=1e-12)
    baseline, _ = unsaturated_wrench(params, config, x, setpoint, covariance)
    assert np.linalg.norm(aware - baseline) > 1e-3
    d = controller.diagnostics
    assert d[D_GAIN_SCALE] == pytest.approx(scale, rel=1e-14) and d[D_EA] == 1.0 and d[D_DELTA_NORM] == 0.0


# ------------------------------------------------------------------------------------------ the contract


def test_saturation_and_actuator_model_are_the_indi_controllers(params: VehicleParams) -> None:
    """u_cmd = the mixer's saturation of Lee's wrench; u_act advances by the lag's closed form over the
    control period, u_act + (1 - e^(-N dt/τ)) (u_cmd - u_act); make_controller builds this law."""
    x = make_state(np.array([3.0, 0.0, 0.0]), np.zeros(3), quat_from_euler_zyx(np.array([0.6, -0.3, 0.2])),
                   np.array([2.0, -1.0, 0.5]))
    setpoint = setpoint_of(np.zeros(3), rz(1.0), np.zeros(3), np.zeros(3))
    u_act0 = np.array([params.hover_thrust, 0.0, 0.0, 0.0])
    config = geometric_config(period_steps=4)
    controller = make_controller(DT, params, config)
    assert isinstance(controller, GeometricController)
    controller = GeometricController(DT, params, config, u_act0=u_act0)
    u_cmd = controller.step(odometry_of(x), setpoint).copy()
    np.testing.assert_allclose(u_cmd, saturate_wrench(controller.unsaturated, params), atol=1e-12)
    assert controller.diagnostics[D_SATURATED] == 1.0 and not np.allclose(u_cmd, controller.unsaturated)
    alpha = 1.0 - math.exp(-4 * DT / params.actuator_time_constant)
    np.testing.assert_allclose(controller.u_act, u_act0 + alpha * (u_cmd - u_act0), atol=1e-12)
    np.testing.assert_allclose(controller.u_act, actuator_step(u_act0, u_cmd, 4 * DT, params), atol=1e-12)


def test_an_infeasible_demand_is_capped_altitude_first(params: VehicleParams) -> None:
    """|A| beyond max_thrust_fraction · 4 T_max: the vertical part is kept, the horizontal part shortened."""
    x = make_state(np.array([-6.0, 0.0, 0.0]), np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3))
    setpoint = setpoint_of(np.zeros(3), rz(0.0), np.zeros(3), np.zeros(3))
    wrench, controller = unsaturated_wrench(params, geometric_config(), x, setpoint)
    limit = GeometricConfig().max_thrust_fraction * 4.0 * params.max_rotor_thrust
    thrust_vector = controller._thrust_vector
    assert controller.diagnostics[D_THRUST_CAPPED] == 1.0
    assert np.linalg.norm(thrust_vector) == pytest.approx(limit, rel=1e-12)
    assert thrust_vector[2] == pytest.approx(params.mass * params.gravity, rel=1e-12)
    assert wrench[0] == pytest.approx(thrust_vector[2], rel=1e-12)  # level: f = A · e_3


# ------------------------------------------------------------------------------------------ closed loop


def test_recovers_from_a_tilt_and_an_offset_in_the_closed_loop() -> None:
    """ROS-free loop on the truth, no noise: from 30° pitch (thrust tilted away from the target), 10° roll and a
    1 m offset to a hover, the position error envelope (max per 0.5 s) decreases and is < 5 cm after 4 s;
    the attitude settles level."""
    from ea_bringup.closed_loop import run_closed_loop  # the whole loop: only for this test
    from ea_flight.flight_config import flight_config
    from ea_model.rotations import euler_zyx_from_quat_many

    q = quat_from_euler_zyx(np.array([math.radians(10.0), math.radians(30.0), 0.0]))
    config = flight_config("paper_text", {
        "controller.law": "geometric", "sim.duration_s": 5.0, "reference.kind": "hover",
        "reference.center": [0.0, 0.0, 2.0], "controller.state_source": "truth",
        "sim.process_noise_std": [0.0] * 4, "sim.initial_error_std": [0.0] * 4,
        "initial.state": [-1.0, 0.0, 2.0, 0.0, 0.0, 0.0, *q, 0.0, 0.0, 0.0]})
    record = run_closed_loop(config)
    assert record.stopped_reason == "" and len(record) == 5000
    error = np.linalg.norm(record.x_true[:, 0:3] - record.setpoint[:, 0:3], axis=1)
    windows = error.reshape(10, 500).max(axis=1)
    assert windows[0] < 1.1  # the tilt away from the target costs little before the attitude loop turns it
    assert np.all(np.diff(windows) < 0.0), f"error envelope per 0.5 s: {np.round(windows, 4)}"
    assert np.max(error[record.time >= 4.0]) < 0.05
    tilt = euler_zyx_from_quat_many(np.ascontiguousarray(record.x_true[-1:, 6:10]))[0]
    assert np.max(np.abs(tilt)) < math.radians(1.0)
