"""The functional core stays ROS-free: importing it loads neither rclpy nor any message package.

Each package's maths (everything but ``*_node.py``) must be usable and testable without ROS; this is
checked in a fresh interpreter, since this test process may already have loaded rclpy.
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from importlib import import_module

CORE_PACKAGES = ("ea_model", "ea_sim", "ea_estimator", "ea_reference", "ea_controller")
# ea_bringup's ROS-free modules (the rest record, replay or launch the graph)
CORE_MODULES = ("ea_bringup.closed_loop", "ea_bringup.loop_config", "ea_bringup.metrics", "ea_bringup.statistics",
                "ea_bringup.consistency", "ea_bringup.frequency")


def core_modules() -> list[str]:
    names = list(CORE_MODULES)
    for package in CORE_PACKAGES:
        module = import_module(package)
        names.append(package)
        names += [f"{package}.{info.name}" for info in pkgutil.iter_modules(module.__path__)
                  if not info.name.endswith("_node")]
    return names


def test_core_modules_import_without_ros() -> None:
    modules = core_modules()
    assert "ea_model.dynamics" in modules and "ea_estimator.ekf" in modules
    probe = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "ros = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces', 'builtin_interfaces')"
        " or m.split('.')[0].endswith('_msgs'))\n"
        "print(','.join(ros))\n"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    loaded = [m for m in result.stdout.strip().split(",") if m]
    assert not loaded, f"ROS modules loaded by the core: {loaded}"
