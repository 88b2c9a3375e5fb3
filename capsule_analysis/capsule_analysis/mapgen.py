"""`./capsule crossing-map`: compute the controller's crossing map offline from the model.

Two parts, both from the model (capsule_model) and the simulator's own driver and loop
(capsule_sim.sim_runner), on the sweeps' executor (capsule_analysis.executor: a local process
pool, or a Dask cluster with --scheduler):
1. flat: V_avg on the flat substrate over an (A, f) grid, from three initial states and with
   the friction coefficient at 0.8, 1.0 and 1.2 times Table 1's; each point keeps the lowest
   and highest V_avg (the cruise is chosen robustly from these);
2. crossing: every kick candidate (A, f) runs in the closed loop (this controller, that
   candidate alone) from rest before each Table-2 fold case 2-5 and through the mixed fold
   train of config/fold_train_mixed.yaml; the controller cruises, stalls at the fold and kicks
   from the state it is actually in. Start offsets of the controller give different stall
   states, and commands miss a chunk boundary at random (LATE), as over ROS. Each candidate
   runs at the KICK_PHASES drive phases of the kick's start (the driver synchronises its burst
   to its own phase; every attempt at the same phase here). The entry keeps the phase whose
   first kick crosses most often (among equals the middle of the longest run of them), and at
   that phase: success = every fold's far end passed within the give-up time, and per case the
   success rate, attempts, crossing time and boost time. Entries are ranked by worst-case
   success, then first-kick rate, then mean crossing time; the controller tries them in that
   order, so a fold of a case not in the map gets the entry that crossed all known cases.

Regenerate: ./capsule crossing-map            (about 2.5 min on 2 cores)
"""
from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np

from capsule_coil.contract import Command, send
from capsule_control.crossing_map import MAP_INPUTS, CrossingEntry, CrossingMap, FlatPoint, inputs_hash
from capsule_control.params import repo_root
from capsule_params.cli import Parser

from capsule_graph import exits

from .executor import open_executor
from .sweeps import SweepInputError

CASES = ("case2", "case3", "case4", "case5", "train")
TRAIN_FILE = "config/fold_train_mixed.yaml"   # "train": three mixed folds 32 mm apart, end to end
FLAT_AMPLITUDES = np.round(np.arange(0.10, 0.2001, 0.01), 3)
FLAT_FREQUENCIES = np.arange(10.0, 80.01, 2.0)
KICK_AMPLITUDES = (0.18, 0.20, 0.22, 0.25)
KICK_FREQUENCIES = (12.0, 14.0, 16.0, 18.0, 20.0, 22.0)
MU_FACTORS = (0.8, 1.0, 1.2)
START_OFFSETS = (0.0, 0.02)   # controller start delays [s]: different stall states
KICK_PHASES = tuple(round(2 * math.pi * k / 8, 6) for k in range(8))   # [rad]
LATE = 0.3                    # probability that a command takes effect a chunk late
EVAL_DURATION = 5.0           # [s] per fold; the train gets this per fold


def _flat_point(job):
    from capsule_model import CapsuleParams, Model, classify, initial_state
    from capsule_model.dynamics import IntegrationError

    A, f = job
    inits = (dict(), dict(phase=math.pi), dict(x_r=0.8e-3, v_r=0.05, phase=math.pi / 2))
    out = []
    for k in MU_FACTORS:
        p = dataclasses.replace(CapsuleParams(), mu=CapsuleParams().mu * k)
        m = Model.build(params=p, fold=None)
        for ini in inits:
            try:
                st = initial_state(m, dt_out=1e-3, **ini)
                c = classify(m, A, f, transient=1.5, periods=int(max(30, f)), state=st)
                out.append(c.v_avg)
            except IntegrationError:
                out.append(-math.inf)   # unusable: counts against the point either way
    v = [x for x in out if math.isfinite(x)]
    return FlatPoint(float(A), float(f), min(out) if v else -math.inf, max(out) if v else math.inf)


def _kick_run(job):
    from .closed_loop import run

    cmap_dict, A, f, psi, case, offset, sim = job
    cmap = CrossingMap.from_dict(cmap_dict)
    cmap.crossing = [CrossingEntry(A, f, 1.0, 0.0, start_phase=psi)]
    if case == "train":
        from capsule_sim.sim_config import load_fold_file
        path = str(repo_root() / TRAIN_FILE)
        where, n_folds = dict(fold=None, folds=[path]), len(load_fold_file(path))
    else:
        where, n_folds = dict(fold=case), 1
    duration = EVAL_DURATION * n_folds
    try:
        r = run(cmap, duration, **where, sim=sim, until_past=0.005, start_at=offset,
                late=LATE, seed=START_OFFSETS.index(offset),
                controller={"attempts_per_candidate": 100, "give_up_time": EVAL_DURATION,
                            "kick_phase_spread": 0.0})
    except Exception as exc:  # noqa: BLE001 - an integration failure counts as not crossed
        return A, f, psi, case, offset, None, 0, 0.0, repr(exc)
    tc = r.crossing_times()
    ev = r.events[0] if r.events else None
    ok = ev is not None and all(t is not None for t in tc)
    # attempts: the most any engaged fold needed (1: every fold crossed at its first kick)
    return (A, f, psi, case, offset, (tc[-1] - ev.t_engaged) if ok else None,
            max(e.attempts for e in r.events) if r.events else 0, r.boost_time, "")


