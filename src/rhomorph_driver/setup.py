"""Build script of rhomorph_driver (ament_python)."""
from setuptools import find_packages, setup

PACKAGE = "rhomorph_driver"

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
    description="Radio gateway link for RhoMorph modules: wire protocol, serial link, driver nodes and fake hardware.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "driver = rhomorph_driver.main:main_driver",
            "fleet = rhomorph_driver.main:main_fleet",
            "fake_hardware = rhomorph_driver.fake.fake_hardware:main",
        ],
    },
)
