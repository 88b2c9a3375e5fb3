"""Fold geometry for drawing: the simulator's fold specs -> shapes along the intestine.

The same specs the simulator accepts (capsule_sim's `fold` / `folds` parameters): a preset
name (case1..case5, paper-fig2), `preset@x_b` (moved so its centre is at x_b), a custom
geometry `x_b=..,h=..,w=..,E=..`, or a YAML file with `folds: [...]` (entries as above, or
mappings {preset, x_b} / {x_b, h, w, E} / explicit Eq. 15 parameters) or with
`capsule_sim: ros__parameters: {fold, folds}`.

A fold known by its geometry is drawn from Eq. (1), f(x) = h cos(pi (x - x_b) / (2 w)) on
|x - x_b| <= w. A fold known only by its F_b fit (paper-fig2, explicit Eq. 15 parameters) has
no profile: it is drawn as a band over the x the capsule's shell overlaps while in contact,
[g_b + R, g_l + m_b - L - R], marked as such.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import yaml

from capsule_model.params import FOLD_CASES, PAPER_FIG2_FIT, CapsuleParams, FoldFit
from capsule_model.presets import fit_from_dict, repo_root


class FoldSpecError(ValueError):
    """A fold spec the view cannot draw (message names the spec)."""


@dataclass(frozen=True)
class FoldShape:
    """One fold to draw. `h`/`w` are None for a fold known only by its F_b fit; then
    [lo, hi] is the band it occupies."""

    label: str
    x_b: float
    h: float | None
    w: float | None
    lo: float
    hi: float

    @property
    def exact(self) -> bool:
        return self.h is not None

    def profile(self, x: np.ndarray) -> np.ndarray:
        """Eq. (1) height [m] at x (zero off the fold; zero everywhere for a fit-only fold)."""
        x = np.asarray(x, dtype=float)
        if not self.exact or self.h == 0.0:
            return np.zeros_like(x)
        u = x - self.x_b
        return np.where(np.abs(u) <= self.w, self.h * np.cos(u / (2.0 * self.w) * math.pi), 0.0)


def _geometric(label: str, x_b: float, h: float, w: float) -> FoldShape:
    return FoldShape(label=label, x_b=float(x_b), h=float(h), w=float(w),
                     lo=float(x_b) - float(w), hi=float(x_b) + float(w))


def _fit_only(label: str, fit: FoldFit, cp: CapsuleParams) -> FoldShape:
    lo = fit.g_b + cp.R
    hi = max(fit.g_l + fit.m_b - cp.L - cp.R, lo + 2e-3)   # at least 2 mm, to be seen
    return FoldShape(label=label, x_b=0.5 * (lo + hi), h=None, w=None, lo=lo, hi=hi)


def _preset(name: str, x_b: float | None, cp: CapsuleParams) -> list[FoldShape]:
    key = str(name).strip().lower()
    if key in ("", "none", "case1"):
        return []
    if key == "paper-fig2":
        fit = PAPER_FIG2_FIT if x_b is None else PAPER_FIG2_FIT.shifted(x_b - FOLD_CASES["case2"].x_b)
        return [_fit_only(key if x_b is None else f"{key}@{x_b:g}", fit, cp)]
    if key not in FOLD_CASES:
        raise FoldSpecError(f"unknown fold preset {name!r} (case1..case5, paper-fig2, none)")
    g = FOLD_CASES[key]
    return [_geometric(key if x_b is None else f"{key}@{x_b:g}", g.x_b if x_b is None else x_b, g.h, g.w)]


def _entry(spec: Any, cp: CapsuleParams, base: Path | None) -> list[FoldShape]:
    if isinstance(spec, dict):
        if "preset" in spec:
            return _preset(spec["preset"], float(spec["x_b"]) if "x_b" in spec else None, cp)
        if {"h", "w"} <= set(spec):
            x_b = float(spec.get("x_b", FOLD_CASES["case2"].x_b))
            return [_geometric(f"fold x_b={x_b:g}", x_b, spec["h"], spec["w"])]
        try:
            return [_fit_only("F_b fit", fit_from_dict(spec), cp)]
        except Exception as exc:  # ParameterError and friends: say which spec
            raise FoldSpecError(f"fold spec {spec!r}: {exc}") from None
    if not isinstance(spec, str):
        raise FoldSpecError(f"fold spec {spec!r}: expected a name, a mapping or a YAML file")
    s = spec.strip()
    if s.endswith((".yaml", ".yml")):
        return load_file(s, cp, base)
    if "=" in s:
        d: dict[str, float] = {}
        for part in s.split(","):
            k, _, v = part.partition("=")
            try:
                d[k.strip()] = float(v)
            except ValueError:
                raise FoldSpecError(f"fold spec {spec!r}: {k.strip()} is not a number") from None
        return _entry(d, cp, base)
    if "@" in s:
        name, _, x = s.partition("@")
        try:
            return _preset(name, float(x), cp)
        except ValueError:
            raise FoldSpecError(f"fold spec {spec!r}: preset@x_b with x_b a number [m]") from None
    return _preset(s, None, cp)


def load_file(path: str, cp: CapsuleParams | None = None, base: Path | None = None) -> list[FoldShape]:
    cp = cp or CapsuleParams()
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        p = (base or repo_root()) / p
    try:
        data = yaml.safe_load(p.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise FoldSpecError(f"fold file {path}: not readable YAML ({exc.__class__.__name__})") from None
    if isinstance(data, dict) and isinstance(data.get("folds"), list):
        return shapes(data["folds"], cp)
    params = sim_parameters(data)
    if params is not None:
        return from_parameters(params, cp)
    raise FoldSpecError(f"fold file {path}: expected `folds: [...]` or capsule_sim ros__parameters")


def shapes(specs: Iterable[Any], cp: CapsuleParams | None = None) -> list[FoldShape]:
    """Every fold of `specs` (each a spec as in the module doc), sorted along x."""
    cp = cp or CapsuleParams()
    out: list[FoldShape] = []
    for s in specs:
        out += _entry(s, cp, None)
    return sorted(out, key=lambda f: f.lo)


def sim_parameters(data: Any) -> dict | None:
    """The capsule_sim node's ros__parameters in a parameter YAML ({'/capsule_sim': {...}} or
    {'capsule_sim': {...}}), or None."""
    if not isinstance(data, dict):
        return None
    for key in ("/capsule_sim", "capsule_sim"):
        node = data.get(key)
        if isinstance(node, dict) and isinstance(node.get("ros__parameters"), dict):
            return node["ros__parameters"]
    return None


def capsule_params(params: dict) -> CapsuleParams:
    """Table 1 values from flat simulator parameters (`capsule.R`, ...), defaults elsewhere."""
    vals = {}
    for k, v in params.items():
        if k.startswith("capsule.") and isinstance(v, (int, float)):
            vals[k.split(".", 1)[1]] = float(v)
    try:
        return CapsuleParams.from_mapping(vals)
    except Exception:
        return CapsuleParams()


def from_parameters(params: dict, cp: CapsuleParams | None = None) -> list[FoldShape]:
    """Folds from the simulator's parameters `fold` (one spec) and `folds` (list of specs)."""
    cp = cp or capsule_params(params)
    specs: list[Any] = []
    fold = params.get("fold", "none")
    if isinstance(fold, str) and fold.strip():
        specs.append(fold)
    for e in params.get("folds", []) or []:
        if isinstance(e, str) and e.strip():
            specs.append(e)
    return shapes(specs, cp)


def from_bag_metadata(metadata: dict[str, dict[str, str]]) -> tuple[list[FoldShape], CapsuleParams] | None:
    """Folds and capsule parameters from a bag's `capsule_parameters` record (the recorder
    stores each node's parameters as YAML under the node's name), or None without one."""
    rec = metadata.get("capsule_parameters") or {}
    for key, text in rec.items():
        if not key.rstrip("/").endswith("capsule_sim"):
            continue
        try:
            params = sim_parameters(yaml.safe_load(text))
        except yaml.YAMLError:
            continue
        if params is not None:
            cp = capsule_params(params)
            return from_parameters(params, cp), cp
    return None
