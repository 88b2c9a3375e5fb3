"""Priors over what a patient's intestine and a run's start leave uncertain (config/priors/*.yaml).

A prior gives a distribution to each of these quantities (a missing one is fixed at its
nominal value):

| key | meaning | unit |
| --- | --- | --- |
| mu_factor | multiplies Table 1's friction coefficient mu | - |
| substrate_E_factor | multiplies Table 1's substrate modulus E | - |
| fold_E_factor, fold_h_factor, fold_w_factor | multiply the fold's modulus E, height h, half-width w (Table 2) | - |
| fold_dx | moves the fold along the intestine | m |
| x_c0, v_c0, x_r0, v_r0 | the capsule's initial state | m, m/s |
| phase0 | the drive phase at the start (open loop; a --phase axis overrides it) | rad |

Distributions: a number (fixed), `{fixed: v}`, `{uniform: [low, high]}`, `{normal: [mean, sd]}`
with an optional `clip: [low, high]`. Draw i of seed s comes from its own generator
(numpy default_rng([s, i])), every key drawn in the order above whether fixed or not: the same
(seed, i) gives the same intestine whatever the excitation, the other keys or the executor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .sweeps import SweepInputError

KEYS = ("mu_factor", "substrate_E_factor", "fold_E_factor", "fold_h_factor", "fold_w_factor", "fold_dx",
        "x_c0", "v_c0", "x_r0", "v_r0", "phase0")
NOMINAL = {"mu_factor": 1.0, "substrate_E_factor": 1.0, "fold_E_factor": 1.0, "fold_h_factor": 1.0,
           "fold_w_factor": 1.0, "fold_dx": 0.0, "x_c0": 0.0, "v_c0": 0.0, "x_r0": 0.0, "v_r0": 0.0,
           "phase0": 0.0}
# keys that change the fold force F_b: a draw that moves one of them needs a refit (Eq. 1-15)
REFIT_KEYS = ("substrate_E_factor", "fold_E_factor", "fold_h_factor", "fold_w_factor")
FACTOR_RANGE = (0.05, 20.0)     # a factor outside this is a unit mistake, not a patient


@dataclass(frozen=True)
class Dist:
    kind: str                                  # fixed | uniform | normal
    a: float                                   # value, low or mean
    b: float = 0.0                             # high or sd
    clip: tuple[float, float] | None = None

    def draw(self, rng: np.random.Generator) -> float:
        u = rng.random()                       # one number per key always: draws stay aligned
        if self.kind == "fixed":
            return self.a
        if self.kind == "uniform":
            return self.a + (self.b - self.a) * u
        from statistics import NormalDist
        v = NormalDist(self.a, self.b).inv_cdf(min(max(u, 1e-12), 1 - 1e-12)) if self.b > 0 else self.a
        return float(np.clip(v, *self.clip)) if self.clip else v

    @property
    def zero_width(self) -> bool:
        return self.kind == "fixed" or (self.kind == "uniform" and self.a == self.b) or \
            (self.kind == "normal" and self.b == 0)

    def to_json(self) -> Any:
        if self.kind == "fixed":
            return self.a
        d: dict[str, Any] = {self.kind: [self.a, self.b]}
        if self.clip:
            d["clip"] = list(self.clip)
        return d


@dataclass(frozen=True)
class Prior:
    name: str
    source: str
    dists: dict[str, Dist]

    def draw(self, seed: int, i: int) -> dict[str, float]:
        rng = np.random.default_rng([int(seed), int(i)])
        return {k: self.dists[k].draw(rng) for k in KEYS}

    def varies(self, key: str) -> bool:
        return not self.dists[key].zero_width

    @property
    def needs_refit(self) -> bool:
        return any(self.varies(k) for k in REFIT_KEYS)

    @property
    def zero_width(self) -> bool:
        return not any(self.varies(k) for k in KEYS)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "source": self.source,
                "parameters": {k: self.dists[k].to_json() for k in KEYS if self.dists[k] != Dist("fixed", NOMINAL[k])}}


def _num(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise SweepInputError(f"{where}: {v!r} is not a finite number")
    return float(v)


def _pair(where: str, v: Any) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise SweepInputError(f"{where}: expected [a, b], got {v!r}")
    return _num(where, v[0]), _num(where, v[1])


def parse_dist(key: str, spec: Any, where: str) -> Dist:
    w = f"{where}: {key}"
    if not isinstance(spec, dict):
        return Dist("fixed", _num(w, spec))
    kinds = [k for k in ("fixed", "uniform", "normal") if k in spec]
    extra = set(spec) - {"fixed", "uniform", "normal", "clip"}
    if len(kinds) != 1 or extra:
        raise SweepInputError(f"{w}: expected one of fixed: V, uniform: [low, high], normal: [mean, sd] "
                              f"(+ clip: [low, high]), got {spec!r}")
    kind = kinds[0]
    if kind == "fixed":
        d = Dist("fixed", _num(w, spec["fixed"]))
    else:
        a, b = _pair(f"{w}.{kind}", spec[kind])
        if kind == "uniform" and b < a:
            raise SweepInputError(f"{w}.uniform: high {b:g} < low {a:g}")
        if kind == "normal" and b < 0:
            raise SweepInputError(f"{w}.normal: sd {b:g} < 0")
        clip = _pair(f"{w}.clip", spec["clip"]) if "clip" in spec else None
        if clip and clip[1] < clip[0]:
            raise SweepInputError(f"{w}.clip: high {clip[1]:g} < low {clip[0]:g}")
        d = Dist(kind, a, b, clip)
    if key.endswith("_factor"):
        lo, hi = _support(d)
        if lo < FACTOR_RANGE[0] or hi > FACTOR_RANGE[1]:
            raise SweepInputError(f"{w}: values from {lo:g} to {hi:g}; a factor must stay within "
                                  f"[{FACTOR_RANGE[0]:g}, {FACTOR_RANGE[1]:g}] (normal needs clip)")
    return d


def _support(d: Dist) -> tuple[float, float]:
    if d.kind == "fixed":
        return d.a, d.a
    if d.kind == "uniform":
        return d.a, d.b
    if d.b == 0:
        return d.a, d.a
    return d.clip if d.clip else (-math.inf, math.inf)


def priors_dir() -> Path:
    from capsule_model.presets import repo_root
    return repo_root() / "config" / "priors"


def read_prior_file(path: str | Path) -> tuple[Path, Any]:
    """The file `path` names (a name under config/priors/ works too: 'default') and its YAML,
    or SweepInputError saying why not: the one reading of the fold and the segment priors."""
    p = Path(path)
    if not p.exists() and not p.is_absolute():
        for cand in (priors_dir() / p, priors_dir() / f"{p}.yaml"):
            if cand.exists():
                p = cand
                break
    try:
        return p, yaml.safe_load(p.read_text())
    except OSError as exc:
        raise SweepInputError(f"--prior {str(path)!r}: cannot read it ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise SweepInputError(f"--prior {str(path)!r}: not valid YAML ({str(exc).splitlines()[0]})") from None


def load_prior(path: str | Path) -> Prior:
    """A prior file (a name under config/priors/ works too: 'default'), or SweepInputError."""
    p, data = read_prior_file(path)
    if not isinstance(data, dict) or not isinstance(data.get("parameters", {}), dict):
        raise SweepInputError(f"--prior {str(path)!r}: expected a mapping with 'parameters: {{key: distribution}}'")
    params = data.get("parameters") or {}
    unknown = sorted(set(params) - set(KEYS))
    if unknown:
        raise SweepInputError(f"--prior {str(path)!r}: unknown key {unknown[0]!r} (known: {', '.join(KEYS)})")
    dists = {k: parse_dist(k, params[k], f"--prior {p.name}") if k in params else Dist("fixed", NOMINAL[k])
             for k in KEYS}
    return Prior(str(data.get("name", p.stem)), str(data.get("source", "")).strip(), dists)
