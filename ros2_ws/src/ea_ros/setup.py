"""ament_python package ea_ros (also installable with plain pip)."""

from setuptools import find_packages, setup

PACKAGE = "ea_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="EA control maintainers",
    maintainer_email="maintainers@ea-control.invalid",
    description="ROS side shared by the nodes: message <-> array conversion, message guards, QoS, parameters.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
