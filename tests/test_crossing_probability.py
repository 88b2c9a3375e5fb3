"""Crossing probability under a prior (`./capsule sweep crossing-probability`, issue 14):
the Wilson interval against a hand calculation, a zero-width prior against `./capsule classify`,
the interval's coverage against a large run, Dask == local pool, resume, bad input, and the
controller taking the kick with the highest lower bound."""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import distributed
import pytest

from capsule_analysis import cli as analysis_cli
from capsule_analysis.executor import open_executor, run_all
from capsule_analysis.prior import load_prior
from capsule_analysis.probability import RunSettings, aggregate, plan, run_prob_task, wilson
from rosproc import REPO_ROOT, project_env

# A cheap point with an uncertain outcome: the capsule starts on the case-3 fold's far slope
# (x_c0 20-30 mm; the fold's contact ends at 31.995 mm), at a random drive phase and friction,
# and has 0.5 s at 0.2 N, 45 Hz to get past the far end: about one run in two does.
ON_THE_FOLD = """\
name: on-the-fold
source: test prior (a cheap point whose outcome is uncertain)
parameters:
  x_c0: {uniform: [0.020, 0.030]}
  phase0: {uniform: [0.0, 6.283185307179586]}
  mu_factor: {uniform: [0.8, 1.2]}
"""
# Its probability from a large run (4000 draws, seed 1000, not the seeds used below):
#   ./capsule sweep crossing-probability --fold case3 --prior PRIOR --amplitude 0.2 --frequency 45 \
#       --samples 4000 --seed 1000 --duration 0.5
# printed k = REF_K of REF_N crossed.
REF_K, REF_N = 2033, 4000


