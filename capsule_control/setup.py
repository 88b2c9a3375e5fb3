"""ament_python build of capsule_control; colcon calls this, nobody else needs to."""
from setuptools import find_packages, setup

PACKAGE = "capsule_control"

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
    description="Fold-crossing controller logic (pure Python) and the controller node.",
    license="Apache-2.0",
    # Node executables: "name = capsule_control.module:main". The ./capsule CLI (tools/capsule_cli.py)
    # is the user-facing entry point; these exist for ROS tooling conventions.
    entry_points={"console_scripts": ["controller_node = capsule_control.node:main"]},
)