CRUISE_PHASES = tuple(round(2 * math.pi * k / 16, 6) for k in range(16))   # [rad]


def _cruise_start(job):
    """Loss over the worst 0.4 s window (the controller's stall window) of the first second of
    cruise from rest, started at drive phase psi [m]; and the advance after 1 s."""
    from capsule_sim.sim_runner import SimRunner
    from .closed_loop import sim_config

    A, f, psi, mu_factor = job
    from capsule_model import CapsuleParams
    runner = SimRunner(sim_config(None, None, {"capsule.mu": CapsuleParams().mu * mu_factor}))
    d, xs = runner.driver, []
    for j in range(110):   # 0.1 s at A = 0 and f (the phase runs), then 1 s of cruise
        send(d, Command(0.0, f) if j < 10 else Command(A, f, 0.0, psi))
        runner.step()
        xs.append(runner.state.x_c)
    x = np.array(xs[9:]) - xs[9]
    worst = min(float(np.min(x[40:] - x[:-40])), float(x[40]))
    return psi, mu_factor, worst, float(x[-1])


def cruise_phase(cmap: CrossingMap, ex) -> dict:
    """The drive phase to start the cruise at: from rest, at some phases the cruise first runs
    backwards for a while (more than the controller's reverse guard allows, at mu x1.2), at
    others it goes forward at once. Score of a phase: its worst 0.4 s progress over the
    friction factors; the chosen one has the best score together with its two neighbours."""
    from capsule_control.params import PARAMETERS

    P = {k: v.default for k, v in PARAMETERS.items()}
    pt = cmap.cruise(P["amplitude_limit"], P["cruise_frequency_min"], P["cruise_frequency_max"])
    jobs = [(pt.amplitude, pt.frequency, psi, k) for psi in CRUISE_PHASES for k in MU_FACTORS]
    res = list(ex.map(_cruise_start, jobs))
    score = {psi: min(r[2] for r in res if r[0] == psi) for psi in CRUISE_PHASES}
    n = len(CRUISE_PHASES)
    robust = {CRUISE_PHASES[i]: min(score[CRUISE_PHASES[(i + d) % n]] for d in (-1, 0, 1)) for i in range(n)}
    best = max(CRUISE_PHASES, key=lambda p: robust[p])
    return {"amplitude": pt.amplitude, "frequency": pt.frequency, "start_phase": best,
            "scan": [[p, round(score[p], 6), round(min(r[3] for r in res if r[0] == p), 6)] for p in CRUISE_PHASES],
            "scan_columns": "phase [rad], worst 0.4 s progress [m], least 1 s advance [m] over mu factors"}


