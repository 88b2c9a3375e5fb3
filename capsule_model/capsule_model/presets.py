"""Named fold presets: the F_b fits of Table 2's cases, stored in config/folds.yaml.

`./capsule fit-folds` regenerates that file from Eq. (1)-(14); `load_fold("case3")` gives the
FoldFit the integrator uses, "paper-fig2" the parameters printed under Fig. 2, "none"/"case1"
no fold. Fold trains are lists of folds, each a preset name moved to a position or a custom
fold given by its geometry (fitted on the fly) or by its F_b parameters.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable

import yaml

from capsule_params import repo_root

from .params import FOLD_CASES, PAPER_FIG2_FIT, CapsuleParams, Fold, FoldFit, ParameterError

FOLD_NAMES = ("none", "case1", "case2", "case3", "case4", "case5", "paper-fig2")




def presets_path() -> Path:
    return repo_root() / "config" / "folds.yaml"


def fit_from_dict(d: dict[str, Any], name: str = "fold") -> FoldFit:
    keys = {"g_b", "l_b", "m_b", "g_l", "beta", "eta"}
    missing = keys - set(d)
    if missing:
        raise ParameterError(f"{name}.{sorted(missing)[0]}", None, "required F_b parameter (Eq. 15)")
    extra = set(d) - keys - {"source", "rms_error", "max_error", "fold", "x_b"}
    if extra:
        raise ParameterError(f"{name}.{sorted(extra)[0]}", d[sorted(extra)[0]],
                             "one of g_b, l_b, m_b, g_l, beta, eta")
    return FoldFit(g_b=d["g_b"], l_b=d["l_b"], m_b=d["m_b"], g_l=d["g_l"], beta=tuple(d["beta"]),
                   eta=tuple(d["eta"]), source=str(d.get("source", name)),
                   rms_error=float(d.get("rms_error", float("nan"))),
                   max_error=float(d.get("max_error", float("nan"))))


def load_presets(path: Path | None = None) -> dict[str, FoldFit]:
    path = path or presets_path()
    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    return {name: fit_from_dict(d, name) for name, d in data.get("folds", {}).items()}


def load_fold(name: str) -> FoldFit | None:
    """A preset by name: none/case1 -> None, case2..case5 (fitted here), paper-fig2."""
    key = str(name).strip().lower()
    if key in ("none", "case1", ""):
        return None
    if key == "paper-fig2":
        return PAPER_FIG2_FIT
    presets = load_presets()
    if key not in presets:
        raise ParameterError("fold", name, f"one of {', '.join(FOLD_NAMES)}")
    return presets[key]


# Capsule parameters that enter the contact model (Eq. 1-14); the stored presets assume Table 1.
CONTACT_FIELDS = ("R", "L", "E", "H", "m_m", "m_c")
_FIT_CACHE: dict[tuple, FoldFit] = {}


def _contact_is_table1(cp: CapsuleParams | None) -> bool:
    ref = CapsuleParams()
    return cp is None or all(getattr(cp, f) == getattr(ref, f) for f in CONTACT_FIELDS)


def fit_geometry(fold: Fold, cp: CapsuleParams | None = None, step: float = 0.05e-3) -> FoldFit:
    """F_b (Eq. 15) fitted to F_x (Eq. 1-14) of a fold for this capsule and substrate (memoised)."""
    cp = cp or CapsuleParams()
    key = (fold, tuple(getattr(cp, f) for f in CONTACT_FIELDS), step)
    if key not in _FIT_CACHE:
        from .contact import fit_fold_force, tabulate_resistance   # scipy: only to fit a fold
        x, fx = tabulate_resistance(fold, cp, step=step)
        _FIT_CACHE[key] = fit_fold_force(
            x, fx, source=f"fitted from x_b={fold.x_b}, h={fold.h}, w={fold.w}, E={fold.E} "
                          f"(substrate E={cp.E}, H={cp.H}, R={cp.R}, L={cp.L})")
    return _FIT_CACHE[key]


def preset_fold(name: str, cp: CapsuleParams | None = None, stiffness_scale: float = 1.0) -> FoldFit | None:
    """A Table-2 preset for this capsule. With Table 1's contact parameters and scale 1 it is the
    stored fit; otherwise the fold is refitted from its geometry (Eq. 1-15) with the capsule's
    parameters and the fold's modulus times `stiffness_scale`, so that a stiffer or softer tissue,
    a heavier or larger capsule really changes the fold force."""
    key = str(name).strip().lower()
    scale = float(stiffness_scale)
    if not (0.0 < scale <= 100.0):
        raise ParameterError("fold_stiffness_scale", stiffness_scale, "(0, 100]")
    if key in ("paper-fig2",) or key not in FOLD_CASES or FOLD_CASES[key] is None:
        return load_fold(key)
    if _contact_is_table1(cp) and scale == 1.0:
        return load_fold(key)
    base = FOLD_CASES[key]
    assert base is not None
    return fit_geometry(Fold(x_b=base.x_b, h=base.h, w=base.w, E=base.E * scale), cp)


def fold_from_spec(spec: Any, cp: CapsuleParams | None = None, stiffness_scale: float = 1.0) -> FoldFit | None:
    """One fold of a train: a preset name; {preset: name, x_b: m} (preset moved so its centre is
    at x_b); {x_b, h, w, E} (fitted from Eq. 1-14); or explicit Eq. 15 parameters. Presets and
    geometries are fitted for `cp` (see preset_fold); `stiffness_scale` multiplies fold moduli."""
    if isinstance(spec, str):
        return preset_fold(spec, cp, stiffness_scale)
    if not isinstance(spec, dict):
        raise ParameterError("fold", spec, "a preset name or a mapping")
    if "preset" in spec:
        base = preset_fold(spec["preset"], cp, stiffness_scale)
        if base is None:
            return None
        if "x_b" in spec:
            case2 = FOLD_CASES["case2"]
            assert case2 is not None
            return base.shifted(float(spec["x_b"]) - case2.x_b)
        return base
    if {"h", "w", "E"} <= set(spec):
        fold = Fold(x_b=spec.get("x_b", 12.66e-3), h=spec["h"], w=spec["w"], E=float(spec["E"]) * stiffness_scale)
        return fit_geometry(fold, cp)
    return fit_from_dict(spec)


def fold_train(specs: Iterable[Any], cp: CapsuleParams | None = None) -> list[FoldFit]:
    out = [fold_from_spec(s, cp) for s in specs]
    return [f for f in out if f is not None]


def regenerate(path: Path | None = None, step: float = 0.02e-3, progress=print) -> dict[str, FoldFit]:
    """Recompute F_x for Table 2's cases 2-5 and write their F_b fits to config/folds.yaml."""
    from .contact import fit_fold_force, tabulate_resistance
    cp = CapsuleParams()
    fits = {}
    for name in ("case2", "case3", "case4", "case5"):
        fold = FOLD_CASES[name]
        assert fold is not None
        x, fx = tabulate_resistance(fold, cp, step=step)
        fits[name] = fit_fold_force(x, fx, source=f"Eq. 1-14 tabulated every {step*1e3:g} mm, "
                                    f"fitted to Eq. 15 ({name}: h={fold.h*1e3:g} mm, w={fold.w*1e3:g} mm, "
                                    f"E={fold.E/1e3:g} kPa; substrate E={cp.E/1e3:g} kPa)")
        f = fits[name]
        progress(f"{name}: g_b={f.g_b*1e3:.3f} mm l_b={f.l_b*1e3:.3f} mm m_b={f.m_b*1e3:.3f} mm "
                 f"g_l={f.g_l*1e3:.3f} mm peak={-min(fx)*1e3:.2f} mN rms={f.rms_error*1e3:.3f} mN "
                 f"max={f.max_error*1e3:.3f} mN")
    doc = {"generated_by": "./capsule fit-folds", "units": "SI (m, N/m, N/m^2, N/m^3)",
           "folds": {n: f.to_dict() for n, f in fits.items()}}
    path = path or presets_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fh.write("# F_b (Eq. 15) fits of Table 2's folds, from Eq. (1)-(14). Regenerate: ./capsule fit-folds\n")
        yaml.safe_dump(doc, fh, sort_keys=False)
    return fits
