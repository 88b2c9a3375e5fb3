"""Which driver the conformance suite checks, and with what: `--driver` resolved (a registry
name, module:Class or path/to/file.py:Class) and `--set KEY=VALUE` split into the contract's
limits and the driver's own settings, checked against the driver's parameter table; each
refusal a ParameterError naming the key, the value and what is allowed.
"""
from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path
from typing import Any

import capsule_params

from ..contract import LIMIT_PARAMETERS, CoilDriverBase, CoilLimits, ParameterError
from ..registry import INSTALL_HINT, driver_specs, drivers, setting_name


def resolve(spec: str) -> type[CoilDriverBase]:
    """A registry name, or module:Class."""
    if ":" in spec:
        mod, _, cls = spec.rpartition(":")
        try:
            if mod.endswith(".py"):   # a file: path/to/broken_coils.py:Class
                where = importlib.util.spec_from_file_location(Path(mod).stem, mod)
                if where is None or where.loader is None or not Path(mod).is_file():
                    raise ImportError(f"no file {mod}")
                module = importlib.util.module_from_spec(where)
                where.loader.exec_module(module)
                return getattr(module, cls)
            return getattr(importlib.import_module(mod), cls)
        except (ImportError, AttributeError, SyntaxError) as exc:
            raise ParameterError("--driver", spec, f"an importable module:Class ({exc})") from None
    found = drivers()
    if spec not in found:
        raise ParameterError("--driver", spec, f"an installed driver ({', '.join(found) or 'none'}), "
                             f"module:Class or path/to/file.py:Class; {INSTALL_HINT}")
    return found[spec]


def settings_for(cls: type, given: dict[str, str]) -> dict[str, Any]:
    """The driver's own settings from `--set` values (keys without `coil.<driver>.`), checked,
    defaults filled in."""
    name = getattr(cls, "name", cls.__name__)
    num = getattr(cls, "PARAMETERS", {})
    text = getattr(cls, "STRING_PARAMETERS", {})
    out: dict[str, Any] = {}
    for k, v in given.items():
        if k in text:
            out[k] = v
        elif k in num:
            try:
                out[k] = float(v)
            except ValueError:
                raise ParameterError(setting_name(name, k), v, "a number") from None
        else:
            raise ParameterError(setting_name(name, k), v, f"a setting of {name}: "
                                 f"{', '.join([*num, *text]) or '(none)'}, or a limit: {', '.join(LIMIT_PARAMETERS)}")
    return {k: capsule_params.check(spec, setting_name(name, k), out.get(k, spec.default))
            for k, spec in driver_specs(cls).items()}


def split_set(cls: type, pairs: list[str]) -> tuple[CoilLimits, dict[str, Any]]:
    """`--set KEY=VALUE` items: a limit (`coil.<limit>` or `<limit>`, e.g. calibration_tolerance)
    or one of the driver's settings (`coil.<driver>.<setting>` or `<setting>`)."""
    name = getattr(cls, "name", cls.__name__)
    limits: dict[str, float] = {}
    given: dict[str, str] = {}
    for kv in pairs:
        k, eq, v = kv.partition("=")
        if not eq or not k:
            raise ParameterError("--set", kv, "KEY=VALUE")
        k = k.removeprefix("coil.").removeprefix(f"{name}.")
        if k in LIMIT_PARAMETERS and k not in getattr(cls, "PARAMETERS", {}):
            try:
                limits[k] = float(v)
            except ValueError:
                raise ParameterError(f"coil.{k}", v, "a number") from None
        else:
            given[k] = v
    return CoilLimits(**limits), settings_for(cls, given)
