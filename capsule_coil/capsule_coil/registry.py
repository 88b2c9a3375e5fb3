"""Coil drivers by name, found through Python entry points (group `capsule_coil.drivers`), the
way pluginlib finds ros2_control hardware: a lab's package adds a driver with one line in its
own setup.py and nothing of ours changes::

    entry_points={"capsule_coil.drivers": ["my_amp = my_lab.coil:MyAmplifierCoil"]}

(installed into the suite's venv with `./capsule coil install PATH`: capsule_coil.install).

A driver class subclasses `capsule_coil.CoilDriverBase` (or implements the `CoilDriver`
protocol), has a unique `name` equal to its entry-point name, is built as
`cls(limits, **settings)`, and has a `PARAMETERS` table of its own settings: name -> (default,
lo, hi, unit, meaning); settings that are text (a serial port, a calibration file) go in a
second table, `STRING_PARAMETERS`: name -> (default, meaning). On a node each setting is
`coil.<driver>.<setting>` (`setting_name`): one namespace per driver, so two drivers' settings
never clash (a lab's `response_time` beside serial_coil's). Plain tuples, so that a driver needs
nothing of ours to declare them; `driver_specs` reads both tables into the suite's one
parameter type (capsule_params.Spec), and everything past it uses that.
"""
from __future__ import annotations

import sys
from dataclasses import replace
from importlib.metadata import entry_points
from typing import Any, Mapping

from capsule_params import ParameterError, Spec, check

from .contract import LIMIT_PARAMETERS, CoilDriverBase, CoilLimits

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


INSTALL_HINT = ("a lab's driver package is installed with `./capsule coil install PATH` (README "
                "'Bring your own coil driver'); `./capsule coil-check --list` lists the installed ones")


def driver_class(name: str) -> type[CoilDriverBase]:
    d = drivers()
    if name not in d:
        raise ParameterError("coil.driver", name, f"one of {', '.join(d) or '(no driver installed)'}; "
                             + INSTALL_HINT)
    return d[name]


def setting_name(driver: str, key: str) -> str:
    """The parameter name of a driver's own setting: `coil.<driver>.<setting>`."""
    return f"coil.{driver}.{key}"


def driver_specs(cls: type) -> dict[str, Spec]:
    """A driver class's own settings (its PARAMETERS and STRING_PARAMETERS tables) as Specs."""
    out = {key: Spec(float(d), lo, hi, unit, meaning)
           for key, (d, lo, hi, unit, meaning) in getattr(cls, "PARAMETERS", {}).items()}
    out.update({key: Spec(str(d), meaning=meaning)
                for key, (d, meaning) in getattr(cls, "STRING_PARAMETERS", {}).items()})
    return out


def driver_settings(name: str, settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The driver's own settings, defaults filled in and each checked against its range."""
    specs = driver_specs(driver_class(name))
    settings = dict(settings or {})
    unknown = sorted(set(settings) - set(specs))
    if unknown:
        raise ParameterError(setting_name(name, unknown[0]), settings[unknown[0]],
                             f"a setting of the {name} driver: {', '.join(specs) or '(it has none)'}")
    return {key: check(spec, setting_name(name, key), settings.get(key, spec.default))
            for key, spec in specs.items()}


def make_driver(name: str, limits: CoilLimits, settings: Mapping[str, Any] | None = None) -> CoilDriverBase:
    """A driver by registry name with its limits and its own settings (validated)."""
    return driver_class(name)(limits, **driver_settings(name, settings))


def _tagged(cls: type, spec: Spec) -> Spec:
    return replace(spec, meaning=f"[{getattr(cls, 'name', cls.__name__)} driver] {spec.meaning}")


def all_driver_parameters() -> dict[str, Spec]:
    """Every numeric driver-specific setting of every installed driver, `<driver>.<setting>`
    -> Spec (for ROS declaration, under `coil.`)."""
    return {f"{name}.{key}": _tagged(cls, spec) for name, cls in drivers().items()
            for key, spec in driver_specs(cls).items() if spec.numeric}


def string_driver_parameters() -> dict[str, Spec]:
    """Every text setting of every installed driver, `<driver>.<setting>` -> Spec."""
    return {f"{name}.{key}": _tagged(cls, spec) for name, cls in drivers().items()
            for key, spec in driver_specs(cls).items() if not spec.numeric}


def parameter_table() -> dict[str, Spec]:
    """`coil.<limit>` and `coil.<driver>.<setting>` -> Spec: the limits and every installed
    driver's own numeric settings, as the simulator (in-process driver) and the driver node
    both declare them."""
    return {f"coil.{n}": spec for n, spec in {**LIMIT_PARAMETERS, **all_driver_parameters()}.items()}


def limits_and_settings(name: str, values: Mapping[str, Any]) -> tuple[CoilLimits, dict[str, float]]:
    """The limits and the named driver's own settings from `coil.<limit>` and
    `coil.<driver>.<setting>` values (missing ones take their defaults); ParameterError naming
    the first value refused."""
    driver_class(name)
    limits = CoilLimits(**{k: values[f"coil.{k}"] for k in LIMIT_PARAMETERS if f"coil.{k}" in values})
    own = driver_specs(drivers()[name])
    settings = driver_settings(name, {k: values[setting_name(name, k)] for k in own
                                      if setting_name(name, k) in values})
    return limits, settings


__all__ = ["GROUP", "INSTALL_HINT", "setting_name", "all_driver_parameters", "string_driver_parameters", "limits_and_settings", "parameter_table", "driver_class", "driver_settings", "driver_specs", "drivers", "make_driver"]
