"""The virtual trial (capsule_analysis.trial, `./capsule trial`): segments drawn from a prior, the
closed loop per strategy, the same rows on every executor, replay bit for bit, the fast fold
fit's error against the exact Eq. 1-14 force, bad input."""
from __future__ import annotations

import csv
import json
import math
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from capsule_analysis import fold_table, trial
from capsule_analysis.segment_prior import load_segment_prior, segment_seed
from capsule_control.params import repo_root

ROOT = repo_root()
CASE2_TRAIN = """name: zero-width-case2-train
source: Table 2's case 2 every 32 mm from Table 2's x_b, Table 1, at rest, drive phase 0
segment: {first_x_b: 0.01266}
fold: {spacing: 0.032, h: 1.6e-3, w: 1.665e-3, E: 10000.0}
"""
SMALL = """name: small
source: test prior (spreads as segment-default, friction and start only wider)
segment:
  mu_factor: {uniform: [0.8, 1.2]}
  substrate_E_factor: {uniform: [0.8, 1.2]}
  x_r0: {uniform: [0.0, 1.6e-3]}
  phase0: {uniform: [0.0, 6.283185307179586]}
fold:
  spacing: {uniform: [0.032, 0.048]}
  h: {uniform: [1.6e-3, 2.347e-3]}
  w: {uniform: [1.545e-3, 1.665e-3]}
  E: {uniform: [10000.0, 25000.0]}
"""


def _settings(prior_path, folds, **kw):
    a = trial.parser().parse_args(["--prior", str(prior_path), "--folds", str(folds), "--population", "1"])
    return trial._settings(a, kw.get("open_loop", (0.0, 0.0)))


def _csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_zero_width_prior_reproduces_the_deterministic_closed_loop_train(tmp_path):
    """A prior of zero width (case 2 every 32 mm, Table 1, at rest, phase 0) gives the trial
    exactly the closed-loop result of that train built the suite's way (closed_loop.run with
    'case2@x_b' folds, the same late-command seed): the same crossing times, the same x_c."""
    from capsule_analysis.closed_loop import run
    from capsule_control.crossing_map import CrossingMap

    p = tmp_path / "zw.yaml"
    p.write_text(CASE2_TRAIN)
    prior = load_segment_prior(p)
    assert prior.zero_width
    s = _settings(p, 3)
    seed = segment_seed(0, 4)
    row = trial.run_segment(s, "controller", 4, seed)
    cmap = CrossingMap.load(ROOT / "config" / "crossing_map.yaml")
    ref = run(cmap, 3 * trial.FOLD_BUDGET, fold=None, folds=["case2@0.01266", "case2@0.04466", "case2@0.07666"],
              until_past=0.0, late=trial.LATE, seed=seed)
    times = ref.crossing_times()
    assert all(t is not None for t in times)
    assert row["success"] == 1 and row["folds_crossed"] == 3
    assert row["crossing_times_s"] == ";".join(repr(t) for t in times)
    assert row["transit_time_s"] == times[-1]
    assert row["distance_m"] == pytest.approx(ref.fold_far_ends[-1], abs=0)
    # every draw of a zero-width prior is this segment
    assert replace(prior.draw(seed, 3), seed=0) == replace(prior.draw(segment_seed(7, 123), 3), seed=0)


def test_a_segment_depends_only_on_its_seed_and_draws_stay_aligned(tmp_path):
    """The same seed gives the same segment; fixing one key (mu) leaves every other draw of the
    segment as it was (every key is drawn, fixed or not); the train is spaced as drawn."""
    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    q = tmp_path / "fixed_mu.yaml"
    q.write_text(SMALL.replace("mu_factor: {uniform: [0.8, 1.2]}", "mu_factor: 1.0"))
    a, b = load_segment_prior(p), load_segment_prior(q)
    s1, s2, s3 = a.draw(17, 10), a.draw(17, 10), b.draw(17, 10)
    assert s1 == s2
    assert s3.mu_factor == 1.0 and s1.mu_factor != 1.0
    assert s3.folds == s1.folds and s3.phase0 == s1.phase0
    gaps = np.diff([f.x_b for f in s1.folds])
    assert np.all((gaps >= 0.032) & (gaps <= 0.048)) and len(set(gaps.round(12))) == 9
    assert all(1.6e-3 <= f.h <= 2.347e-3 and 10e3 <= f.E <= 25e3 for f in s1.folds)
    assert a.draw(18, 10) != s1


