"""Sweeps: ranges and bad input, fold fates against the paper, executors agree, interrupts keep data."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import distributed
import numpy as np
import pytest

from capsule_analysis import bifurcation
from capsule_analysis.executor import open_executor, run_sweep
from capsule_analysis.sweeps import (PointSettings, ResultWriter, SweepInputError, load_results,
                                         parse_range, settle)
from capsule_model import Model, load_fold

REPO = Path(__file__).resolve().parents[1]
FAST = PointSettings(transient=1.0, periods=24)


def test_amplitude_range_accepts_newtons_and_millinewtons_with_stop_included():
    assert len(parse_range("0.005:0.22:0.001")) == 216
    np.testing.assert_allclose(parse_range("5mN:220mN:1mN"), parse_range("0.005:0.22:0.001"))
    assert parse_range("208.4mN")[0] == pytest.approx(0.2084)


@pytest.mark.parametrize("text, message", [
    ("", "empty"), ("0.2:0.1:0.01", "reversed"), ("0.1:0.2:0", "step must be positive"),
    ("0.1:0.2:-0.01", "step must be positive"), ("a:0.2:0.01", "not a number"), ("0.1:0.2", "START:STOP:STEP")])
def test_bad_ranges_are_refused_with_a_message(text, message):
    with pytest.raises(SweepInputError, match=message):
        parse_range(text)


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, str(REPO / "tools" / "capsule_cli.py"), *args], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)


@pytest.mark.parametrize("args, message", [
    (["--amplitude", "0.2:0.1:0.01", "--fold", "none"], "reversed"),
    (["--amplitude", "0.1:0.2:0", "--fold", "none"], "step must be positive"),
    (["--amplitude", "0.1:0.2:0.01", "--fold", "case9"], "fold"),
    (["--amplitude", "0.1:0.2:0.01", "--fold", "none", "--scheduler", "tcp://127.0.0.1:9",
      "--scheduler-timeout", "1"], "cannot reach the Dask scheduler"),
])
def test_sweep_cli_refuses_bad_input_before_any_work(tmp_path, args, message):
    out = tmp_path / "out"
    r = _cli("sweep", "bifurcation", "--frequency", "35", "--out", str(out), *args)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr
    assert not out.exists()          # nothing was written: no work started


def test_crossing_map_needs_a_fold(tmp_path):
    r = _cli("sweep", "crossing-map", "--fold", "none", "--amplitude", "0.2:0.21:0.005", "--frequency", "45",
             "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "needs a fold" in r.stderr


@pytest.mark.parametrize("amplitude, motion, crossed", [
    (0.100, "forward_stopped", False),    # Fig. 3e: 77 < A < 180 mN forward, stopped by the fold
    (0.181, "backward", False),           # Fig. 5(a, h): case 5 at 181 mN moves back, never crosses
    (0.215, "backward_stopped", True),    # Fig. 3e: A > 211 mN crossed in the transient, then held
])
def test_case5_fates_at_35_hz_match_the_paper(amplitude, motion, crossed):
    r = settle(Model.build(fold=load_fold("case5")), amplitude, 35.0)
    assert (r.motion, r.crossed) == (motion, crossed)


def _sweep(executor) -> dict:
    model = Model.build()
    tasks = bifurcation.plan(model, np.array([0.012, 0.013, 0.020]), 35.0, True, FAST)
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        w = ResultWriter(d, "b", {})
        run_sweep(tasks, executor, w, progress=False)
        w.close(True, bifurcation.assign_attractors(w.results))
        return load_results(w.npz_path)


def test_dask_local_cluster_and_local_pool_give_identical_sweeps():
    with open_executor(workers=2) as ex:
        local = _sweep(ex)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        with open_executor(client=client) as ex:
            dask = _sweep(ex)
    assert len(local["amplitude"]) == 3 + 2 + 2          # rest, forward and backward (first points shared)
    for key in ("sweep", "amplitude", "label", "v_avg", "motion", "attractor", "poincare_v_r", "x_c_final"):
        np.testing.assert_array_equal(local[key], dask[key], err_msg=key)
    labels = dict(zip(local["amplitude"][local["sweep"] == "rest"], local["label"][local["sweep"] == "rest"]))
    assert labels[0.012] == "P-1-2-0" and labels[0.020] == "P-2-4-0"     # paper, Fig. 3 at 35 Hz


def test_interrupted_sweep_keeps_the_points_it_finished(tmp_path):
    out = tmp_path / "sweep"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, str(REPO / "tools" / "capsule_cli.py"), "sweep", "bifurcation",
                          "--frequency", "35", "--amplitude", "5mN:200mN:0.1mN", "--workers", "1",
                          "--out", str(out), "--no-progress"], cwd=REPO, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         # a shell's background job inherits SIGINT ignored: the sweep must see ^C
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    csv = out / "points.csv"
    try:
        # Wait for 8 finished points (header + 8 rows), however long that takes on a loaded
        # machine: the only limit is pytest's per-test timeout. Stop early if the sweep died.
        while not (csv.exists() and len(csv.read_text().splitlines()) >= 9):
            assert p.poll() is None, p.communicate()[1]
            time.sleep(0.2)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate()
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, stderr
    data = load_results(out / "bifurcation.npz")
    assert data["meta"]["complete"] is False
    n = len(data["amplitude"])
    assert 8 <= n < 1951   # (1951 points take ~30 s here: the interrupt cannot come after the end)
    assert len(csv.read_text().splitlines()) == n + 1
    assert (out / "bifurcation.png").exists() and "PARTIAL" in stdout


def test_the_resumable_loop_keeps_every_finished_run_and_closes_its_writer(capsys):
    """run_resumable (the trial's and the crossing-probability sweep's loop): each finished
    task's rows reach the writer; Ctrl-C in the middle (here task 2 raises it, one worker so the
    order is 1, 2, 3) keeps task 1's rows, says so, returns False; the writer is closed either
    way."""
    import concurrent.futures as cf

    from capsule_analysis.executor import run_resumable

    class Writer:
        def __init__(self):
            self.rows, self.closed = [], False

        def add(self, rows):
            self.rows += rows

        def close(self):
            self.closed = True

    def task(n):
        if n == 2:
            raise KeyboardInterrupt
        return [(n, "a"), (n, "b")]

    with cf.ThreadPoolExecutor(1) as ex:
        w = Writer()
        assert run_resumable(ex, task, [1, 3], w, total=4, initial=0, desc="t", progress=False) is True
        assert sorted(w.rows) == [(1, "a"), (1, "b"), (3, "a"), (3, "b")] and w.closed
        w = Writer()
        assert run_resumable(ex, task, [1, 2, 3], w, total=6, initial=0, desc="t", progress=False) is False
        assert w.rows[:2] == [(1, "a"), (1, "b")] and w.closed
    assert "interrupted: keeping the" in capsys.readouterr().err
