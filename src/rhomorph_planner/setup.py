"""Build script of rhomorph_planner (ament_python)."""
from setuptools import find_packages, setup

PACKAGE = "rhomorph_planner"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="RhoMorph developers",
    maintainer_email="dev@rhomorph.invalid",
    description="Reconfiguration planner for RhoMorph fleets: Algorithm 1 (morphpivoting) as an action server, and its client.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "planner = rhomorph_planner.planner_node:main",
            "reconfigure = rhomorph_planner.client:entry",
        ],
    },
)
