"""ament_python build of capsule_graph; colcon calls this, nobody else needs to."""
from setuptools import find_packages, setup

PACKAGE = "capsule_graph"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*", "tests", "tests.*"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Capsule suite team",
    maintainer_email="capsule-suite@example.com",
    description="The suite's ROS graph, defined once: topics, QoS, handshakes, time, logging, exit codes.",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
