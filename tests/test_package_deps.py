"""Every package that a package's code imports (at the top or inside a function, in the package
and in its launch files) is declared in its package.xml with the key `rosdep install --from-paths
src` resolves: suite packages by name, ROS packages by name, third-party Python modules by the
rosdep key of ROSDEP_KEYS below. No hidden dependency, between the suite's packages or on the
outside: a workspace that builds does not fail at its first import."""
from __future__ import annotations

import ast
import os
import re
import sys
from pathlib import Path

import pytest

from rosproc import REPO_ROOT

PACKAGES = sorted(p.parent.name for p in REPO_ROOT.glob("capsule_*/setup.py"))

# Third-party modules the product imports -> (rosdep key, PyPI name). The keys are ros/rosdistro's
# rosdep/python.yaml (commit 8468e88, 2026-08-22), each with a Debian/Ubuntu rule (apt package or
# pip). None: Jazzy's rosdep has no key for it; the README section "In your own ROS 2 workspace"
# then says how to install it (pip, at the version tools/requirements.in pins).
ROSDEP_KEYS: dict[str, tuple[str | None, str]] = {
    "numpy": ("python3-numpy", "numpy"),
    "scipy": ("python3-scipy", "scipy"),
    "yaml": ("python3-yaml", "pyyaml"),
    "numba": ("python3-numba", "numba"),                  # debian/ubuntu python3-numba
    "matplotlib": ("python3-matplotlib", "matplotlib"),
    "tqdm": ("python3-tqdm", "tqdm"),
    "serial": ("python3-serial", "pyserial"),
    "rosbags": ("python3-rosbags-pip", "rosbags"),        # a pip key
    # no key for mcap itself; this pip key's package requires mcap>=1.6.0, so rosdep brings it
    "mcap": ("mcap-ros2-support", "mcap"),
    "foxglove": (None, "foxglove-sdk"),
    "distributed": (None, "distributed"),                 # and dask with it
}
# ROS packages that are not among the suite's wheels (so not in the venv's ament index): a
# ROS install has them (ros-jazzy-launch-ros); the tests install them (tests/ros2_tools)
ROS_TOOL_PACKAGES = {"launch", "launch_ros", "ros2launch"}


def ament_packages() -> set[str]:
    """The ROS packages installed here (the wheels and the workspace): their names are their keys."""
    out = set()
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        idx = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages"
        if idx.is_dir():
            out |= {p.name for p in idx.iterdir()}
    return out


def sources(pkg: str) -> list[Path]:
    return sorted((REPO_ROOT / pkg / pkg).rglob("*.py")) + sorted((REPO_ROOT / pkg / "launch").glob("*.py"))


def imports(pkg: str) -> set[str]:
    """Top-level names of every absolute import in the package's code and launch files."""
    out = set()
    for f in sources(pkg):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            out |= {n.split(".")[0] for n in names}
    return out - {pkg, "__future__"}


def imported_suite_packages(pkg: str) -> set[str]:
    return {n for n in imports(pkg) if n.startswith("capsule_")}


def imported_outside(pkg: str) -> set[str]:
    """Imports that are neither the standard library nor a suite package."""
    return {n for n in imports(pkg) if not n.startswith("capsule_") and n not in sys.stdlib_module_names}


def declared_keys(pkg: str) -> set[str]:
    xml = (REPO_ROOT / pkg / "package.xml").read_text()
    return set(re.findall(r"<(?:exec_|build_)?depend>([\w-]+)</", xml))


def declared(pkg: str) -> set[str]:
    return {k for k in declared_keys(pkg) if k.startswith("capsule_")}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_is_well_formed_xml(pkg):
    """colcon and rosdep parse it as XML: `--` inside a comment is not (expat: invalid token)."""
    import xml.etree.ElementTree as ET
    ET.parse(REPO_ROOT / pkg / "package.xml")


def test_the_package_list_is_the_layout():
    assert {"capsule_model", "capsule_coil", "capsule_sim", "capsule_control", "capsule_analysis",
            "capsule_bag", "capsule_bringup"} <= set(PACKAGES)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_imports_of_suite_packages_are_declared(pkg):
    missing = imported_suite_packages(pkg) - declared(pkg)
    assert not missing, f"{pkg}/package.xml does not declare {sorted(missing)}"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_imports_of_ros_and_third_party_packages_are_declared_by_their_rosdep_keys(pkg):
    ros = ament_packages() | ROS_TOOL_PACKAGES
    unknown = sorted(n for n in imported_outside(pkg) if n not in ROSDEP_KEYS and n not in ros)
    assert not unknown, f"{pkg} imports {unknown}: neither a ROS package nor in ROSDEP_KEYS (add its key)"
    keys = declared_keys(pkg)
    need = {n: (ROSDEP_KEYS[n][0] if n in ROSDEP_KEYS else n) for n in imported_outside(pkg)}
    missing = sorted(f"{key} (for import {n})" for n, key in need.items() if key is not None and key not in keys)
    assert not missing, f"{pkg}/package.xml does not declare {missing}"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_no_python_key_is_declared_that_nothing_imports(pkg):
    """A stale third-party key makes every user install what the code no longer needs."""
    table = {key: n for n, (key, _) in ROSDEP_KEYS.items() if key}
    stale = sorted(k for k in declared_keys(pkg) & set(table) if table[k] not in imported_outside(pkg))
    assert not stale, f"{pkg}/package.xml declares {stale}, imported nowhere in {pkg}"


def test_every_module_without_a_rosdep_key_has_its_install_line_in_the_readme():
    readme = (REPO_ROOT / "README.md").read_text()
    section = readme.split("## In your own ROS 2 workspace", 1)
    assert len(section) == 2, "README has no section 'In your own ROS 2 workspace'"
    section = section[1].split("\n## ", 1)[0]
    pins = dict(re.findall(r"^([\w.-]+)==([\w.]+)", (REPO_ROOT / "tools" / "requirements.in").read_text(), re.M))
    for module, (key, pypi) in ROSDEP_KEYS.items():
        if key is None:
            assert f"{pypi}=={pins[pypi]}" in section, f"README: how to get {pypi} ({module}, no rosdep key)"


def test_every_row_of_the_key_table_is_imported_somewhere():
    used = set().union(*(imported_outside(p) for p in PACKAGES))
    assert set(ROSDEP_KEYS) <= used, sorted(set(ROSDEP_KEYS) - used)


def test_model_depends_on_no_suite_package_but_the_parameter_base():
    assert imported_suite_packages("capsule_model") == declared("capsule_model") == {"capsule_params"}


def test_the_parameter_base_depends_on_no_suite_package():
    assert imported_suite_packages("capsule_params") == declared("capsule_params") == set()
