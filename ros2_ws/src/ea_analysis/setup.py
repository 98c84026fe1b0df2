"""ament_python package ea_analysis (also installable with plain pip)."""

from setuptools import find_packages, setup

PACKAGE = "ea_analysis"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    package_data={PACKAGE: ["py.typed"]},
    zip_safe=True,
    maintainer="EA control maintainers",
    maintainer_email="maintainers@ea-control.invalid",
    description="Scores, statistics, consistency, frequency study, figures and every generated page (ROS-free).",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
