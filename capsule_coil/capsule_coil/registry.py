"""Coil drivers by name, found through Python entry points (group `capsule_coil.drivers`), the
way pluginlib finds ros2_control hardware: a lab's package adds a driver with one line in its
own setup.py and nothing of ours changes::

    entry_points={"capsule_coil.drivers": ["my_amp = my_lab.coil:MyAmplifierCoil"]}

A driver class subclasses `capsule_coil.CoilDriverBase` (or implements the `CoilDriver`
protocol), has a unique `name` equal to its entry-point name, and a `PARAMETERS` table of its
own settings: name -> (default, lo, hi, unit, meaning), declared on a node as `coil.<name>`;
settings that are text (a serial port, a calibration file) go in a second table,
`STRING_PARAMETERS`: name -> (default, meaning) (`string_driver_parameters()`).
"""
from __future__ import annotations

import sys
from importlib.metadata import entry_points
from typing import Any, Mapping

from .contract import CoilDriverBase, CoilLimits, ParameterRangeError

GROUP = "capsule_coil.drivers"
_cache: dict[str, type[CoilDriverBase]] | None = None


def drivers() -> dict[str, type[CoilDriverBase]]:
    """Every installed driver class by name (loaded once per process). A plugin that fails to
    load is named on stderr and left out; the others still work."""
    global _cache
    if _cache is None:
        found: dict[str, type[CoilDriverBase]] = {}
        for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
            if ep.name in found:
                continue  # the same distribution seen twice on sys.path
            try:
                cls = ep.load()
            except Exception as exc:  # noqa: BLE001 - one broken plugin must not hide the rest
                print(f"capsule_coil: driver {ep.name!r} ({ep.value}) failed to load: {exc}", file=sys.stderr)
                continue
            if getattr(cls, "name", None) != ep.name:
                print(f"capsule_coil: driver {ep.name!r} ({ep.value}) has name {getattr(cls, 'name', None)!r}: "
                      "left out (the class name attribute must equal the entry-point name)", file=sys.stderr)
                continue
            found[ep.name] = cls
        _cache = found
    return dict(_cache)


def driver_class(name: str) -> type[CoilDriverBase]:
    d = drivers()
    if name not in d:
        raise ParameterRangeError("coil.driver", name, f"one of {', '.join(d) or '(no driver installed)'}")
    return d[name]


def driver_settings(name: str, settings: Mapping[str, Any] | None = None) -> dict[str, float]:
    """The driver's own settings, defaults filled in and each checked against its range."""
    cls = driver_class(name)
    settings = dict(settings or {})
    kw: dict[str, float] = {}
    for key, (default, lo, hi, unit, _) in getattr(cls, "PARAMETERS", {}).items():
        v = settings.pop(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
            raise ParameterRangeError(f"coil.{key}", v, f"[{lo:g}, {hi:g}] {unit}")
        kw[key] = float(v)
    for key, (default, meaning) in getattr(cls, "STRING_PARAMETERS", {}).items():
        v = settings.pop(key, default)
        if not isinstance(v, str):
            raise ParameterRangeError(f"coil.{key}", v, f"a string: {meaning}")
        kw[key] = v  # type: ignore[assignment]
    if settings:
        key = sorted(settings)[0]
        raise ParameterRangeError(f"coil.{key}", settings[key], f"not a setting of the {name} driver")
    return kw


def make_driver(name: str, limits: CoilLimits, settings: Mapping[str, Any] | None = None) -> CoilDriverBase:
    """A driver by registry name with its limits and its own settings (validated)."""
    return driver_class(name)(limits, **driver_settings(name, settings))


def all_driver_parameters() -> dict[str, tuple[float, float, float, str, str]]:
    """Every driver-specific setting of every installed driver (for ROS declaration)."""
    out: dict[str, tuple[float, float, float, str, str]] = {}
    for cls in drivers().values():
        for key, spec in getattr(cls, "PARAMETERS", {}).items():
            out[key] = (spec[0], spec[1], spec[2], spec[3], f"[{cls.name} driver] {spec[4]}")
    return out


def string_driver_parameters() -> dict[str, tuple[str, str]]:
    """Every text setting of every installed driver: name -> (default, meaning)."""
    out: dict[str, tuple[str, str]] = {}
    for cls in drivers().values():
        for key, (default, meaning) in getattr(cls, "STRING_PARAMETERS", {}).items():
            out[key] = (default, f"[{cls.name} driver] {meaning}")
    return out


def parameter_table() -> dict[str, tuple[float, float, float, str, str]]:
    """`coil.<name>` -> (default, lo, hi, unit, meaning): the limits and every installed driver's
    own settings, as the simulator (in-process driver) and the driver node both declare them."""
    from .contract import LIMIT_PARAMETERS
    return {f"coil.{n}": spec for n, spec in {**LIMIT_PARAMETERS, **all_driver_parameters()}.items()}


def limits_and_settings(name: str, values: Mapping[str, Any]) -> tuple[CoilLimits, dict[str, float]]:
    """The limits and the named driver's own settings from `coil.<name>` values (missing ones take
    their defaults); ParameterRangeError naming the first value refused."""
    from .contract import LIMIT_PARAMETERS
    driver_class(name)
    limits = CoilLimits(**{k: values[f"coil.{k}"] for k in LIMIT_PARAMETERS if f"coil.{k}" in values})
    own = [*getattr(drivers()[name], "PARAMETERS", {}), *getattr(drivers()[name], "STRING_PARAMETERS", {})]
    settings = driver_settings(name, {k: values[f"coil.{k}"] for k in own if f"coil.{k}" in values})
    return limits, settings


__all__ = ["GROUP", "all_driver_parameters", "string_driver_parameters", "limits_and_settings", "parameter_table", "driver_class", "driver_settings", "drivers", "make_driver"]
