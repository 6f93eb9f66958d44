"""Build script of rhomorph_bringup (ament_python)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "rhomorph_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", sorted(glob("config/*.yaml"))),
        ("share/" + PACKAGE + "/launch", sorted(glob("launch/*.launch.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="RhoMorph developers",
    maintainer_email="dev@rhomorph.invalid",
    description="Bringup of a RhoMorph fleet: configuration files, launch files, the process-based bringup, recording and analysis tools.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "bringup = rhomorph_bringup.supervisor:main",
            "plan = rhomorph_bringup.plan_cli:entry",
        ],
    },
)
