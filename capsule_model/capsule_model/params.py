"""Parameters of the capsule-intestine model (paper Tables 1-2), in SI units, with validation.

Every value the model uses is defined here once, with its allowed range. Anything built from
user input (YAML files, ROS parameters, CLI flags) goes through `validate_*` so that a bad
value raises capsule_params' `ParameterError` naming the parameter, the value and the allowed
range (re-exported here).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from functools import lru_cache
from typing import Any, Mapping

from capsule_params import ParameterError, Spec, check

GRAVITY = 9.81  # [m/s^2]; the paper's g = 9810 mm/s^2


def _check(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
           unit: str = "") -> float:
    """Return value as float if lo <= value <= hi (lo < value if lo_open), else ParameterError."""
    return check(_spec(lo, hi, lo_open, unit), name, value)


@lru_cache(maxsize=256)
def _spec(lo: float, hi: float, lo_open: bool, unit: str) -> Spec:
    # one Spec per range, made once: the checks run at every advance() call
    return Spec(0.0, lo, hi, unit, lo_open=lo_open)


# name -> Spec: the Table 1 default, and physical plausibility bounds wide enough for any capsule
# of this kind, narrow enough to catch unit mistakes (mm for m, g for kg).
CAPSULE_PARAMETERS: dict[str, Spec] = {
    "R": Spec(5.50e-3, 1e-4, 0.05, "m", "capsule radius", lo_open=True),
    "L": Spec(15e-3, 0.0, 0.2, "m", "capsule cylinder length"),
    "c": Spec(0.0156, 0.0, 10.0, "N s/m", "damping of the primary spring"),
    "g1": Spec(1.6e-3, 0.0, 0.05, "m", "front gap to spring k1"),
    "g2": Spec(0.0, 0.0, 0.05, "m", "back gap to spring k2"),
    "k": Spec(62.0, 0.0, 1e6, "N/m", "primary spring stiffness", lo_open=True),
    "k1": Spec(27900.0, 0.0, 1e8, "N/m", "front impact spring stiffness"),
    "k2": Spec(53500.0, 0.0, 1e8, "N/m", "back impact spring stiffness"),
    "m_m": Spec(1.8e-3, 1e-6, 1.0, "kg", "magnet (inner) mass", lo_open=True),
    "m_c": Spec(1.67e-3, 1e-6, 1.0, "kg", "capsule shell mass", lo_open=True),
    "E": Spec(10e3, 0.0, 1e8, "Pa", "Young's modulus of the intestine substrate", lo_open=True),
    "mu": Spec(0.2293, 0.0, 5.0, "", "Coulomb friction coefficient"),
    "H": Spec(0.69e-3, 0.0, 0.05, "m", "thickness of the intestine wall", lo_open=True),
}


@dataclass(frozen=True)
class CapsuleParams:
    """Table 1 of the paper, SI units. G = (m_m + m_c) g is derived."""

    # defaults, ranges and units: CAPSULE_PARAMETERS above (written once)
    R: float = CAPSULE_PARAMETERS["R"].default
    L: float = CAPSULE_PARAMETERS["L"].default
    c: float = CAPSULE_PARAMETERS["c"].default
    g1: float = CAPSULE_PARAMETERS["g1"].default
    g2: float = CAPSULE_PARAMETERS["g2"].default
    k: float = CAPSULE_PARAMETERS["k"].default
    k1: float = CAPSULE_PARAMETERS["k1"].default
    k2: float = CAPSULE_PARAMETERS["k2"].default
    m_m: float = CAPSULE_PARAMETERS["m_m"].default
    m_c: float = CAPSULE_PARAMETERS["m_c"].default
    E: float = CAPSULE_PARAMETERS["E"].default
    mu: float = CAPSULE_PARAMETERS["mu"].default
    H: float = CAPSULE_PARAMETERS["H"].default

    @property
    def G(self) -> float:
        """Weight of capsule and magnet [N], the normal load of the friction."""
        return (self.m_m + self.m_c) * GRAVITY

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, check(CAPSULE_PARAMETERS[f.name], f.name, getattr(self, f.name)))

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "CapsuleParams":
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ParameterError(sorted(unknown)[0], data[sorted(unknown)[0]],
                                 f"one of {', '.join(f.name for f in fields(cls))}")
        return cls(**dict(data))

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    def replace(self, **changes: float) -> "CapsuleParams":
        return replace(self, **changes)


@dataclass(frozen=True)
class Fold:
    """A circular fold (Eq. 1): centre x_b, height h, half-width w, Young's modulus E."""

    x_b: float = 12.66e-3
    h: float = 1.6e-3
    w: float = 1.665e-3
    E: float = 10e3

    def __post_init__(self) -> None:
        object.__setattr__(self, "x_b", _check("fold.x_b", self.x_b, -100.0, 100.0, unit="m"))
        object.__setattr__(self, "h", _check("fold.h", self.h, 0.0, 0.02, unit="m"))
        object.__setattr__(self, "w", _check("fold.w", self.w, 0.0, 0.05, lo_open=True, unit="m"))
        object.__setattr__(self, "E", _check("fold.E", self.E, 0.0, 1e8, lo_open=True, unit="Pa"))


