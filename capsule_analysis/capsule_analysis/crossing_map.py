"""Crossing maps (paper Fig. 12a): crossed or not, from rest, over an (A, f) grid, with a fold.

Each grid point is `sweeps.settle` from rest: the capsule is followed until it is beyond the
fold moving on, held by it, or moving away from it; `crossed` is whether x_c ever passed the
fold's far end (a capsule that crosses during the transient and is then held on the far side
by its backward steady motion counts as crossed, as in the paper's Fig. 3 for A > 211 mN).
The controller's crossing maps are these files.
"""
from __future__ import annotations

import numpy as np

from capsule_model.dynamics import Model
from .sweeps import PointSettings, SweepInputError, Task


def plan(model: Model, amplitudes: np.ndarray, frequencies: np.ndarray,
         settings: PointSettings | None = None, batch: int = 4) -> list[Task]:
    if model.fold.breaks.shape[0] < 2:
        raise SweepInputError("crossing-map needs a fold (--fold case2..case5 or paper-fig2)")
    settings = settings or PointSettings()
    pts = [(float(a), float(f)) for f in frequencies for a in amplitudes]
    tasks = []
    for i in range(0, len(pts), batch):
        chunk = pts[i:i + batch]
        tasks.append(Task(model, "rest", [a for a, _ in chunk], [f for _, f in chunk], False, settings))
    return tasks


def grid(results, amplitudes: np.ndarray, frequencies: np.ndarray) -> dict[str, np.ndarray]:
    """Results on the (f, A) grid: crossed (1, 0, -1 missing), v_avg, motion index."""
    from .sweeps import MOTIONS

    ia = {round(float(a), 12): i for i, a in enumerate(amplitudes)}
    jf = {round(float(f), 9): j for j, f in enumerate(frequencies)}
    crossed = np.full((len(frequencies), len(amplitudes)), -1, dtype=np.int8)
    v_avg = np.full(crossed.shape, np.nan)
    motion = np.full(crossed.shape, -1, dtype=np.int8)
    t_cross = np.full(crossed.shape, np.nan)
    for r in results:
        j, i = jf.get(round(r.frequency, 9)), ia.get(round(r.amplitude, 12))
        if i is None or j is None or r.label == "error":
            continue          # an integration failure is no answer: left missing (-1, white)
        crossed[j, i] = int(bool(r.crossed))
        v_avg[j, i] = r.v_avg
        motion[j, i] = MOTIONS.index(r.motion)
        t_cross[j, i] = np.nan if r.crossing_time is None else r.crossing_time
    return {"amplitude": np.asarray(amplitudes), "frequency": np.asarray(frequencies), "crossed": crossed,
            "v_avg": v_avg, "motion": motion, "crossing_time": t_cross}
