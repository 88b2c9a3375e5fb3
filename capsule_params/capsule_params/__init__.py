"""The suite's one parameter system: `Spec` (one parameter: default, range, unit, meaning),
`ParameterError` (the one refusal: names the parameter, the value and what is allowed),
`check` / `check_table` (the one checker) and `declare` (the one function that declares a
table on a ROS node, with descriptors and ranges); `repo_root`, where the suite's
configuration files live (every package resolves config/ paths against it); and `load_data`,
how the suite reads the YAML data files it writes.

Pure Python: no ROS at import (`declare` imports rclpy's messages when called), no other
suite package, so the model, the coil, the simulator and the controller can all build on it.
"""
from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

KINDS = (bool, int, float, str, list)


class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or outside its allowed range."""

    def __init__(self, name: str, value: Any, allowed: str):
        if type(value).__module__ == "numpy" and hasattr(value, "item"):
            value = value.item()   # numpy's scalars read as Python's: 1e9, not np.float64(1000000000.0)
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"invalid parameter {name} = {value!r}: allowed {allowed}")


@dataclass(frozen=True)
class Spec:
    """One parameter. The type is the default's (bool, int, float, str, or list of str) unless
    `kind` says otherwise. Numbers: the range lo..hi (None: unbounded that side), each end
    closed unless lo_open / hi_open. str / list: `choices` restricts the values; `nonempty`
    refuses "". `dynamic`: may change while the node runs (else declared read-only)."""

    default: Any
    lo: float | None = None
    hi: float | None = None
    unit: str = ""
    meaning: str = ""
    lo_open: bool = False
    hi_open: bool = False
    dynamic: bool = False
    kind: type | None = None
    choices: tuple[str, ...] | None = None
    nonempty: bool = False

    def __post_init__(self) -> None:
        if self.kind is None:
            k = type(self.default)
            object.__setattr__(self, "kind", list if k is tuple else k)
        if self.kind not in KINDS:
            raise TypeError(f"Spec kind {self.kind!r}: one of bool, int, float, str, list")

    @property
    def numeric(self) -> bool:
        return self.kind in (int, float)

    @property
    def allowed(self) -> str:
        """What the parameter allows, as a refusal says it: `(0, 1e+06] N/m`, `true or false`."""
        if self.kind is bool:
            return "true or false"
        if self.kind is str:
            if self.choices is not None:
                return f"one of {', '.join(self.choices)}"
            return "a non-empty string" if self.nonempty else f"a string: {self.meaning}".rstrip(": ")
        if self.kind is list:
            if self.choices is not None:
                return f"some of {', '.join(self.choices)}"
            return f"a list of strings: {self.meaning}".rstrip(": ")
        if self.lo is None and self.hi is None:
            return f"a finite number {self.unit}".rstrip()
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"{'(' if self.lo_open or self.lo is None else '['}{lo}, {hi}" \
               f"{')' if self.hi_open or self.hi is None else ']'} {self.unit}".rstrip()

    def describe(self) -> str:
        """The ROS descriptor's description: meaning, and the range of a number."""
        return f"{self.meaning}. range {self.allowed}." if self.numeric else self.meaning


def _number(value: Any) -> float | None:
    """value as a float if it is a real number (or text of one: YAML 1.1 reads `1e6` as text),
    else None. bool is not a number."""
    if isinstance(value, bool):
        return None
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return None
    return None


def check(spec: Spec, name: str, value: Any) -> Any:
    """`value` converted to the spec's type (float, int, bool, str, list of str), or
    ParameterError(name, value, spec.allowed)."""
    kind = spec.kind
    if kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(name, value, spec.allowed)
        return value
    if kind is str:
        if not isinstance(value, str) or (spec.nonempty and not value) \
                or (spec.choices is not None and value not in spec.choices):
            raise ParameterError(name, value, spec.allowed)
        return value
    if kind is list:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
            raise ParameterError(name, value, spec.allowed)
        items = [v for v in value if v.strip()]   # ROS has no empty string array: [""] means none
        if spec.choices is not None:
            bad = [v for v in items if v.lstrip("/") not in spec.choices]
            if bad:
                raise ParameterError(name, bad[0], spec.allowed)
        return items
    v = _number(value)
    if v is None:
        raise ParameterError(name, value, f"a number in {spec.allowed}" if spec.lo is not None
                             or spec.hi is not None else spec.allowed)
    if kind is int and not (math.isfinite(v) and v.is_integer()):
        raise ParameterError(name, value, f"an integer in {spec.allowed}")
    if not math.isfinite(v) \
            or (spec.lo is not None and (v < spec.lo or (spec.lo_open and v <= spec.lo))) \
            or (spec.hi is not None and (v > spec.hi or (spec.hi_open and v >= spec.hi))):
        raise ParameterError(name, value, spec.allowed)
    return int(v) if kind is int else v


