"""Benchmark: model-seconds per wall-second of the event-located kernel against the kernel as it was
before issue 14a (bench/git_baseline.py, from git history) and against scipy.integrate.solve_ivp with
events, all in the same run.

Kernel vs baseline kernel: simulate() of each at A = 0.2 N, f = 45 Hz from the zero state, without a
fold and with fold case 3, at dt_out 1 ms (what classify uses) and 0.1 ms, run alternately
--repeats times, best wall time of each; the ratio is baseline wall / today's wall. The two
trajectories must be the same (samples, events, Poincare points): the line says whether they are.
Also classify() (what `./capsule classify` runs) without a fold, 3 s transient + --classify-seconds,
with each kernel's advance(), and whether both give the same result.

Both use the model's own right-hand side, switching functions and discrete transitions
(capsule_model._kernel: _rhs, _event_value, apply_event): only the integration loop differs.
Accuracy: both at the same rtol/atol, each compared with a tight reference (our kernel with
Runge-Kutta everywhere at rtol 1e-13) on x_c at the end of the horizon. Prints a ratio against the baseline.

    .venv/bin/python bench/integrator.py [--horizon S] [--repeats N] [--classify-seconds S] [--ivp-horizon S]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from capsule_model import Model, classify, initial_state, load_fold, simulate
from capsule_model import analysis
from capsule_model import _kernel as K
from capsule_model.dynamics import Segment

sys.path.insert(0, str(Path(__file__).resolve().parent))
from git_baseline import baseline_kernel as _baseline  # noqa: E402

baseline_kernel = _baseline()   # the kernel before issue 14a, from git history (bench/git_baseline.py)


def ivp_simulate(model: Model, A: float, f: float, T: float, rtol: float, method: str = "RK45"):
    """The hybrid model with solve_ivp: integrate until a terminal event, apply it, restart."""
    P, br, co, ct = model.P, model.fold.breaks, model.fold.coef, model.fold.contact
    st = initial_state(model)
    y = np.array([st.x_c, st.v_c, st.x_r, st.v_r])
    d = np.array([st.h1, st.h2, st.slide, st.seg], dtype=np.int64)
    t = 0.0
    n_events = 0
    atol = np.array(model.atol) * rtol / model.rtol
    out = np.empty(4)
    while t < T:
        def rhs(tt, yy):
            K._rhs(tt, yy, A, 0.0, 0.0, f, 0.0, d[0], d[1], d[2], d[3], P, br, co, out)
            return out.copy()

        events = []
        for k in range(5):
            def ev(tt, yy, k=k):
                return K._event_value(k, yy, d[0], d[1], d[2], d[3], P, br, co)
            ev.terminal, ev.direction = True, 1.0
            events.append(ev)
        sol = solve_ivp(rhs, (t, T), y, method=method, rtol=rtol, atol=atol, events=events,
                        max_step=model.max_step)
        if sol.status == 1:
            k_hit = min((float(sol.t_events[k][0]), k) for k in range(5) if len(sol.t_events[k]))[1]
            t = float(sol.t_events[k_hit][0])
            y = np.array(sol.y_events[k_hit][0])
            K.apply_event(k_hit, y, d, P, br, co, ct)
            if d[2] == 0:
                y[1] = 0.0
            n_events += 1
        else:
            t, y = T, sol.y[:, -1]
    return y, n_events


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=20.0, help="model time for our kernel [s]")
    ap.add_argument("--repeats", type=int, default=3, help="alternate runs of each kernel; best wall time")
    ap.add_argument("--classify-seconds", type=float, default=100.0,
                    help="analysis window of the classify run [s of model time] (after a 3 s transient)")
    ap.add_argument("--ivp-horizon", type=float, default=0.5, help="model time for solve_ivp [s]")
    args = ap.parse_args()
    A, f = 0.2, 45.0
    print(f"excitation A = {A} N, f = {f} Hz; rtol = 1e-10 for both")
    summary = []
    # ./capsule classify's path (advance in 1 s chunks, dt_out 1 ms, Poincare section, labels), no fold
    model = Model.build(rtol=1e-10)
    periods = int(round(f * args.classify_seconds))
    best = {"baseline": float("inf"), "today": float("inf")}
    res = {}
    for _ in range(args.repeats):
        for label, adv in (("baseline", baseline_kernel.advance), ("today", analysis.advance)):
            today_advance, analysis.advance = analysis.advance, adv
            try:
                t0 = time.perf_counter()
                res[label] = classify(model, A, f, transient=3.0, periods=periods)
                best[label] = min(best[label], time.perf_counter() - t0)
            finally:
                analysis.advance = today_advance
    T = 3.0 + periods / f
    same = res["baseline"].to_json() == res["today"].to_json()
    rb, rt = T / best["baseline"], T / best["today"]
    print(f"[classify, no fold] {T:g} model-s: today {rt:8.1f} model-s per wall-s, baseline kernel {rb:8.1f}, "
          f"ratio {best['baseline'] / best['today']:5.2f}x; result {'identical' if same else 'DIFFERENT'} "
          f"({res['today'].label}, V_avg {res['today'].v_avg:.6g} m/s)")
    summary.append(("classify", 1e-3, rt, rb, best["baseline"] / best["today"], same))
    for name in ("none", "case3"):
        model = Model.build(fold=load_fold(name), rtol=1e-10)
        simulate(model, A, f, 0.01)                                   # compile / load cache
        baseline_kernel.simulate(model, A, f, 0.01)
        for dt_out in (1e-3, 1e-4):
            best = {"baseline": float("inf"), "today": float("inf")}
            segs = {}
            for _ in range(args.repeats):
                for label, sim in (("baseline", baseline_kernel.simulate), ("today", simulate)):
                    t0 = time.perf_counter()
                    _, segs[label] = sim(model, A, f, args.horizon, dt_out=dt_out)
                    best[label] = min(best[label], time.perf_counter() - t0)
            a, b = segs["baseline"], segs["today"]
            same = (all(np.array_equal(getattr(a, k), getattr(b, k)) for k in Segment.FIELDS)
                    and np.array_equal(a.events, b.events) and np.array_equal(a.poincare, b.poincare))
            rb, rt = args.horizon / best["baseline"], args.horizon / best["today"]
            ratio = best["baseline"] / best["today"]
            print(f"[{name}] dt_out {dt_out:g} s: today {rt:8.1f} model-s per wall-s, baseline kernel {rb:8.1f}, "
                  f"ratio {ratio:5.2f}x; trajectories {'identical' if same else 'DIFFERENT'} "
                  f"({b.steps} steps, {len(b.events)} events in {args.horizon:g} s)")
            summary.append((name, dt_out, rt, rb, ratio, same))
        # accuracy and speed on the short horizon, same start, same tolerance
        Th = args.ivp_horizon
        # reference: Runge-Kutta everywhere (no closed form) at rtol 1e-13
        ref = simulate(Model.build(fold=load_fold(name), rtol=1e-13, closed_form=False), A, f, Th,
                       dt_out=1e-3)[0].x_c
        t0 = time.perf_counter()
        ours = simulate(model, A, f, Th, dt_out=1e-3)[0].x_c
        wall_k = time.perf_counter() - t0
        t0 = time.perf_counter()
        y_ivp, n_ev = ivp_simulate(model, A, f, Th, 1e-10)
        wall_i = time.perf_counter() - t0
        print(f"[{name}] {Th:g} s: kernel {Th / wall_k:8.1f} model-s/wall-s, |x_c - ref| = {abs(ours - ref):.2e} m; "
              f"solve_ivp(RK45, events) {Th / wall_i:8.3f} model-s/wall-s, |x_c - ref| = {abs(y_ivp[0] - ref):.2e} m, "
              f"{n_ev} restarts")
        print(f"[{name}] speed ratio kernel / solve_ivp = {wall_i / wall_k:8.1f}x")
    print("summary (model-s per wall-s; ratio against the baseline kernel in this run):")
    for name, dt_out, rt, rb, ratio, same in summary:
        what = {"none": "no fold", "classify": "classify"}.get(name, "fold " + name)
        print(f"  {what:12s} dt_out {dt_out * 1e3:g} ms: today {rt:8.1f}  "
              f"baseline {rb:8.1f}  ratio {ratio:5.2f}x  {'identical' if same else 'DIFFERENT'}")


if __name__ == "__main__":
    main()