def _csv(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _sweep(argv, **kw):
    return subprocess.run(["./capsule", "sweep", "crossing-probability", *argv, "--no-progress"], cwd=REPO_ROOT,
                          env=project_env(), capture_output=True, text=True, timeout=240, **kw)


def test_wilson_interval_matches_the_hand_calculation():
    """z = 1.96: 8 of 10 -> p = 0.8, d = 1 + z^2/10 = 1.38415, centre = (0.8 + 0.19207)/d = 0.71674,
    half = z sqrt(0.016 + 0.0096037)/d = 0.22658: [0.4902, 0.9433]. 0 of 10: [0, z^2/10/d = 0.2775].
    50 of 100: centred on 0.5, half = z sqrt(0.0025 + 0.00009604)/1.038415 = 0.09617."""
    lo, hi = wilson(8, 10)
    assert lo == pytest.approx(0.4902, abs=5e-5) and hi == pytest.approx(0.9433, abs=5e-5)
    assert wilson(0, 10) == pytest.approx((0.0, 0.27753), abs=5e-5)
    assert wilson(10, 10) == pytest.approx((1 - 0.27753, 1.0), abs=5e-5)
    lo, hi = wilson(50, 100)
    assert (lo + hi) / 2 == pytest.approx(0.5) and hi - lo == pytest.approx(2 * 0.09617, abs=1e-4)


def test_zero_width_prior_gives_the_deterministic_classify_outcome(tmp_path):
    """With every quantity at its nominal value the N runs of an excitation are one run N times:
    p is 0 or 1 and equals `./capsule classify` (1 s transient + 45 periods = the sweep's 2 s,
    from rest at phase 0) at each point, crossing time included; below ~209 mN the case-3 fold
    holds the capsule at 45 Hz, above it crosses (paper Fig. 3 / 12a: threshold 209-211 mN)."""
    out = tmp_path / "zw"
    amps = (0.19, 0.20, 0.21, 0.22)
    res = _sweep(["--fold", "case3", "--prior", "zero-width", "--amplitude", "190mN:220mN:10mN",
                  "--frequency", "45", "--samples", "3", "--duration", "2", "--workers", "2", "--out", str(out)])
    assert res.returncode == 0, res.stderr
    rows = {round(float(r["amplitude_N"]), 3): r for r in _csv(out / "crossing_probability.csv")}
    assert sorted(rows) == list(amps)
    seen = set()
    for A in amps:
        c = subprocess.run(["./capsule", "classify", "--fold", "case3", "--amplitude", str(A), "--frequency", "45",
                            "--transient", "1", "--periods", "45", "--json"], cwd=REPO_ROOT, env=project_env(),
                           capture_output=True, text=True, timeout=120)
        assert c.returncode == 0, c.stderr
        det = json.loads(c.stdout.strip().splitlines()[-1])
        r = rows[A]
        assert int(r["n"]) == 3 and float(r["p"]) == float(det["crossed"]), (A, r, det)
        if det["crossed"]:
            assert float(r["t_cross_median_s"]) == pytest.approx(det["crossing_time"], abs=1e-9)
        seen.add(det["crossed"])
    assert seen == {True, False}      # both outcomes occur on this line


def test_wilson_intervals_of_small_maps_cover_the_probability_of_a_large_run(tmp_path):
    """40 maps of N = 10 runs (seeds 1-40) at the on-the-fold point: the stated 95 % interval
    holds the large run's probability (2033/4000 = 0.508, its own Wilson 95 %
    interval 0.493-0.524) in about 95 % of them. At
    n = 10, p = 0.508 the Wilson interval's exact coverage is 97.8 % (k = 2..8 of 10 are covered);
    40 maps then miss at most 3 with probability 0.99 (the seeds are fixed: the outcome is
    reproducible, not a 1 % flake). The naive Wald interval p +- 1.96
    sqrt(p(1-p)/n) covers only 89 % there; it is checked to show the test can tell."""
    prior_path = tmp_path / "prior.yaml"
    prior_path.write_text(ON_THE_FOLD)
    prior = load_prior(prior_path)
    exc = [(0.2, 45.0, math.nan)]
    rows_by_seed = {}
    tasks = []
    for seed in range(1, 41):
        tasks += plan(RunSettings("case3", prior, seed, 0.5), exc, 10)
    with open_executor(workers=2) as ex:
        def on_result(i, rows):
            rows_by_seed.setdefault(tasks[i].settings.seed, []).extend(rows)
        run_all(ex, run_prob_task, tasks, on_result)
    p_ref = REF_K / REF_N
    covered = wald_covered = 0
    pooled = 0
    for seed in range(1, 41):
        (row,) = aggregate(rows_by_seed[seed], exc)
        assert row["n"] == 10 and row["errors"] == 0
        covered += row["p_low"] <= p_ref <= row["p_high"]
        p = row["p"]
        h = 1.959964 * math.sqrt(p * (1 - p) / 10)
        wald_covered += p - h <= p_ref <= p + h
        pooled += row["crossed"]
    assert covered >= 37, f"{covered}/40 Wilson intervals hold {p_ref}"
    # the 400 runs together agree with the large run (their own 95 % interval holds it)
    lo, hi = wilson(pooled, 400)
    assert lo <= p_ref <= hi, (pooled, lo, hi)
    assert wald_covered <= covered


def test_dask_local_cluster_gives_the_local_pool_result(tmp_path):
    """The same command on a Dask LocalCluster (--scheduler) and on the local pool: identical
    runs.csv rows (each run is a pure function of the draw (seed, i) and the excitation)."""
    prior_path = tmp_path / "prior.yaml"
    prior_path.write_text(ON_THE_FOLD)
    argv = ["sweep", "crossing-probability", "--fold", "case3", "--prior", str(prior_path), "--amplitude",
            "0.19:0.21:0.02", "--frequency", "45", "--samples", "6", "--duration", "0.5", "--no-progress"]
    assert analysis_cli.main(argv + ["--out", str(tmp_path / "local"), "--workers", "2"]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert analysis_cli.main(argv + ["--out", str(tmp_path / "dask"), "--scheduler",
                                         cluster.scheduler_address]) == 0

    def key(r):
        return (r["amplitude_N"], int(r["sample"]))
    local = sorted(_csv(tmp_path / "local" / "runs.csv"), key=key)
    dask = sorted(_csv(tmp_path / "dask" / "runs.csv"), key=key)
    assert len(local) == 12 and local == dask
    assert _csv(tmp_path / "local" / "crossing_probability.csv") == _csv(tmp_path / "dask" / "crossing_probability.csv")
    assert len({r["crossed"] for r in local}) == 2       # not a trivial all-0 / all-1 case


def test_an_interrupted_sweep_resumes_to_the_same_map_and_other_settings_are_refused(tmp_path):
    """runs.csv cut to its first 5 runs (as an interrupted sweep leaves it) + the same command:
    5 resumed, the other 7 run, the map equal to the uninterrupted one. The same --out with
    another seed: exit 2, one line."""
    prior_path = tmp_path / "prior.yaml"
    prior_path.write_text(ON_THE_FOLD)
    argv = ["--fold", "case3", "--prior", str(prior_path), "--amplitude", "0.2", "--frequency", "45",
            "--samples", "12", "--duration", "0.5", "--workers", "1"]
    full = _sweep(argv + ["--out", str(tmp_path / "a")])
    assert full.returncode == 0, full.stderr
    lines = (tmp_path / "a" / "runs.csv").read_text().splitlines(keepends=True)
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "runs.csv").write_text("".join(lines[:6]))
    (tmp_path / "b" / "meta.json").write_text((tmp_path / "a" / "meta.json").read_text())
    res = _sweep(argv + ["--out", str(tmp_path / "b")])
    assert res.returncode == 0, res.stderr
    assert "12 runs (5 resumed)" in res.stdout
    assert _csv(tmp_path / "b" / "crossing_probability.csv") == _csv(tmp_path / "a" / "crossing_probability.csv")
    bad = _sweep(argv + ["--out", str(tmp_path / "b"), "--seed", "7"])
    assert bad.returncode == 2 and "other settings" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("extra,needle", [
    (["--prior", "PRIOR_BAD_KEY"], "unknown key 'fold_depth'"),
    (["--prior", "default", "--fold", "paper-fig2"], "needs the fold's geometry"),
    (["--prior", "zero-width", "--samples", "0"], "--samples 0"),
    (["--prior", "zero-width", "--phase", "7"], "[0, 2 pi]"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, extra, needle):
    bad = tmp_path / "bad.yaml"
    bad.write_text("parameters:\n  fold_depth: {uniform: [1, 2]}\n")
    argv = ["--fold", "case3", "--amplitude", "0.2", "--frequency", "45", "--samples", "2", "--out", str(tmp_path / "o")]
    argv = argv + [str(bad) if x == "PRIOR_BAD_KEY" else x for x in extra]
    res = _sweep(argv)
    assert res.returncode == 2 and needle in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and "Traceback" not in res.stderr


def test_controller_takes_the_kick_with_the_highest_lower_bound(tmp_path):
    """Two kicks: 0.20 N 12 Hz crossed 9 of 10 (p 0.9, Wilson low 0.596) and 0.18 N 12 Hz 80 of
    100 (p 0.8, low 0.711): the controller tries the second first, although its p is lower;
    `control --check` lists it first with its interval. In closed loop on case 3 the first
    attempt is that kick."""
    from capsule_analysis.closed_loop import run
    from capsule_control.crossing_map import CrossingMap, load_probability_map
    from capsule_control.logic import ControllerConfig, FoldCrossingController

    pm = tmp_path / "crossing_probability.csv"
    lo1, hi1 = wilson(9, 10)
    lo2, hi2 = wilson(80, 100)
    pm.write_text("amplitude_N,frequency_Hz,phase_rad,n,crossed,p,p_low,p_high,t_cross_median_s\n"
                  f"0.2,12,4.712389,10,9,0.9,{lo1},{hi1},1.3\n0.18,12,4.712389,100,80,0.8,{lo2},{hi2},1.4\n")
    cmap = CrossingMap.load(REPO_ROOT / "config" / "crossing_map.yaml")
    pmap = cmap.with_probabilities(load_probability_map(pm), str(pm))
    ctrl = FoldCrossingController(ControllerConfig.from_mapping({}), pmap)
    assert [e.key for e in ctrl.kick_order()] == [(0.18, 12.0), (0.2, 12.0)]
    # the deterministic map's own order is unchanged by the lower-bound key (all -1 there)
    det = FoldCrossingController(ControllerConfig.from_mapping({}), cmap).kick_order()
    assert det[0].key == (0.2, 12.0) and all(math.isnan(e.probability_low) for e in det)
    res = subprocess.run(["./capsule", "control", "--check", "-p", f"probability_map:={pm}"], cwd=REPO_ROOT,
                         env=project_env(), capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    first = [ln for ln in res.stdout.splitlines() if ln.strip().startswith("1.")][0]
    assert "A = 0.180 N, f = 12.0 Hz" in first and f"[{lo2:.2f}, {hi2:.2f}], N = 100" in first
    r = run(pmap, 4.0, fold="case3", until_past=0.005)
    assert r.events and r.events[0].entries[0] == (0.18, 12.0)


if __name__ == "__main__":   # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
