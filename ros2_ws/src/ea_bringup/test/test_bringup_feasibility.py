"""The feasibility check before a flight (ea_bringup.feasibility, scripts/run.py): limits of the plant's own
saturation, computed here by hand from the presets' numbers; the warn-but-fly band; what is refused.

Every limit is derived in this file from the raw params file (yaml, not the schema) and the x-frame
allocation of the appendix: rotor i at (±l/√2, ±l/√2), thrust T_i in [0, k_T Ω_max²], yaw torque
(k_M/k_T)(-T1 + T2 - T3 + T4); ``wrench_box``: each component clipped to its own range (u_sat.m).
The run.py calls use the core backend with short flights and ``--no-score`` (no ROS processes, no
ROS_DOMAIN_ID), so they cost a few seconds each.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from ea_bringup.feasibility import angular_acceleration_limits, reference_demands
from ea_experiments.sweep import plan
from ea_experiments.sweep_report import SweepOptions
from ea_flight.flight_config import flight_config, known_presets

ROOT = Path(__file__).resolve().parents[4]
CONFIG_DIR = ROOT / "config"
RPM = 2.0 * math.pi / 60.0
WARNING = re.compile(r"warning: the reference asks more than the vehicle can give: (?P<quantity>.+?) "
                     r"(?P<demand>\S+) (?P<unit>\S+) at t = (?P<at>\S+) s exceeds the limit (?P<limit>\S+) \S+ "
                     r"\((?P<ratio>\S+)x\)")


def raw_vehicle(preset: str) -> dict[str, Any]:
    """The ``vehicle:`` map of a preset file as written (no schema, no defaults filled in)."""
    return yaml.safe_load((CONFIG_DIR / f"{preset}.yaml").read_text())["/**"]["ros__parameters"]["vehicle"]


def hand_angular_acceleration_limits(vehicle: dict[str, Any]) -> np.ndarray:
    """|ω̇| authority per axis at hover thrust, by hand.

    rotor: collective m g fixed, the torque of one axis maximal: the two rotors that push it go up by
    δ and the other two down by δ, with each rotor inside [0, T_max]: δ = min(T_max - m g/4, m g/4).
    tau_x = tau_y = (l/√2) 4δ (four arms), tau_z = (k_M/k_T) 4δ; ω̇ = tau / J.
    wrench_box: the torque box itself, tau_max / J.
    """
    inertia = np.array(vehicle["inertia"], dtype=float)
    if vehicle.get("saturation", "rotor") == "wrench_box":
        return np.array(vehicle["box_torque_limit"], dtype=float) / inertia
    per_rotor = vehicle["thrust_constant"] * (vehicle["max_rotor_speed_rpm"] * RPM) ** 2
    quarter = vehicle["mass"] * vehicle["gravity"] / 4.0
    swing = 4.0 * min(per_rotor - quarter, quarter)
    arm = vehicle["arm_length"] / math.sqrt(2.0)
    torque = np.array([arm * swing, arm * swing, vehicle["torque_constant"] / vehicle["thrust_constant"] * swing])
    return torque / inertia


def run_py(*args: str, timeout: float = 180.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, EA_BOOTSTRAPPED="1", PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "run.py"), "--backend", "core", *args], env=env,
                          capture_output=True, text=True, timeout=timeout)


def warnings_of(stderr: str) -> list[re.Match[str]]:
    return [m for m in map(WARNING.search, stderr.splitlines()) if m]


@pytest.mark.parametrize("preset", known_presets())
def test_angular_acceleration_limits_are_the_saturation_of_the_preset(preset: str) -> None:
    """rotor presets: the rotor split at hover; paper_code_literal (wrench_box): its torque box over J.

    The literal preset's k_T puts Ω_max at exactly the hover thrust, so its *rotor* limits would be 0
    (the 'limit 0 rad/s^2 (inf x)' refusal of issue 18): the box, not the rotors, bounds its torque.
    """
    vehicle = raw_vehicle(preset)
    expected = hand_angular_acceleration_limits(vehicle)
    assert np.all(expected > 0.0)
    np.testing.assert_allclose(angular_acceleration_limits(flight_config(preset).vehicle), expected, rtol=1e-9)


def test_paper_code_literal_box_is_the_public_code_formula() -> None:
    """The preset's box is u_sat.m's: |tau_x|, |tau_y| <= (T_max - 0.5)(l/2) sin(pi/4), |tau_z| <= 0.15 of it."""
    vehicle = raw_vehicle("paper_code_literal")
    low, high = vehicle["box_thrust_range"]
    assert (low, high) == (0.5, pytest.approx(2.0 * vehicle["mass"] * vehicle["gravity"], rel=1e-6))
    roll = (high - 0.5) * (vehicle["arm_length"] / 2.0) * math.sin(math.pi / 4.0)
    np.testing.assert_allclose(vehicle["box_torque_limit"], [roll, roll, 0.15 * roll], rtol=1e-6)


def test_no_sweep_flight_is_refused() -> None:
    """Every preset x every period and awareness step of the sweep (over its whole planned flight) warns at
    most; the warnings are the ones the README names (T = 10 s yaw, the awareness steps)."""
    options = SweepOptions(out=Path("unused"), page=Path("unused"))
    jobs = plan(known_presets(), options.periods, ("baseline",), [0], options.cycles, options.awareness,
                options.awareness_duration_s)
    assert {job.reference for job in jobs} == {"lemniscate", "lateral_step"}
    warned = set()
    for job in jobs:
        demands = reference_demands(flight_config(job.preset, job.parameters()), job.duration_s)
        refused = [d.text() for d in demands if d.refused]
        assert not refused, (job.name, refused)
        if any(d.infeasible for d in demands):
            warned.add((job.preset, job.reference, job.value))
    lemniscates = {(p, v) for p, r, v in warned if r == "lemniscate"}
    assert lemniscates <= {(p, 10.0) for p in known_presets()}, lemniscates
    assert ("paper_text", 10.0) in lemniscates
    assert {("paper_text", "lateral_step", v) for v in (5.0, 8.0)} <= warned


def test_lemniscate_t10_yaw_warns_and_flies(tmp_path: Path) -> None:
    """paper_text, T = 10 s: the tangent yaw asks more than the rotors' yaw authority at hover but less than
    twice it: run.py warns (quantity, demand, limit) and flies (exit 0). Its first yaw peak is at 1.15 s."""
    limit = hand_angular_acceleration_limits(raw_vehicle("paper_text"))[2]
    assert limit == pytest.approx(2.78, abs=0.005)  # the README's "≈ 2.8 rad/s² at hover"
    result = run_py("--period", "10", "--duration", "1.2", "--no-score", "--quiet", "--out", str(tmp_path / "run"))
    assert result.returncode == 0, result.stderr
    assert "refused" not in result.stderr
    found = warnings_of(result.stderr)
    assert [m["quantity"] for m in found] == ["yaw angular acceleration"], result.stderr
    yaw = found[0]
    assert yaw["unit"] == "rad/s^2"
    assert float(yaw["limit"]) == pytest.approx(limit, rel=5e-3)  # printed to 3 significant digits
    assert limit < float(yaw["demand"]) <= 2.0 * limit
    assert float(yaw["demand"]) == pytest.approx(3.2, abs=0.05)  # the README's "3.2 rad/s²"
    assert (tmp_path / "run" / "bag" / "metadata.yaml").is_file()


def test_speed_100_is_refused_naming_quantity_demand_and_limit(tmp_path: Path) -> None:
    """100 m/s mean speed: the vertical thrust alone is beyond twice the four rotors at Ω_max; exit 2, nothing flown."""
    vehicle = raw_vehicle("paper_text")
    full_thrust = 4.0 * vehicle["thrust_constant"] * (vehicle["max_rotor_speed_rpm"] * RPM) ** 2
    result = run_py("--speed", "100", "--duration", "0.01", "--out", str(tmp_path / "run"), timeout=60)
    assert result.returncode == 2, result.stderr
    match = re.search(r"refused: (?P<quantity>vertical thrust) (?P<demand>\S+) N at t = \S+ s exceeds the limit "
                      r"(?P<limit>\S+) N \(\S+x\) — beyond twice what the vehicle can give; fly it anyway with "
                      r"--allow-infeasible", result.stderr)
    assert match, result.stderr
    assert float(match["limit"]) == pytest.approx(full_thrust, rel=5e-3)
    assert float(match["demand"]) > 2.0 * full_thrust
    assert not (tmp_path / "run").exists()


def test_allow_infeasible_flies_what_would_be_refused(tmp_path: Path) -> None:
    result = run_py("--speed", "100", "--duration", "0.01", "--allow-infeasible", "--no-score", "--quiet",
                    "--out", str(tmp_path / "run"), timeout=60)
    assert result.returncode == 0, result.stderr
    assert "refused" not in result.stderr
    assert "vertical thrust" in {m["quantity"] for m in warnings_of(result.stderr)}
    assert (tmp_path / "run" / "bag" / "metadata.yaml").is_file()


@pytest.mark.parametrize("period", ["20", "10"])
def test_paper_code_literal_flies_from_the_main_command(tmp_path: Path, period: str) -> None:
    """The issue's command (refused before: 'limit 0 rad/s^2 (inf x)'), without --allow-infeasible."""
    result = run_py("--preset", "paper_code_literal", "--period", period, "--duration", "0.05", "--no-score",
                    "--quiet", "--out", str(tmp_path / "run"), timeout=60)
    assert result.returncode == 0, result.stderr
    assert "refused" not in result.stderr and not warnings_of(result.stderr), result.stderr


def test_downward_acceleration_limit_is_the_thrust_floor() -> None:
    """z = a_z sin wt at T = 2 s with a_z w² = 9.47 m/s² downward at the peak: within free fall (g, the rotors'
    floor is 0 N), beyond g - 0.5 N / m (the wrench box's floor of 0.5 N)."""
    period, amplitude = 2.0, 0.96
    peak = amplitude * (2.0 * math.pi / period) ** 2
    overrides = {"reference.period_s": period, "reference.amplitude": [0.1, 0.05, amplitude],
                 "reference.yaw_mode": "zero"}
    rotor = raw_vehicle("paper_text")
    box = raw_vehicle("paper_code_literal")
    box_limit = box["gravity"] - box["box_thrust_range"][0] / box["mass"]
    assert box_limit < peak < rotor["gravity"]
    for preset, limit in (("paper_text", rotor["gravity"]), ("paper_code_literal", box_limit)):
        demands = reference_demands(flight_config(preset, overrides), period)
        descent = next(d for d in demands if d.quantity == "downward acceleration")
        assert descent.limit == pytest.approx(limit, rel=1e-12)
        assert descent.demand == pytest.approx(peak, rel=1e-6)
        assert descent.infeasible == (preset == "paper_code_literal")
