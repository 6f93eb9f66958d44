"""Build script of rhomorph_kinematics (ament_python)."""
from setuptools import find_packages, setup

PACKAGE = "rhomorph_kinematics"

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
    description="Kinematic model of RhoMorph modules: geometry, kinematic tree, loop constraints, morph IK, "
                "mechanics; and the kinematics node.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "kinematics = rhomorph_kinematics.node:main",
        ],
    },
)
