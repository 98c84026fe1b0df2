"""The functional core stays ROS-free: importing it loads neither rclpy nor any message package.

Each core package (everything but its ``*_node.py``), the graph protocol's plain-data modules of
ea_ros and ea_bringup's flight machinery (configuration, loop, record, supervisor) must be usable and
testable without ROS; this is checked in a fresh interpreter, since this test process may already
have loaded rclpy.
"""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from importlib import import_module

CORE_PACKAGES = ("ea_model", "ea_sim", "ea_estimator", "ea_reference", "ea_controller", "ea_bag", "ea_analysis")
# the ROS-free modules of ea_ros (node_support is the rclpy side) and of ea_bringup (the rest record,
# replay or bridge the graph)
CORE_MODULES = ("ea_ros.topics", "ea_ros.protocol", "ea_ros.validation", "ea_ros.lockstep",
                "ea_flight.flight_config", "ea_bringup.closed_loop", "ea_flight.record", "ea_bringup.flight",
                "ea_bringup.graph", "ea_bringup.warmup")


def core_modules() -> list[str]:
    """Every module that must import without ROS: the core packages' modules (but ``*_node``) and CORE_MODULES."""
    names = list(CORE_MODULES)
    for package in CORE_PACKAGES:
        module = import_module(package)
        names.append(package)
        names += [f"{package}.{info.name}" for info in pkgutil.iter_modules(module.__path__)
                  if not info.name.endswith("_node")]
    return names


def ros_modules_loaded_by(modules: list[str]) -> list[str]:
    """The ROS modules (rclpy, rcl_interfaces, builtin_interfaces, *_msgs) a fresh interpreter holds after
    importing ``modules``."""
    probe = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "ros = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rcl_interfaces', 'builtin_interfaces')"
        " or m.split('.')[0].endswith('_msgs'))\n"
        "print(','.join(ros))\n"
    )
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return [m for m in result.stdout.strip().split(",") if m]


def test_core_modules_import_without_ros() -> None:
    modules = core_modules()
    assert {"ea_model.dynamics", "ea_estimator.ekf", "ea_bag.codec", "ea_analysis.recording"} <= set(modules)
    loaded = ros_modules_loaded_by(modules)
    assert not loaded, f"ROS modules loaded by the core: {loaded}"


def test_the_probe_sees_ros() -> None:
    """The check itself works: the rclpy side of ea_ros does load rclpy and message packages."""
    loaded = ros_modules_loaded_by(["ea_ros.node_support"])
    assert "rclpy" in loaded and any(m.startswith("rcl_interfaces") for m in loaded)
