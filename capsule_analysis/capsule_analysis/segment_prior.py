"""Priors over intestine segments for the virtual trial (config/priors/segment-*.yaml): what a
segment of N folds draws, per segment and per fold, and the one rule that turns a segment's
seed into its segment.

| key | level | meaning | unit |
| --- | --- | --- | --- |
| mu_factor | segment | multiplies Table 1's friction coefficient mu | - |
| substrate_E_factor | segment | multiplies Table 1's substrate modulus E | - |
| x_c0, v_c0, x_r0, v_r0 | segment | the capsule's initial state | m, m/s |
| phase0 | segment | the coil driver's drive phase at t = 0 | rad |
| first_x_b | segment | centre of the first fold | m |
| spacing | fold | centre to centre from the previous fold (drawn for the first too, unused) | m |
| h, w, E | fold | the fold's height, half-width, Young's modulus (Eq. 1, 9) | m, m, Pa |

Distributions as in prior.py (a number, fixed, uniform, normal with clip). Segment `seed` is
drawn from numpy default_rng(seed): the segment keys in the order above, then for each fold
the fold keys in the order above, every key drawn whether fixed or not, so a segment is the
same whatever the strategy, the executor or the other keys' widths. Population seed S gives
segment i the seed S * SEED_STRIDE + i (a listed failure re-runs from that one number).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .prior import Dist, _support, parse_dist, read_prior_file
from .sweeps import SweepInputError

SEGMENT_KEYS = ("mu_factor", "substrate_E_factor", "x_c0", "v_c0", "x_r0", "v_r0", "phase0", "first_x_b")
FOLD_KEYS = ("spacing", "h", "w", "E")
SEGMENT_NOMINAL = {"mu_factor": 1.0, "substrate_E_factor": 1.0, "x_c0": 0.0, "v_c0": 0.0, "x_r0": 0.0,
                   "v_r0": 0.0, "phase0": 0.0, "first_x_b": 12.66e-3}
# Table 2's case 2 (the paper's default fold) where a prior gives no fold key
FOLD_NOMINAL = {"spacing": 0.032, "h": 1.6e-3, "w": 1.665e-3, "E": 10e3}
SEED_STRIDE = 1_000_000   # segments per population seed (population size is capped at this)
# physical ranges the drawn values must stay in (beyond: a unit mistake); Fold() checks again
RANGES = {"h": (0.0, 0.02), "w": (1e-5, 0.05), "E": (1.0, 1e8), "spacing": (1e-3, 1.0),
          "first_x_b": (-1.0, 1.0), "phase0": (0.0, 2 * math.pi)}


@dataclass(frozen=True)
class FoldDraw:
    x_b: float
    h: float
    w: float
    E: float


@dataclass(frozen=True)
class Segment:
    seed: int
    mu_factor: float
    substrate_E_factor: float
    x_c0: float
    v_c0: float
    x_r0: float
    v_r0: float
    phase0: float
    folds: tuple[FoldDraw, ...] = field(default_factory=tuple)


@dataclass(frozen=True)
class SegmentPrior:
    name: str
    source: str
    segment: dict[str, Dist]
    fold: dict[str, Dist]

    def draw(self, seed: int, n_folds: int) -> Segment:
        rng = np.random.default_rng(int(seed))
        s = {k: self.segment[k].draw(rng) for k in SEGMENT_KEYS}
        folds = []
        x_b = s["first_x_b"]
        for j in range(n_folds):
            d = {k: self.fold[k].draw(rng) for k in FOLD_KEYS}
            if j > 0:
                x_b += d["spacing"]
            folds.append(FoldDraw(x_b, d["h"], d["w"], d["E"]))
        return Segment(int(seed), s["mu_factor"], s["substrate_E_factor"], s["x_c0"], s["v_c0"], s["x_r0"],
                       s["v_r0"], s["phase0"], tuple(folds))

    @property
    def zero_width(self) -> bool:
        return all(d.zero_width for d in (*self.segment.values(), *self.fold.values()))

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "source": self.source,
                "segment": {k: self.segment[k].to_json() for k in SEGMENT_KEYS},
                "fold": {k: self.fold[k].to_json() for k in FOLD_KEYS}}


def segment_seed(population_seed: int, i: int) -> int:
    return int(population_seed) * SEED_STRIDE + int(i)


def load_segment_prior(path: str | Path) -> SegmentPrior:
    """A segment prior file (or a name under config/priors/), or SweepInputError naming what is wrong."""
    p, data = read_prior_file(path)
    if not isinstance(data, dict) or not all(isinstance(data.get(k, {}) or {}, dict) for k in ("segment", "fold")):
        raise SweepInputError(f"--prior {str(path)!r}: expected a mapping with 'segment: {{key: distribution}}' "
                              f"and 'fold: {{key: distribution}}' (a segment prior, see config/priors/segment-default.yaml)")
    if "parameters" in data and "segment" not in data and "fold" not in data:
        raise SweepInputError(f"--prior {str(path)!r}: a single-fold prior (parameters:); the trial needs a segment "
                              f"prior with 'segment:' and 'fold:' (e.g. config/priors/segment-default.yaml)")
    out: dict[str, dict[str, Dist]] = {}
    for level, keys, nominal in (("segment", SEGMENT_KEYS, SEGMENT_NOMINAL), ("fold", FOLD_KEYS, FOLD_NOMINAL)):
        given = data.get(level) or {}
        unknown = sorted(set(given) - set(keys))
        if unknown:
            raise SweepInputError(f"--prior {str(path)!r}: unknown {level} key {unknown[0]!r} (known: {', '.join(keys)})")
        dists = {}
        for k in keys:
            d = parse_dist(k, given[k], f"--prior {p.name}: {level}") if k in given else Dist("fixed", nominal[k])
            if k in RANGES:
                lo, hi = _support(d)
                if lo < RANGES[k][0] or hi > RANGES[k][1]:
                    raise SweepInputError(f"--prior {p.name}: {level}: {k}: values from {lo:g} to {hi:g}; must stay "
                                          f"within [{RANGES[k][0]:g}, {RANGES[k][1]:g}] (SI units; normal needs clip)")
            dists[k] = d
        out[level] = dists
    return SegmentPrior(str(data.get("name", p.stem)), str(data.get("source", "")).strip(), out["segment"], out["fold"])
