"""ament_python build of capsule_view; colcon calls this, nobody else needs to."""
from setuptools import find_packages, setup

PACKAGE = "capsule_view"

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
    description="Live and recorded view of a capsule run in Foxglove (foxglove-sdk WebSocket server, 3D scene, plots).",
    license="Apache-2.0",
    # The ./capsule CLI (tools/capsule_cli.py, subcommand `view`) is the user-facing entry point.
    entry_points={"console_scripts": ["view = capsule_view.cli:entry"]},
)
