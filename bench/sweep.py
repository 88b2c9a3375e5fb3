"""Benchmark: the 35 Hz, 211-amplitude (10-220 mN), both-direction bifurcation diagram (no fold).

Prints the wall time per worker count and the speed-up against 1 worker measured in the same
run (goal of issue 5: 30 s or less on 2 cores). Optionally on a Dask LocalCluster too.

    .venv/bin/python bench/sweep.py [--workers 1,2] [--dask] [--amplitude 10mN:220mN:1mN]
"""
from __future__ import annotations

import argparse
import tempfile
import time

from capsule_analysis import bifurcation
from capsule_analysis.executor import open_executor, run_sweep
from capsule_analysis.sweeps import PointSettings, ResultWriter, parse_range
from capsule_model import Model


def one(amps, executor_kw) -> tuple[float, int]:
    model = Model.build()
    tasks = bifurcation.plan(model, amps, 35.0, True, PointSettings())
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        with open_executor(**executor_kw) as ex:
            w = ResultWriter(d, "bench", {})
            run_sweep(tasks, ex, w, progress=False)
            w.close(True, bifurcation.assign_attractors(w.results))
        return time.perf_counter() - t, len(w.results)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--workers", default="1,2")
    p.add_argument("--amplitude", default="10mN:220mN:1mN")
    p.add_argument("--dask", action="store_true", help="also on a 2-worker Dask LocalCluster")
    a = p.parse_args()
    amps = parse_range(a.amplitude)
    print(f"35 Hz, {len(amps)} amplitudes, from rest + forward + backward sweeps, no fold")
    base = None
    for n in [int(x) for x in a.workers.split(",")]:
        wall, pts = one(amps, {"workers": n})
        ratio = f"  speed-up vs 1 worker: {base / wall:.2f}x" if base else ""
        print(f"local pool, {n} worker(s): {wall:6.1f} s for {pts} points ({wall / pts * 1e3:.0f} ms/point){ratio}")
        if n == 1:
            base = wall
    if a.dask:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as c, Client(c) as cl:
            wall, pts = one(amps, {"client": cl})
        print(f"Dask LocalCluster, 2 workers: {wall:6.1f} s for {pts} points"
              + (f"  speed-up vs 1 worker: {base / wall:.2f}x" if base else ""))


if __name__ == "__main__":
    main()