def check_table(table: Mapping[str, Spec], values: Mapping[str, Any] | None = None, *,
                what: str = "") -> dict[str, Any]:
    """Every parameter of `table`: its default, or its value in `values` checked. A name not in
    the table is refused (`what` names whose parameters they are in the message)."""
    out = {name: spec.default for name, spec in table.items()}
    for name, value in (values or {}).items():
        spec = table.get(name)
        if spec is None:
            raise ParameterError(name, value, f"a parameter of {what} (unknown name)" if what
                                 else f"one of {', '.join(sorted(table))}")
        out[name] = check(spec, name, value)
    return out


def overrides(node: Any) -> dict[str, Any]:
    """The values a node was started with (params files, -p), by name: what `declare` takes.
    rclpy keeps them in `Node._parameter_overrides` (no public accessor before declaration)."""
    return {name: p.value for name, p in getattr(node, "_parameter_overrides", {}).items()}


def descriptor(spec: Spec, name: str) -> Any:
    """The rcl_interfaces ParameterDescriptor of a spec: type, description, range, read-only."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    types = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
             list: ParameterType.PARAMETER_STRING_ARRAY}
    d = ParameterDescriptor(name=name, type=types[spec.kind or float], description=spec.describe(),
                            read_only=not spec.dynamic)
    # ROS ranges are closed; an open end is enforced by check() (the node's set callback)
    if spec.kind is float and spec.lo is not None and spec.hi is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
    elif spec.kind is int and spec.lo is not None and spec.hi is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    return d


def declare(node: Any, table: Mapping[str, Spec], values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Declare every parameter of `table` on `node` with its descriptor, at its value in
    `values` (checked; the node's overrides, usually already validated with cross-checks) or
    its default. Returns the declared values by name; ParameterError for a refused value."""
    checked = {name: check(spec, name, (values or {})[name]) if name in (values or {}) else spec.default
               for name, spec in table.items()}
    for name, spec in table.items():
        value = checked[name]
        if spec.kind is list:
            value = list(value) or [""]   # an empty list has no type for ROS
        elif spec.kind is float:
            value = float(value)
        node.declare_parameter(name, value, descriptor(spec, name), ignore_override=True)
    return checked


def repo_root() -> Path:
    """The suite's tree: $CAPSULE_ROOT (tools/env.sh exports it for ./capsule and make test),
    else the tree this file is in (a symlink install resolves to the source)."""
    env = os.environ.get("CAPSULE_ROOT")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for p in here.parents:
        if (p / "tools" / "capsule_cli.py").is_file():
            return p
    return here.parents[2]


# Parameters every rclpy node declares itself (rclpy.Node: use_sim_time by its TimeSource,
# start_type_description_service by its type description service): a suite node takes them from
# a parameter file or -p like its own and hands them to rclpy, never to its own table. A
# `param dump` file holds both.
NODE_PARAMETERS = ("use_sim_time", "start_type_description_service")


def split_node_parameters(values: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the node's own parameters, rclpy's NODE_PARAMETERS) of `values`; a NODE_PARAMETERS value
    must be true or false (ParameterError otherwise)."""
    own = {k: v for k, v in values.items() if k not in NODE_PARAMETERS}
    ros = {k: v for k, v in values.items() if k in NODE_PARAMETERS}
    for k, v in ros.items():
        if not isinstance(v, bool):
            raise ParameterError(k, v, "true or false")
    return own, ros


__all__ = ["NODE_PARAMETERS", "ParameterError", "Spec", "check", "check_table", "declare", "descriptor",
           "load_data", "overrides", "repo_root", "split_node_parameters"]


def load_data(text: str) -> Any:
    """yaml.safe_load of a YAML data file the suite writes (the crossing map, the fold table,
    bag metadata), with libyaml's C parser when PyYAML was built with it: the same values
    (PyYAML's own resolvers and constructors build them) in a fifth of the time (measured:
    config/crossing_map.yaml, 47 KB, 0.27 -> 0.045 s of CPU; config/fold_table.yaml, 281 KB,
    0.70 -> 0.15 s), which every controller, demo and replay pays at start. Raises yaml.YAMLError."""
    import yaml
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))  # noqa: S506 - a safe loader
