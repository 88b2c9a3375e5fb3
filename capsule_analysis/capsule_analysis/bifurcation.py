"""Bifurcation diagrams in A at fixed f (paper Figs. 3, 6-8): plan, run, attractors, files.

Every amplitude is first run from rest (the paper's zero initial conditions); with
`both_directions` a forward sweep (A increasing) and a backward sweep (A decreasing) carry the
last state on to the next amplitude, which finds the coexisting attractors that rest does not
reach. Chains may be split into pieces of `chain_length` amplitudes (each restarting from rest)
so that more workers can share a long sweep; the default keeps one chain per direction. The
results do not depend on the executor or on the number of workers.
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np

from capsule_model.dynamics import Model
from .sweeps import PointResult, PointSettings, Task, chain_chunks

# Poincare values closer than this [m/s] are the same point of an orbit.
SAME_POINT_TOL = 1e-4


def plan(model: Model, amplitudes: np.ndarray, frequency: float, both_directions: bool = False,
         settings: PointSettings | None = None, chain_length: int = 0, rest_batch: int = 4) -> list[Task]:
    """The tasks of a bifurcation sweep; long chains first so that they start first."""
    settings = settings or PointSettings()
    amps = [float(a) for a in amplitudes]
    n = len(amps)
    tasks: list[Task] = []
    if both_directions and n > 1:
        for name, order in (("forward", amps), ("backward", amps[::-1])):
            for a, b in chain_chunks(n, chain_length):
                if b - a > 1:
                    tasks.append(Task(model, name, order[a:b], [frequency] * (b - a), True, settings,
                                      skip_first=True))
    for i in range(0, n, rest_batch):
        chunk = amps[i:i + rest_batch]
        tasks.append(Task(model, "rest", chunk, [frequency] * len(chunk), False, settings))
    return tasks


def same_attractor(a: PointResult, b: PointResult) -> bool:
    if a.label != b.label or a.motion != b.motion:
        return False
    if a.period is None:
        # irregular: the same chaotic attractor if the velocity statistics agree
        return abs(a.v_avg - b.v_avg) <= 0.2 * max(abs(a.v_avg), abs(b.v_avg), 1e-4)
    pa = np.sort(a.poincare_v_r[-a.period:])
    pb = np.sort(b.poincare_v_r[-b.period:])
    return len(pa) == len(pb) and bool(np.all(np.abs(pa - pb) < SAME_POINT_TOL))


def assign_attractors(results: list[PointResult]) -> dict[int, int]:
    """id(result) -> attractor index at its amplitude: 0 the one reached from rest, 1, 2, ... the
    other distinct ones, in the order rest, forward, backward."""
    order = {"rest": 0, "forward": 1, "backward": 2}
    groups: dict[tuple, list[PointResult]] = defaultdict(list)
    for r in results:
        groups[(round(r.frequency, 9), round(r.amplitude, 12))].append(r)
    out: dict[int, int] = {}
    for rs in groups.values():
        reps: list[PointResult] = []
        for r in sorted(rs, key=lambda r: order.get(r.sweep, 3)):
            for k, rep in enumerate(reps):
                if same_attractor(r, rep):
                    out[id(r)] = k
                    break
            else:
                reps.append(r)
                out[id(r)] = len(reps) - 1
    return out
