"""Make a script self-sufficient: set up the project's venv on first use and re-run inside it.

Standard library only, since it runs under whatever python3 started the script. Also exports the
environment every process of this project needs (see scripts/env.sh): DDS on loopback only
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), message definitions found through AMENT_PREFIX_PATH.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv"


def ensure_environment() -> None:
    """Bootstrap (idempotent, fast when up to date), re-exec in the venv, export the ROS env."""
    if os.environ.get("EA_BOOTSTRAPPED") != "1":
        subprocess.run(["bash", str(ROOT / "scripts" / "bootstrap.sh")], check=True)
        os.environ["EA_BOOTSTRAPPED"] = "1"
    os.environ["VIRTUAL_ENV"] = str(VENV)
    os.environ["PATH"] = f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}"
    os.environ["AMENT_PREFIX_PATH"] = str(VENV)
    os.environ["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", "42")
    if Path(sys.prefix).resolve() != VENV.resolve():
        python = str(VENV / "bin" / "python")
        os.execv(python, [python, *sys.argv])
