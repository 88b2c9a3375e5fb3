"""ament_python build of capsule_bringup; colcon calls this, nobody else needs to."""
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "capsule_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "tests", "tests.*"]),
    package_data={PACKAGE: ["py.typed", "data/*", "*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        # `ros2 launch capsule_bringup demo.launch.py` finds them in the package's share
        (f"share/{PACKAGE}/launch", sorted(str(p) for p in Path("launch").glob("*.launch.py"))),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Capsule suite team",
    maintainer_email="capsule-suite@example.com",
    description="Bring-up of the whole suite (the demo): recorder, simulator, controller (and a driver node) as supervised child processes.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
