"""Coil driver implementations and the registry that picks one by name (ROS parameter
`coil.driver`), the way ros2_control swaps mock hardware for real by one plugin name.

A driver class subclasses `capsule_sim.coil.CoilDriverBase` (or implements the
`capsule_sim.coil.CoilDriver` protocol), has a unique `name`, and a `PARAMETERS` table of its
own settings: name -> (default, lo, hi, unit, meaning), declared as `coil.<name>`.
"""
from __future__ import annotations

from typing import Any, Mapping

from ..coil import CoilDriverBase, CoilLimits, ParameterRangeError
from .rl import RLCoil
from .sim import SimulatedCoil

DRIVERS: dict[str, type[CoilDriverBase]] = {cls.name: cls for cls in (SimulatedCoil, RLCoil)}


def make_driver(name: str, limits: CoilLimits, settings: Mapping[str, Any] | None = None) -> CoilDriverBase:
    """A driver by registry name with its limits and its own settings (validated)."""
    if name not in DRIVERS:
        raise ParameterRangeError("coil.driver", name, f"one of {', '.join(DRIVERS)}")
    cls = DRIVERS[name]
    settings = dict(settings or {})
    kw = {}
    for key, (default, lo, hi, unit, _) in getattr(cls, "PARAMETERS", {}).items():
        v = settings.pop(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
            raise ParameterRangeError(f"coil.{key}", v, f"[{lo:g}, {hi:g}] {unit}")
        kw[key] = float(v)
    if settings:
        key = sorted(settings)[0]
        raise ParameterRangeError(f"coil.{key}", settings[key], f"not a setting of the {name} driver")
    return cls(limits, **kw)


def all_driver_parameters() -> dict[str, tuple[float, float, float, str, str]]:
    """Every driver-specific setting of every registered driver (for ROS declaration)."""
    out: dict[str, tuple[float, float, float, str, str]] = {}
    for cls in DRIVERS.values():
        for key, spec in getattr(cls, "PARAMETERS", {}).items():
            out[key] = (spec[0], spec[1], spec[2], spec[3], f"[{cls.name} driver] {spec[4]}")
    return out


__all__ = ["DRIVERS", "RLCoil", "SimulatedCoil", "all_driver_parameters", "make_driver"]