def _best_phase(first: dict[float, float]) -> float:
    """The grid phase whose first-kick rate is highest; among equals, the middle one (the
    lower middle for an even count) of the longest circular run of them: the farthest from
    the phases that do worse."""
    phases = sorted(first)
    top = max(first.values())
    good = [first[p] >= top - 1e-12 for p in phases]
    n = len(phases)
    if all(good):
        return phases[0]
    best_len, best_mid = 0, phases[0]
    for i in range(n):
        if good[i] and not good[i - 1]:   # a run starts here
            j = 0
            while j < n and good[(i + j) % n]:
                j += 1
            if j > best_len:
                best_len, best_mid = j, phases[(i + (j - 1) // 2) % n]
    return best_mid


def compute(workers: int = 2, progress=print, sim: dict | None = None, scheduler: str | None = None) -> CrossingMap:
    """The map, on the sweeps' executor: a local pool of `workers` processes, or the Dask
    cluster at `scheduler`."""
    t0 = time.monotonic()
    jobs = [(A, f) for A in FLAT_AMPLITUDES for f in FLAT_FREQUENCIES]
    with open_executor(scheduler, workers) as ex:
        flat = list(ex.map(_flat_point, jobs, chunksize=4))
        progress(f"flat: {len(flat)} points in {time.monotonic() - t0:.0f} s")
        base = CrossingMap(flat, [], {})
        base.meta["cruise"] = cruise_phase(base, ex)
        progress(f"cruise start phase: {base.meta['cruise']['start_phase']:.2f} rad, {time.monotonic() - t0:.0f} s")
        jobs2 = [(base.to_dict(), A, f, psi, c, off, sim or {}) for A in KICK_AMPLITUDES for f in KICK_FREQUENCIES
                 for psi in KICK_PHASES for c in CASES for off in START_OFFSETS]
        res = []
        for k, r in enumerate(ex.map(_kick_run, jobs2, chunksize=2), 1):
            res.append(r)
            if k % 128 == 0:
                progress(f"crossing: {k}/{len(jobs2)} closed-loop runs, {time.monotonic() - t0:.0f} s")
    progress(f"crossing: {len(res)} closed-loop runs in {time.monotonic() - t0:.0f} s")
    entries = []
    for A in KICK_AMPLITUDES:
        for f in KICK_FREQUENCIES:
            mine = [r for r in res if r[0] == A and r[1] == f]
            first = {psi: float(np.mean([r[5] is not None and r[6] == 1 for r in mine if r[2] == psi]))
                     for psi in KICK_PHASES}
            psi = _best_phase(first)
            per_case, rates, times = {}, [], []
            for c in CASES:
                rows = [r for r in mine if r[2] == psi and r[3] == c]
                ok = [r for r in rows if r[5] is not None]
                rates.append(len(ok) / len(rows))
                times += [r[5] for r in ok]
                per_case[c] = {"success": round(len(ok) / len(rows), 3),
                               "crossing_time": [None if r[5] is None else round(r[5], 3) for r in rows],
                               "attempts": [r[6] for r in rows],
                               "boost_time": [round(r[7], 3) for r in rows]}
            entries.append(CrossingEntry(A, f, round(min(rates), 3),
                                         round(float(np.mean(times)), 3) if times else math.inf, per_case,
                                         start_phase=psi, first_kick=round(first[psi], 3),
                                         phase_scan=[[p, round(first[p], 3)] for p in KICK_PHASES]))
    entries.sort(key=lambda e: (-e.success, -e.first_kick, e.mean_time))
    return CrossingMap(flat, entries, {"cruise": base.meta["cruise"]})


def main(argv: list[str]) -> int:
    ap = Parser(prog="./capsule crossing-map", description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", default=str(repo_root() / "config" / "crossing_map.yaml"))
    ap.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on the Dask cluster at ADDRESS (e.g. tcp://host:8786), as the sweeps do")
    args = ap.parse_args(argv[1:])
    try:
        cmap = compute(args.workers, progress=lambda s: print(s, file=sys.stderr), scheduler=args.scheduler)
    except SweepInputError as exc:
        print(f"crossing-map: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    from capsule_model import CapsuleParams

    cmap.meta = {
        "cruise": cmap.meta["cruise"],
        "generated_by": "./capsule crossing-map",
        "model": "capsule_model, Table 1 parameters " + str(dataclasses.asdict(CapsuleParams())),
        "driver": "capsule_sim simulated coil, default limits",
        "flat_grid": {"amplitude": [float(FLAT_AMPLITUDES[0]), float(FLAT_AMPLITUDES[-1]), 0.01],
                      "frequency": [float(FLAT_FREQUENCIES[0]), float(FLAT_FREQUENCIES[-1]), 2.0],
                      "mu_factors": list(MU_FACTORS), "initial_states": 3},
        "crossing_grid": {"amplitude": list(KICK_AMPLITUDES), "frequency": list(KICK_FREQUENCIES),
                          "cases": list(CASES), "start_offsets": list(START_OFFSETS),
                          "kick_phases": list(KICK_PHASES), "late_commands": LATE,
                          "duration": EVAL_DURATION},
        "units": "SI (N, Hz, m/s, s)",
        # what the map was computed from: the controller and `./capsule control --check` compare
        # this with the same hash of today's files and say "stale" when they differ
        "inputs_sha256": inputs_hash(repo_root()),
        "inputs": list(MAP_INPUTS),
    }
    cmap.save(args.output, header="Crossing map of the fold-crossing controller (capsule_control).\n"
              "Regenerate: ./capsule crossing-map   (see capsule_analysis/mapgen.py)")
    best = cmap.crossing[:5]
    for e in best:
        print(f"A = {e.amplitude:.3f} N  f = {e.frequency:4.1f} Hz  kick phase {e.start_phase:.2f} rad  "
              f"success {e.success:.0%}  first kick {e.first_kick:.0%}  mean crossing time {e.mean_time:.2f} s")
    print(f"wrote {args.output}")
    return exits.OK


if __name__ == "__main__":
    sys.exit(main(sys.argv))