# Table 2 of the paper. Case 1 is the flat substrate (no fold).
FOLD_CASES: dict[str, Fold | None] = {
    "case1": None,
    "case2": Fold(x_b=12.66e-3, h=1.6e-3, w=1.665e-3, E=10e3),
    "case3": Fold(x_b=12.66e-3, h=1.6e-3, w=1.665e-3, E=25e3),
    "case4": Fold(x_b=12.66e-3, h=2.347e-3, w=1.545e-3, E=10e3),
    "case5": Fold(x_b=12.66e-3, h=2.347e-3, w=1.545e-3, E=25e3),
}


@dataclass(frozen=True)
class FoldFit:
    """Parameters of the piecewise-cubic fold force F_b (Eq. 15), SI units.

    g_b: contact begins; g_b + l_b: switch from F_b1 to F_b2; g_b + m_b: head on top;
    g_l: tail starts down; g_l + m_b: contact ends. beta, eta: cubic coefficients
    [N/m, N/m^2, N/m^3]. `source` says where the numbers come from.
    """

    g_b: float
    l_b: float
    m_b: float
    g_l: float
    beta: tuple[float, float, float]
    eta: tuple[float, float, float]
    source: str = ""
    rms_error: float = float("nan")   # [N] of the fit against F_x, when fitted here
    max_error: float = float("nan")   # [N]

    def __post_init__(self) -> None:
        object.__setattr__(self, "g_b", _check("fold_fit.g_b", self.g_b, -100.0, 100.0, unit="m"))
        object.__setattr__(self, "m_b", _check("fold_fit.m_b", self.m_b, 0.0, 0.1, lo_open=True, unit="m"))
        object.__setattr__(self, "l_b", _check("fold_fit.l_b", self.l_b, 0.0, self.m_b, unit="m"))
        object.__setattr__(self, "g_l", _check("fold_fit.g_l", self.g_l, self.g_b + self.m_b,
                                               self.g_b + 1.0, unit="m"))
        for name in ("beta", "eta"):
            vals = tuple(getattr(self, name))
            if len(vals) != 3:
                raise ParameterError(f"fold_fit.{name}", vals, "three coefficients")
            object.__setattr__(self, name, tuple(
                _check(f"fold_fit.{name}{i}", v, -1e15, 1e15) for i, v in enumerate(vals)))

    def shifted(self, dx: float) -> "FoldFit":
        """The same fold moved by dx along the intestine."""
        return replace(self, g_b=self.g_b + dx, g_l=self.g_l + dx)

    @property
    def far_end(self) -> float:
        """x_c beyond which the fold no longer touches the capsule: g_l + m_b."""
        return self.g_l + self.m_b

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["beta"], d["eta"] = list(self.beta), list(self.eta)
        return d


# The parameters printed under Fig. 2 (Case 3 fold, E = 25 kPa, h = 1.6 mm, w = 1.665 mm),
# converted from mm / mN to SI: mN/mm = N/m, mN/mm^2 = 1e3 N/m^2, mN/mm^3 = 1e6 N/m^3.
PAPER_FIG2_FIT = FoldFit(
    g_b=8.31e-3, l_b=1.033e-3, m_b=5.31e-3, g_l=26.71e-3,
    beta=(-0.09111, 39.18e3, -19.25e6), eta=(0.6945, 2.183e3, 0.2106e6),
    source="paper, caption of Fig. 2 (Case 3)")


def validate_excitation(amplitude: Any, frequency: Any) -> tuple[float, float]:
    """Amplitude A in [0, 10] N and frequency f in (0, 2000] Hz, else ParameterError."""
    return (_check("amplitude", amplitude, 0.0, 10.0, unit="N"),
            _check("frequency", frequency, 0.0, 2000.0, lo_open=True, unit="Hz"))


def check_number(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
                 unit: str = "") -> float:
    """Public form of the range check (capsule_params.check), for callers validating their own
    settings."""
    return _check(name, value, lo, hi, lo_open=lo_open, unit=unit)
