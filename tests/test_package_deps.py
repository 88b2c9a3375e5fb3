"""Every suite package that a package's code imports (at the top or inside a function) is
declared in its package.xml: no hidden dependency between the packages."""
from __future__ import annotations

import ast
import re

import pytest

from rosproc import REPO_ROOT

PACKAGES = sorted(p.parent.name for p in REPO_ROOT.glob("capsule_*/setup.py"))


def imported_suite_packages(pkg: str) -> set[str]:
    out = set()
    for f in (REPO_ROOT / pkg / pkg).rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            out |= {n.split(".")[0] for n in names if n.startswith("capsule_")}
    return out - {pkg}


def declared(pkg: str) -> set[str]:
    xml = (REPO_ROOT / pkg / "package.xml").read_text()
    return set(re.findall(r"<(?:exec_|build_)?depend>(capsule_\w+)</", xml))


def test_the_package_list_is_the_layout():
    assert {"capsule_model", "capsule_coil", "capsule_sim", "capsule_control", "capsule_analysis",
            "capsule_bag", "capsule_bringup"} <= set(PACKAGES)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_imports_of_suite_packages_are_declared(pkg):
    missing = imported_suite_packages(pkg) - declared(pkg)
    assert not missing, f"{pkg}/package.xml does not declare {sorted(missing)}"


def test_model_depends_on_no_suite_package_but_the_parameter_base():
    assert imported_suite_packages("capsule_model") == declared("capsule_model") == {"capsule_params"}


def test_the_parameter_base_depends_on_no_suite_package():
    assert imported_suite_packages("capsule_params") == declared("capsule_params") == set()
