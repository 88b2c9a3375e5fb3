"""ament_python build of capsule_coil; colcon calls this, nobody else needs to."""
from setuptools import find_packages, setup

PACKAGE = "capsule_coil"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "tests", "tests.*"]),
    package_data={PACKAGE: ["py.typed", "data/*", "*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Capsule suite team",
    maintainer_email="capsule-suite@example.com",
    description="The coil driver contract (limits, boost budget, watchdog, lifecycle, synchronised bursts, applied pieces), the drivers found by entry points, the driver node and the conformance suite. Imports neither the model nor numba nor scipy.",
    license="Apache-2.0",
    entry_points={"console_scripts": ["coil_node = capsule_coil.node:main"], "capsule_coil.drivers": ["sim = capsule_coil.drivers.sim:SimulatedCoil", "rl_coil = capsule_coil.drivers.rl:RLCoil", "serial_coil = capsule_coil.drivers.serial:SerialCoil"]},
)
