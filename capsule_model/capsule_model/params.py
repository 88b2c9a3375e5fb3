"""Parameters of the capsule-intestine model (paper Tables 1-2), in SI units, with validation.

Every value the model uses is defined here once, with its allowed range. Anything built from
user input (YAML files, ROS parameters, CLI flags) goes through `validate_*` so that a bad
value raises one `ParameterError` naming the parameter, the value and the allowed range.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Mapping

GRAVITY = 9.81  # [m/s^2]; the paper's g = 9810 mm/s^2


class ParameterError(ValueError):
    """A model parameter is missing, not a number, or outside its allowed range."""

    def __init__(self, name: str, value: Any, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"invalid parameter {name} = {value!r}: allowed {allowed}")


def _check(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
           unit: str = "") -> float:
    """Return value as float if lo <= value <= hi (lo < value if lo_open), else raise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, _allowed(lo, hi, lo_open, unit)) from None
    if isinstance(value, bool) or not math.isfinite(v) or v < lo or v > hi or (lo_open and v <= lo):
        raise ParameterError(name, value, _allowed(lo, hi, lo_open, unit))
    return v


def _allowed(lo: float, hi: float, lo_open: bool, unit: str) -> str:
    """The allowed range as an error message says it (built only for the message: _check runs at
    every advance() call)."""
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}".rstrip()


# name -> (lo, hi, lo_open, unit, meaning). The ranges are physical plausibility bounds wide
# enough for any capsule of this kind, narrow enough to catch unit mistakes (mm for m, g for kg).
CAPSULE_RANGES: dict[str, tuple[float, float, bool, str, str]] = {
    "R": (1e-4, 0.05, True, "m", "capsule radius"),
    "L": (0.0, 0.2, False, "m", "capsule cylinder length"),
    "c": (0.0, 10.0, False, "N s/m", "damping of the primary spring"),
    "g1": (0.0, 0.05, False, "m", "front gap to spring k1"),
    "g2": (0.0, 0.05, False, "m", "back gap to spring k2"),
    "k": (0.0, 1e6, True, "N/m", "primary spring stiffness"),
    "k1": (0.0, 1e8, False, "N/m", "front impact spring stiffness"),
    "k2": (0.0, 1e8, False, "N/m", "back impact spring stiffness"),
    "m_m": (1e-6, 1.0, True, "kg", "magnet (inner) mass"),
    "m_c": (1e-6, 1.0, True, "kg", "capsule shell mass"),
    "E": (0.0, 1e8, True, "Pa", "Young's modulus of the intestine substrate"),
    "mu": (0.0, 5.0, False, "", "Coulomb friction coefficient"),
    "H": (0.0, 0.05, True, "m", "thickness of the intestine wall"),
}


@dataclass(frozen=True)
class CapsuleParams:
    """Table 1 of the paper, SI units. G = (m_m + m_c) g is derived."""

    R: float = 5.50e-3
    L: float = 15e-3
    c: float = 0.0156
    g1: float = 1.6e-3
    g2: float = 0.0
    k: float = 62.0
    k1: float = 27900.0
    k2: float = 53500.0
    m_m: float = 1.8e-3
    m_c: float = 1.67e-3
    E: float = 10e3
    mu: float = 0.2293
    H: float = 0.69e-3

    @property
    def G(self) -> float:
        """Weight of capsule and magnet [N], the normal load of the friction."""
        return (self.m_m + self.m_c) * GRAVITY

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi, lo_open, unit, _ = CAPSULE_RANGES[f.name]
            object.__setattr__(self, f.name,
                               _check(f.name, getattr(self, f.name), lo, hi, lo_open=lo_open, unit=unit))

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
    """Public form of the range check, for callers validating their own settings."""
    return _check(name, value, lo, hi, lo_open=lo_open, unit=unit)
