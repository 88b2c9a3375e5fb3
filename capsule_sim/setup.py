"""ament_python build of capsule_sim; colcon calls this, nobody else needs to."""
from setuptools import find_packages, setup

PACKAGE = "capsule_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "tests", "tests.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="Capsule suite team",
    maintainer_email="capsule-suite@example.com",
    description="The simulator node: configuration, the runner (model + coil driver), message building, real-time pacing.",
    license="Apache-2.0",
    # Node executables: "name = capsule_sim.module:main". The ./capsule CLI (tools/capsule_cli.py)
    # is the user-facing entry point; these exist for ROS tooling conventions.
    entry_points={"console_scripts": ["sim_node = capsule_sim.sim_node:main"]},
)