def test_effort_and_boost_of_linear_pieces_by_hand():
    """integral of A^2 over a ramp 0 -> 0.2 N in 1 s = 0.04 / 3; above 0.2 N on a ramp 0.1 -> 0.3 N
    in 1 s: half of it."""
    from capsule_coil.contract import Piece

    e, b = trial._effort_boost([Piece(0.0, 1.0, 0.0, 12.0, 0.2, 12.0, 0.0)], 0.2)
    assert e == pytest.approx(0.04 / 3, rel=1e-12) and b == 0.0
    e, b = trial._effort_boost([Piece(2.0, 3.0, 0.1, 12.0, 0.3, 12.0, 0.0), Piece(3.0, 3.5, 0.25, 12.0, 0.25, 12.0, 1.0)],
                               0.2)
    assert b == pytest.approx(0.5 + 0.5, rel=1e-12)
    assert e == pytest.approx((0.01 + 0.03 + 0.09) / 3 + 0.5 * 0.0625, rel=1e-12)


def test_lab_strategy_from_a_file_that_leaves_the_coil_off_never_reaches_the_first_fold(tmp_path):
    """FILE.py:Class with the controller's interface: A = 0 throughout, so the capsule stays at
    x_c = 0 (at rest, Table 1 friction holds it), effort 0, failure 'never reached the fold'
    after the fold budget."""
    p = tmp_path / "zw.yaml"
    p.write_text(CASE2_TRAIN)
    s = _settings(p, 2)
    row = trial.run_segment(s, str(ROOT / "tests" / "fixtures" / "trial_strategies.py") + ":CoilOff", 0, 5)
    assert row["success"] == 0 and row["folds_crossed"] == 0 and row["failed_fold"] == 0
    assert row["reason"].startswith("never reached the fold")
    assert row["effort_N2s"] == 0.0 and row["boost_time_s"] == 0.0
    assert row["model_time_s"] == pytest.approx(trial.FOLD_BUDGET, abs=0.011)


@pytest.mark.timeout(600)
def test_dask_local_cluster_gives_the_local_pool_rows_and_replay_reproduces_them(tmp_path, capsys):
    """A small population (4 segments x 2 folds, the controller and the fixed cruise) on the
    local pool and on a Dask LocalCluster of two workers: identical runs.csv rows. Then every
    failure (the fixed cruise never crosses) and a success re-run alone with --replay SEED give
    their rows bit for bit, and --bag records the replay with the same x_c."""
    import distributed

    p = tmp_path / "small.yaml"
    p.write_text(SMALL)
    argv = ["trial", "--prior", str(p), "--folds", "2", "--population", "4", "--strategy", "controller",
            "--strategy", "fixed-cruise", "--no-progress", "--seed", "3"]
    assert trial.main(argv + ["--out", str(tmp_path / "local"), "--workers", "2"]) == 0
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert trial.main(argv + ["--out", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address]) == 0

    def key(r):
        return (r["strategy"], int(r["seed"]))
    local = sorted(_csv(tmp_path / "local" / "runs.csv"), key=key)
    dask = sorted(_csv(tmp_path / "dask" / "runs.csv"), key=key)
    assert len(local) == 8 and local == dask
    assert [int(r["seed"]) for r in local[:4]] == [3_000_000 + i for i in range(4)]
    fails = [r for r in local if r["success"] == "0"]
    assert {r["strategy"] for r in fails} >= {"fixed-cruise"}
    table = _csv(tmp_path / "local" / "strategies.csv")
    assert [r["strategy"] for r in table] == ["controller", "fixed-cruise"]
    md = (tmp_path / "local" / "strategies.md").read_text()
    for r in fails:
        assert f"| {r['strategy']} | {r['index']} | {r['seed']} | {r['failed_fold']} | {r['reason']} |" in md

    success = next(r for r in local if r["success"] == "1")
    # in process, as ./capsule trial runs it (capsule_bringup.trial.main): no interpreter start-ups
    from capsule_bringup import trial as trial_cli
    for r in (fails[0], success):
        assert trial_cli.main(["trial", "--prior", str(p), "--folds", "2", "--replay", r["seed"], "--strategy",
                               r["strategy"], "--out", str(tmp_path / "local")]) == 0
        got = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert {k: trial._cell(v) for k, v in got.items() if k != "index"} == \
            {k: v for k, v in r.items() if k != "index"}

    bag = tmp_path / "replay_bag"
    assert trial_cli.main(["trial", "--prior", str(p), "--folds", "2", "--replay", success["seed"], "--strategy",
                           "controller", "--bag", str(bag), "--out", str(tmp_path / "local")]) == 0
    from capsule_bag import load
    batches = load(bag)["/capsule/state_batch"]
    t, x = np.asarray(batches["t"]), np.asarray(batches["x_c"])
    seg = load_segment_prior(p).draw(int(success["seed"]), 2)
    for f, tc in zip(trial.segment_config(seg).folds, success["crossing_times_s"].split(";")):
        # the 1 kHz sample the row's crossing was seen at is in the bag, past the fold's far end,
        # and at 10 kHz the capsule passed it less than 1 ms before
        i = int(np.nonzero(t == float(tc))[0][0])
        first = int(np.nonzero(x > f.far_end)[0][0])
        assert x[i] > f.far_end and 0 <= t[i] - t[first] < 1e-3


