"""Fly your own vehicle: the second airframe preset (AscTec Hummingbird, RotorPy 3.0.0's published parameters)
is validated by the schema, equals its source after the documented unit mapping, and flies the lemniscate with a
feasible reference and a consistent filter; and the scripts say so when a system ROS 2 is sourced."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from ea_analysis.scoring import score_record
from ea_bringup.closed_loop import run_closed_loop
from ea_flight.flight_config import flight_config

ROOT = Path(__file__).resolve().parents[4]
AIR_DENSITY = 1.225
#: rotorpy/vehicles/hummingbird_params.py (RotorPy 3.0.0), the values the preset cites.
HUMMINGBIRD = {"mass": 0.500, "Ixx": 3.65e-3, "Iyy": 3.68e-3, "Izz": 7.03e-3, "arm": 0.17, "k_eta": 5.57e-06,
               "k_m": 1.36e-07, "rotor_speed_max": 1500.0, "tau_m": 0.005, "c_Dx": 0.5e-2, "c_Dz": 1e-2}


def _published() -> dict[str, float]:
    """RotorPy's own dictionary when an interpreter with rotorpy is given (EA_ROTORPY_PYTHON), else the values above."""
    python = os.environ.get("EA_ROTORPY_PYTHON")
    if not python:
        return HUMMINGBIRD
    code = ("import json, numpy as np\nfrom rotorpy.vehicles.hummingbird_params import quad_params as q\n"
            "print(json.dumps({'mass': q['mass'], 'Ixx': q['Ixx'], 'Iyy': q['Iyy'], 'Izz': q['Izz'], "
            "'arm': float(np.linalg.norm(q['rotor_pos']['r1'])), 'k_eta': q['k_eta'], 'k_m': q['k_m'], "
            "'rotor_speed_max': q['rotor_speed_max'], 'tau_m': q['tau_m'], 'c_Dx': q['c_Dx'], 'c_Dz': q['c_Dz']}))")
    return json.loads(subprocess.run([python, "-c", code], capture_output=True, text=True, check=True).stdout)


def test_hummingbird_preset_is_rotorpys_hummingbird() -> None:
    q = _published()
    vehicle = flight_config("hummingbird").vehicle
    assert vehicle.mass == q["mass"] and vehicle.inertia == (q["Ixx"], q["Iyy"], q["Izz"])
    assert vehicle.arm_length == pytest.approx(q["arm"], rel=1e-9)  # RotorPy writes 1/√2 to 11 digits
    assert vehicle.thrust_constant == q["k_eta"] and vehicle.torque_constant == q["k_m"]
    assert vehicle.max_rotor_speed == pytest.approx(q["rotor_speed_max"], rel=1e-12)
    assert vehicle.actuator_time_constant == q["tau_m"]
    # RotorPy's parasitic drag c_D [N/(m/s)^2] is our 0.5 rho A (eq:aero_thrust: z uses 1.5 A_z)
    drag = vehicle.translational_drag
    assert drag[0] == pytest.approx(q["c_Dx"], rel=1e-12) and drag[2] == pytest.approx(q["c_Dz"], rel=1e-12)
    assert vehicle.air_density == AIR_DENSITY


def test_hummingbird_flies_the_lemniscate_consistently() -> None:
    config = flight_config("hummingbird", {"controller.mode": "ea"})
    record = run_closed_loop(config)
    score = score_record(record)
    assert not score["stopped"] and score["saturation_fraction"] == 0.0  # the reference is feasible for it
    assert score["trk_pos_rmse_m"] is not None and score["trk_pos_rmse_m"] < 0.5
    band = score["nees_twist_in_band"]
    assert band is not None and band > 0.95  # per-step twist NEES inside its 95 % chi-square band
    assert math.isfinite(score["nees_twist_nees_mean"] or math.nan)


def test_scripts_say_when_a_system_ros_is_sourced() -> None:
    env = {k: v for k, v in os.environ.items() if k != "EA_SYSTEM_ROS_WARNED"}
    env["AMENT_PREFIX_PATH"] = "/opt/ros/jazzy"
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "score.py"), "--help"], env=env,
                          capture_output=True, text=True, check=True)
    assert "a system ROS 2 is sourced (/opt/ros/jazzy)" in done.stderr and "usage" in done.stdout
    quiet = subprocess.run([sys.executable, str(ROOT / "scripts" / "score.py"), "--help"],
                           env={**env, "AMENT_PREFIX_PATH": str(ROOT / ".venv")}, capture_output=True, text=True,
                           check=True)
    assert "system ROS" not in quiet.stderr
    sourced = subprocess.run(["bash", "-c", f"export ROS_DISTRO=jazzy AMENT_PREFIX_PATH=/opt/ros/jazzy; source "
                              f"{ROOT / 'scripts' / 'env.sh'}; echo \"$AMENT_PREFIX_PATH|${{ROS_DISTRO:-}}\""],
                             capture_output=True, text=True, check=True)
    assert sourced.stdout.strip() == f"{ROOT / '.venv'}|" and "env.sh: note: a system ROS 2 is sourced" in \
        sourced.stderr
