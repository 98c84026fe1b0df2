"""ament_python package ea_experiments (also installable with plain pip)."""

from setuptools import find_packages, setup

PACKAGE = "ea_experiments"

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
    description="Experiments that fly.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
