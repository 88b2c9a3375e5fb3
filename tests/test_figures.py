"""Every shipped figure says where it came from (docs/figures/provenance.yaml: the command and
the commit), and the text of docs/analyses.md says what the shipped V_avg = 0 curve holds."""
from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
import yaml

from rosproc import REPO_ROOT

FIG = REPO_ROOT / "docs" / "figures"
PROV = yaml.safe_load((FIG / "provenance.yaml").read_text())


def test_every_shipped_figure_and_its_data_has_one_provenance_entry():
    listed = [f for e in PROV.values() for f in e["files"]]
    assert len(listed) == len(set(listed))
    shipped = {p.name for p in FIG.iterdir() if p.name != "provenance.yaml"} | {"../view_scene.png"}
    assert set(listed) == shipped
    for name, e in PROV.items():
        assert re.fullmatch(r"[0-9a-f]{40}", e["commit"]), name
        assert e["command"].startswith(("./capsule ", "python -m ")), name


def test_each_provenance_commit_is_in_this_trees_history():
    shallow = subprocess.run(["git", "rev-parse", "--is-shallow-repository"], cwd=REPO_ROOT,
                             capture_output=True, text=True)
    if shallow.returncode != 0 or shallow.stdout.strip() != "false":
        pytest.skip("not a full git clone: the commits cannot be looked up")
    for name, e in PROV.items():
        r = subprocess.run(["git", "merge-base", "--is-ancestor", e["commit"], "HEAD"], cwd=REPO_ROOT)
        assert r.returncode == 0, f"{name}: {e['commit']} is not an ancestor of HEAD"


def test_the_analyses_text_states_what_the_shipped_v_avg_zero_curve_holds():
    """Point count, frequency span, lowest amplitude and where P1 (191 mN, 41 Hz) lies, from the
    CSV itself: a regenerated curve with other numbers makes this fail until the text follows."""
    c = np.loadtxt(FIG / "continuation-45Hz-v_avg_zero_curve.csv", delimiter=",", skiprows=1)
    A, f = c[:, 0] * 1e3, c[:, 1]
    order = np.argsort(f)
    at41 = np.interp(41.0, f[order], A[order])
    text = (REPO_ROOT / "docs" / "analyses.md").read_text()
    want = [f"{len(c)} points", f"{f.min():.2f} Hz", f"{f.max():.2f} Hz", f"{A.min():.2f} mN at {f[np.argmin(A)]:.2f} Hz",
            f"{at41:.2f} mN", f"{at41 - 191.0:.1f} mN"]
    for w in want:
        assert w in text, w