def test_fold_table_is_current_and_its_fit_is_within_the_stated_error_of_the_exact_force():
    """Two folds drawn in the table's box (not nodes): max |F_b(table) - F_x(Eq. 1-14)| below
    ERROR_BOUND of the peak |F_x| (the README states the measured numbers); at a node the
    table's fit is within the exact Eq. 15 fit's own error plus 1 % of the peak."""
    from capsule_model.contact import fit_fold_force, fold_force_b

    table = fold_table.default_table()
    assert fold_table.staleness(table) == ""
    for v in fold_table.random_folds(2, seed=11):
        x, fx = fold_table.exact_curve(*v, step=0.1e-3)
        fit = table.fit(*v)
        err, peak = float(np.max(np.abs(fold_force_b(x, fit) - fx))), float(np.max(np.abs(fx)))
        assert err <= fold_table.ERROR_BOUND * peak, (v, err, peak)
        assert fit.far_end == pytest.approx(x[np.nonzero(np.abs(fx) > 1e-4 * peak)[0][-1]], abs=0.2e-3)
    node = tuple(fold_table.GRID[a][1] for a in fold_table.AXES)
    x, fx = fold_table.exact_curve(*node, step=0.1e-3)
    peak = float(np.max(np.abs(fx)))
    exact = fit_fold_force(x, fx)
    err = float(np.max(np.abs(fold_force_b(x, table.fit(*node)) - fx)))
    assert err <= exact.max_error + 0.01 * peak


def test_outside_the_box_the_fit_is_exact_and_a_table_preset_fold_is_table_2s():
    from capsule_analysis.segment_prior import FoldDraw
    from capsule_model.params import CapsuleParams
    from capsule_model.presets import load_fold

    cp = CapsuleParams()
    assert trial.fold_fit(FoldDraw(0.05, 1.6e-3, 1.665e-3, 25e3), cp) == load_fold("case3").shifted(0.05 - 12.66e-3)
    t = trial.fold_fit(FoldDraw(0.05, 2.0e-3, 1.6e-3, 12e3), cp)
    assert t.source.startswith("fold table")
    assert not fold_table.default_table().covers(3.0e-3, 1.6e-3, 12e3, cp.E)


@pytest.mark.parametrize("args, needle", [
    (["--population", "2", "--strategy", "no-such"], "--strategy 'no-such'"),
    (["--population", "0"], "--population 0"),
    (["--population", "2", "--prior", "/nonexistent.yaml"], "cannot read it"),
    (["--population", "2", "--prior", "config/priors/default.yaml"], "single-fold prior"),
    (["--folds", "2"], "--population M is required"),
    (["--population", "2", "--bag", "/tmp/x"], "--bag records one run"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, args, needle):
    out = subprocess.run([str(ROOT / "capsule"), "trial", "--out", str(tmp_path / "o"), *args],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in out.stderr, out.stderr


def test_shipped_segment_prior_says_which_values_are_the_papers_and_which_are_assumptions():
    prior = load_segment_prior("segment-default")
    assert "Table 2" in prior.source and "Assumptions" in prior.source
    assert prior.fold["h"].a == 1.6e-3 and prior.fold["h"].b == 2.347e-3          # Table 2's span
    assert prior.fold["E"].a == 10e3 and prior.fold["E"].b == 25e3
    seg = prior.draw(segment_seed(0, 0), 10)
    assert len(seg.folds) == 10 and not math.isnan(seg.phase0)
    tb = fold_table.default_table()
    assert all(tb.covers(f.h, f.w, f.E, 10e3 * seg.substrate_E_factor) for f in seg.folds)
