"""ament_python build of capsule_bag; colcon calls this, nobody else needs to."""
from setuptools import find_packages, setup

PACKAGE = "capsule_bag"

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
    description="Recording, replay and offline loading of capsule runs as rosbag2-compatible MCAP files (no model import).",
    license="Apache-2.0",
    # Node executables: "name = capsule_bag.module:main". The ./capsule CLI (tools/capsule_cli.py)
    # is the user-facing entry point; these exist for ROS tooling conventions.
    entry_points={"console_scripts": ["recorder = capsule_bag.cli:record_entry", "player = capsule_bag.cli:play_entry"]},
)
