"""ament_python package ea_bringup (also installable with plain pip); its nodes are console scripts in
lib/ea_bringup (``ros2 run ea_bringup recorder_node``) and the presets (``config/*.yaml`` beside this file, the
one copy; the repository's top-level ``config`` links here) install to ``share/ea_bringup/config``, where
``ea_flight.flight_config.preset_directories`` finds them through the ament index.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ea_bringup"

#: The presets, relative to this file's directory (setuptools runs setup.py from there: colcon and pip alike).
PRESETS = sorted(glob("config/*.yaml"))
if not PRESETS:
    raise SystemExit(f"{PACKAGE}/setup.py: no presets in config/*.yaml beside this file (the package ships them)")

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", PRESETS),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="EA control maintainers",
    maintainer_email="maintainers@ea-control.invalid",
    description="Closed-loop composition, bag recording, scoring and replay for the estimation-aware stack.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder_node = ea_bringup.recorder_node:main",
            "replay_node = ea_bringup.replay_node:main",
            "foxglove_node = ea_bringup.foxglove_node:main",
        ],
    },
)
