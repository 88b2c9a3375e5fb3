"""Path-following: saltation monodromy against finite differences, the paper's special points at
45 Hz (Fig. 10a), stability along the branch against direct simulation, the CLI's JSON line."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from capsule_analysis import continuation as C
from capsule_analysis.monodromy import finite_difference_monodromy, flow
from capsule_model import Model, classify

REPO = Path(__file__).resolve().parents[1]
F = 45.0
A_START = 0.2084
# Paper, Section 4.2 / Fig. 10(a): fold F at 209.96 mN, V_avg = 0 (P0) at 209.02 mN.
PAPER_FOLD, PAPER_P0 = 0.20996, 0.20902
TOL = 0.05e-3      # 0.05 mN: the paper prints two decimals of mN


@pytest.fixture(scope="module")
def model():
    return Model.build()


@pytest.fixture(scope="module")
def start(model):
    c, y0, stuck = C.orbit_from_simulation(model, A_START, F)
    assert c.label == "P-2-4-2"
    prob = C.ShootingProblem(model, c.period, stuck)
    return C.correct_at(prob, y0, A_START, F)


@pytest.fixture(scope="module")
def branch_up(model, start):
    return C.continue_amplitude(model, start, +1, a_min=0.2070, a_max=0.2110, max_steps=40)


def test_saltation_monodromy_equals_finite_differences_of_the_flow(model, start):
    r = flow(model, start.y0, A_START, F, 2)
    M_fd = finite_difference_monodromy(model, start.y0, A_START, F, 2)
    np.testing.assert_allclose(r.monodromy, M_fd, atol=1e-4 * np.abs(M_fd).max())


def test_saltation_monodromy_handles_stick_phases(model):
    # 35 Hz, 50 mN: P-2-4-0 with the capsule stuck on part of each period (sliding manifold)
    c = classify(model, 0.050, 35.0)
    s = c.final_state
    y0 = np.array([0.0, s.v_c, s.x_r, s.v_r])
    r = flow(model, y0, 0.050, 35.0, c.period, stuck=s.slide == 0)
    from capsule_model import _kernel as K
    assert np.any(r.events["kind"] == K.EV_STICK)
    M_fd = finite_difference_monodromy(model, y0, 0.050, 35.0, c.period, stuck=s.slide == 0)
    np.testing.assert_allclose(r.monodromy, M_fd, atol=1e-4 * np.abs(M_fd).max())


def test_p242_branch_has_the_papers_fold_and_zero_velocity_point(branch_up):
    kinds = {s.type: s.amplitude for s in branch_up.special}
    assert kinds["v_avg_zero"] == pytest.approx(PAPER_P0, abs=TOL)
    assert kinds["fold"] == pytest.approx(PAPER_FOLD, abs=TOL)
    fold = next(s for s in branch_up.special if s.type == "fold")
    assert np.min(np.abs(fold.point.multipliers - 1.0)) < 0.02     # a multiplier at +1


def _distance_after(model, p, periods, eps=1e-7):
    """Direct simulation from the orbit's section state, nudged by eps in v_r: distance to it."""
    y = p.y0.copy()
    y[3] += eps
    r = flow(model, y, p.amplitude, p.frequency, periods, with_monodromy=False)
    return float(np.max(np.abs((r.y1 - p.y0)[1:] / C.STATE_SCALE[1:])))


def test_stability_along_the_branch_agrees_with_direct_simulation(model, branch_up):
    pts = branch_up.points
    stable = [p for p in pts if p.stable and 0.2086 < p.amplitude < 0.2098]
    unstable = [p for p in pts if not p.stable and np.max(np.abs(p.multipliers)) > 1.2]
    assert len(stable) >= 2 and len(unstable) >= 2
    for p in stable[:2]:      # the nudge dies out: the simulation stays on the orbit
        assert _distance_after(model, p, 200) < 1e-5
    for p in unstable[-2:]:   # the nudge grows: the simulation leaves the orbit
        assert _distance_after(model, p, 200) > 1e-2


def test_continue_cli_prints_special_points_as_json(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "tools" / "capsule_cli.py"), "continue", "--frequency", "45",
                        "--amplitude", "208.4mN", "--direction", "up", "--span", "2mN", "--json",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    types = {p["type"]: p["amplitude"] for p in out["points"]}
    assert types["fold"] == pytest.approx(PAPER_FOLD, abs=TOL)
    assert types["v_avg_zero"] == pytest.approx(PAPER_P0, abs=TOL)
    assert (tmp_path / "branch.png").exists() and (tmp_path / "branch.csv").exists()
