"""Benchmark: the trial's fold fit (capsule_analysis.fold_table: interpolated table + one least
squares) against the exact fit it replaces (capsule_model.presets.fit_geometry: Eq. 1-14
tabulated, Eq. 15 fitted), on the same drawn folds in the same run; prints the time per fold
of each and their ratio.

    .venv/bin/python bench/fold_fit.py [--exact 2] [--table 200]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from capsule_analysis import fold_table
from capsule_model.params import CapsuleParams, Fold
from capsule_model.presets import fit_geometry


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--exact", type=int, default=2, help="folds fitted exactly (seconds each)")
    p.add_argument("--table", type=int, default=200, help="folds fitted from the table")
    a = p.parse_args()
    folds = fold_table.random_folds(max(a.exact, a.table), seed=5)
    table = fold_table.default_table()
    table.fit(*folds[0])                       # numpy's first-call costs out of the timing
    t0 = time.perf_counter()
    for v in folds[:a.table]:
        table.fit(*v)
    t_table = (time.perf_counter() - t0) / a.table
    times = []
    for h, w, E, Es in folds[:a.exact]:
        t0 = time.perf_counter()
        fit_geometry(Fold(x_b=fold_table.X0, h=h, w=w, E=E), CapsuleParams().replace(E=Es))
        times.append(time.perf_counter() - t0)
    t_exact = float(np.mean(times))
    print(f"fold table: {t_table * 1e3:.3f} ms per fold ({a.table} folds); exact fit_geometry: "
          f"{t_exact:.2f} s per fold ({a.exact} folds); ratio {t_exact / t_table:.0f}x")


if __name__ == "__main__":
    main()
