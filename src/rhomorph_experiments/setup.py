"""Build script of rhomorph_experiments (ament_python)."""
from setuptools import find_packages, setup

PACKAGE = "rhomorph_experiments"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml", "README.md"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="RhoMorph developers",
    maintainer_email="dev@rhomorph.invalid",
    description="Recording RhoMorph runs to rosbag2 (MCAP) and reproducing the paper's experiments as figures.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "record = rhomorph_experiments.record:main",
            "publish_telemetry = rhomorph_experiments.publish_telemetry:main",
            "analyze = rhomorph_experiments.analyze:main",
            "scenario = rhomorph_experiments.scenario:main",
            "demo = rhomorph_experiments.demo:main",
        ],
    },
)
