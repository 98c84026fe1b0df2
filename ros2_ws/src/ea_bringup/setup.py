"""ament_python package ea_bringup (also installable with plain pip)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ea_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="EA control maintainers",
    maintainer_email="maintainers@ea-control.invalid",
    description="Closed-loop composition, bag recording, scoring and replay for the estimation-aware stack.",
    license="Apache-2.0",
    entry_points={"console_scripts": ['recorder = ea_bringup.recorder_node:main',]},
)
