"""The tree passes its own lint and type configuration (pyproject.toml): ruff on every Python
file, mypy on the pure packages (capsule_model; capsule_coil's contract, registry, drivers)."""
from __future__ import annotations

import subprocess
import sys

import pytest

from rosproc import REPO_ROOT


@pytest.mark.parametrize("tool, args", [
    ("ruff", ["check", "--no-cache", "."]),
    ("mypy", ["--no-incremental"]),
])
def test_tree_is_clean(tool, args):
    res = subprocess.run([sys.executable, "-m", tool, *args], cwd=REPO_ROOT, capture_output=True, text=True,
                         timeout=240)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]


def test_ruff_finds_what_it_is_configured_to_find(tmp_path):
    """The configuration is live: an unused import and an undefined name are reported."""
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n\n\ndef f():\n    return undefined_name\n")
    res = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "--config",
                          str(REPO_ROOT / "pyproject.toml"), str(bad)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    assert "F401" in res.stdout and "F821" in res.stdout
