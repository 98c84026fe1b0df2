"""Make a script self-sufficient: set up the project's venv on first use and re-run inside it.

Standard library only, since it runs under whatever python3 started the script. Also exports the
environment every process of this project needs (see scripts/env.sh): DDS on loopback only
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST), message definitions found through AMENT_PREFIX_PATH, bytecode
cached outside the source tree (PYTHONPYCACHEPREFIX).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VENV = ROOT / ".venv"


def _exit_quietly(signum: int, _frame: object) -> None:
    """Ctrl-C before a script has started anything: exit 130 without a traceback."""
    os._exit(128 + signum)


def warn_about_system_ros() -> None:
    """Say so (once, on stderr) when a system ROS 2 is sourced: this project replaces AMENT_PREFIX_PATH with its
    own environment for its processes, rather than mixing two ROS installations silently."""
    if os.environ.get("EA_SYSTEM_ROS_WARNED") == "1":
        return
    os.environ["EA_SYSTEM_ROS_WARNED"] = "1"
    foreign = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
               if p and Path(p).resolve() != VENV.resolve()]
    if foreign or os.environ.get("ROS_DISTRO"):
        sourced = ", ".join(foreign) or f"ROS_DISTRO={os.environ['ROS_DISTRO']}"
        print(f"{Path(sys.argv[0]).name}: note: a system ROS 2 is sourced ({sourced}); this project's processes use "
              f"their own ROS 2 from {VENV} instead (AMENT_PREFIX_PATH replaced). Your ROS tools can still join a "
              "run: same ROS_DOMAIN_ID (printed at start), ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, Fast DDS.",
              file=sys.stderr)


def ensure_environment() -> None:
    """Bootstrap (idempotent, fast when up to date), re-exec in the venv, export the ROS env.

    Until the script installs its own SIGINT handling (run_graph does while it runs), Ctrl-C ends it with
    130 and no traceback: nothing has been started yet that would need stopping (a bootstrap's pip, in
    the same process group, gets the same signal).
    """
    signal.signal(signal.SIGINT, _exit_quietly)
    warn_about_system_ros()
    if os.environ.get("EA_BOOTSTRAPPED") != "1":
        subprocess.run(["bash", str(ROOT / "scripts" / "bootstrap.sh")], check=True)
        os.environ["EA_BOOTSTRAPPED"] = "1"
    os.environ["VIRTUAL_ENV"] = str(VENV)
    os.environ["PATH"] = f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}"
    os.environ["AMENT_PREFIX_PATH"] = str(VENV)
    os.environ["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", "42")
    if not os.environ.get("PYTHONDONTWRITEBYTECODE") and not os.environ.get("PYTHONPYCACHEPREFIX"):
        # bytecode outside the source tree (as scripts/env.sh sets it), for this process too and its children
        os.environ["PYTHONPYCACHEPREFIX"] = str(VENV / "var" / "cache" / "pycache")
        sys.pycache_prefix = os.environ["PYTHONPYCACHEPREFIX"]
    if Path(sys.prefix).resolve() != VENV.resolve():
        python = str(VENV / "bin" / "python")
        os.execv(python, [python, *sys.argv])
