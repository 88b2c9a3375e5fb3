"""`./capsule classify | simulate` from the command line, as a user runs them."""
import json
import subprocess

import numpy as np
import pytest

from rosproc import REPO_ROOT

CAPSULE = str(REPO_ROOT / "capsule")


def run(*args, check=True):
    p = subprocess.run([CAPSULE, *args], capture_output=True, text=True, timeout=300, cwd=REPO_ROOT)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def test_classify_json_reports_the_paper_label_at_45hz_135mn():
    out = json.loads(run("classify", "--amplitude", "0.135", "--frequency", "45", "--json").stdout.splitlines()[-1])
    assert out["label"] == "P-2-4-1" and out["direction"] == "forward"
    assert (out["period"], out["back_impacts"], out["front_impacts"]) == (2, 4, 1)
    assert out["v_avg"] > 0 and out["crossed"] is None


def test_classify_json_with_the_fig2_fold_crosses_at_209_5mn():
    out = json.loads(run("classify", "--amplitude-mn", "209.5", "--frequency", "45", "--fold", "paper-fig2",
                         "--json").stdout.splitlines()[-1])
    assert out["crossed"] is True
    # crossing time is the located event at the far end g_l + m_b = 26.71 + 5.31 mm
    assert out["fold_far_end"] == pytest.approx(32.02e-3)
    assert 0.9 < out["crossing_time"] < 1.2          # Fig. 10(b): across within about a second


@pytest.mark.parametrize("args, name", [
    (("--amplitude", "nan", "--frequency", "45"), "amplitude"),
    (("--amplitude", "0.1", "--frequency", "0"), "frequency"),
    (("--amplitude", "0.1", "--frequency", "45", "--fold", "case9"), "fold"),
])
def test_classify_refuses_bad_input_naming_it(args, name):
    p = run("classify", *args, check=False)
    assert p.returncode == 2
    assert name in p.stderr and "allowed" in p.stderr


def test_simulate_writes_trajectory_modes_and_events(tmp_path):
    out = tmp_path / "run"
    run("simulate", "--amplitude", "0.2", "--frequency", "45", "--fold", "case3", "--duration", "0.5",
        "--out", str(out))
    d = np.load(str(out) + ".npz")
    assert len(d["t"]) == 5001 and d["t"][-1] == pytest.approx(0.5)
    assert set(np.unique(d["mode"])) <= set(range(18))
    assert len(d["events"]) > 0 and np.all(np.diff(d["events"]["t"]) >= 0)


def test_simulate_refuses_an_unwritable_output_before_running(tmp_path):
    p = run("simulate", "--amplitude", "0.2", "--frequency", "45", "--out", str(tmp_path / "no" / "x"),
            check=False)
    assert p.returncode == 2 and "cannot write --out" in p.stderr
