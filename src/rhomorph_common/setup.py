"""Build script of rhomorph_common (ament_python)."""
from setuptools import find_packages, setup

PACKAGE = "rhomorph_common"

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
    description="The rclpy helpers every RhoMorph node uses: threads, a background node, QoS profiles, "
                "parameter declaration, the shutdown pattern of a main.",
    license="Apache-2.0",
    tests_require=["pytest"],
)
