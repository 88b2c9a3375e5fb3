"""Messages to and from plain dicts / YAML, for any installed ROS 2 interface type.

Built only on rclpy's own type introspection: a generated message class knows its fields
(`get_fields_and_field_types()`) and their rosidl types (`SLOT_TYPES`), so nothing here knows
about particular packages. `topic echo`, `topic pub` and `service call` all go through it:

    cls = get_interface("capsule_msgs/msg/ExcitationCommand")    # or "capsule_msgs/ExcitationCommand"
    msg = from_dict(cls, yaml.safe_load("{amplitude: 0.1, frequency: 45}"))
    print(to_yaml(to_dict(msg)))                                  # what `topic echo` prints

Representation (the one ros2cli's YAML uses): a nested message is a mapping in field order,
arrays and sequences are lists, numbers and bools are Python scalars, `octet`/`byte` values are
ints 0-255, strings are strings; NaN and infinities are YAML's `.nan`, `.inf`. `to_dict(...,
truncate=N)` abbreviates arrays longer than N to their first N items followed by the string
'...', as `ros2 topic echo` does. `from_dict` accepts what `to_dict` produces (so a dump is a
valid input) and, like `ros2 topic pub`, the value 'now' for a builtin_interfaces/Time field and
'auto' for a std_msgs/Header (its stamp set to now, given a clock).
"""
from __future__ import annotations

import array
import importlib
import math
from typing import Any, Callable, Iterable

import yaml
from capsule_params.cli import load_yaml
from rosidl_parser.definition import (AbstractNestedType, AbstractSequence, AbstractString,
                                      AbstractWString, Array, BasicType, BoundedSequence,
                                      NamespacedType)

ELLIPSIS = "..."
FLOAT_TYPES = {"float", "double", "long double"}
INT_RANGES = {
    "int8": (-2**7, 2**7 - 1), "int16": (-2**15, 2**15 - 1), "int32": (-2**31, 2**31 - 1),
    "int64": (-2**63, 2**63 - 1), "uint8": (0, 2**8 - 1), "uint16": (0, 2**16 - 1),
    "uint32": (0, 2**32 - 1), "uint64": (0, 2**64 - 1), "short": (-2**15, 2**15 - 1),
    "unsigned short": (0, 2**16 - 1), "long": (-2**31, 2**31 - 1), "unsigned long": (0, 2**32 - 1),
    "long long": (-2**63, 2**63 - 1), "unsigned long long": (0, 2**64 - 1),
    "char": (0, 255), "octet": (0, 255),
}


class ConversionError(ValueError):
    """A value that does not fit the message type; the message names the field path."""


class TypeLookupError(LookupError):
    """An interface type name that is malformed or not installed."""


# --- type names ----------------------------------------------------------------------------

def _is_message_class(obj: Any) -> bool:
    return isinstance(obj, type) and hasattr(obj, "get_fields_and_field_types") and hasattr(obj, "SLOT_TYPES")


def _is_service_class(obj: Any) -> bool:
    return isinstance(obj, type) and _is_message_class(getattr(obj, "Request", None)) \
        and _is_message_class(getattr(obj, "Response", None))


def split_type_name(name: str, default_kind: str = "msg") -> tuple[str, str, str]:
    """'pkg/msg/Type', 'pkg/Type' (kind = default_kind) or 'pkg.msg.Type' -> (pkg, kind, Type)."""
    parts = [p for p in name.replace(".", "/").split("/")]
    if len(parts) == 2:
        parts = [parts[0], default_kind, parts[1]]
    if len(parts) != 3 or not all(p and p.replace("_", "a").isalnum() for p in parts) \
            or parts[1] not in ("msg", "srv", "action") or not parts[2][0].isupper():
        raise TypeLookupError(f"malformed type name {name!r}: expected pkg/{default_kind}/Type or pkg/Type")
    return parts[0], parts[1], parts[2]


def get_interface(name: str, kind: str = "msg") -> type:
    """The generated class of an installed message ('msg') or service ('srv') type."""
    pkg, k, typ = split_type_name(name, kind)
    if k != kind:
        raise TypeLookupError(f"{name!r} is a {k} type, expected a {kind} type")
    try:
        module = importlib.import_module(f"{pkg}.{k}")
    except ImportError:
        raise TypeLookupError(f"unknown {kind} type {name!r}: no interface package {pkg!r} is installed") from None
    cls = getattr(module, typ, None)
    ok = _is_service_class(cls) if kind == "srv" else _is_message_class(cls)
    if not ok:
        known = sorted(n for n in dir(module) if not n.startswith("_")
                       and (_is_service_class(getattr(module, n)) if kind == "srv"
                            else _is_message_class(getattr(module, n))))
        raise TypeLookupError(f"unknown {kind} type {name!r}: {pkg}/{k} has "
                              f"{', '.join(known) if known else 'no such types'}")
    return cls


def type_name(cls_or_msg: Any) -> str:
    """'pkg/msg/Type' of a message class or instance ('pkg/srv/Type' of a service class)."""
    cls = cls_or_msg if isinstance(cls_or_msg, type) else type(cls_or_msg)
    parts = cls.__module__.split(".")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


def _nested_class(t: NamespacedType) -> type:
    module = importlib.import_module(".".join(t.namespaces))
    return getattr(module, t.name)


# --- message -> dict -----------------------------------------------------------------------

def _scalar_out(t: BasicType, v: Any) -> Any:
    if t.typename == "octet":
        return v[0] if isinstance(v, (bytes, bytearray)) else int(v)
    if t.typename in FLOAT_TYPES:
        return float(v)
    if t.typename == "boolean":
        return bool(v)
    return int(v)


def _value_out(t: Any, v: Any, truncate: int | None) -> Any:
    if isinstance(t, NamespacedType):
        return to_dict(v, truncate)
    if isinstance(t, (AbstractString, AbstractWString)):
        return str(v)
    if isinstance(t, BasicType):
        return _scalar_out(t, v)
    if isinstance(t, AbstractNestedType):
        vt = t.value_type
        if isinstance(v, (bytes, bytearray)):
            v = list(v)
        items = list(v)
        cut = truncate is not None and len(items) > truncate
        if cut:
            items = items[:truncate]
        out = [_value_out(vt, x, truncate) for x in items]
        if cut:
            out.append(ELLIPSIS)
        return out
    raise ConversionError(f"unsupported field type {t!r}")


def to_dict(msg: Any, truncate: int | None = None) -> dict[str, Any]:
    """The message as a dict in field order (nested messages as dicts, arrays as lists)."""
    out: dict[str, Any] = {}
    for (name, _), t in zip(msg.get_fields_and_field_types().items(), msg.SLOT_TYPES):
        out[name] = _value_out(t, getattr(msg, name), truncate)
    return out


# --- dict -> message -----------------------------------------------------------------------

def _describe(t: Any) -> str:
    if isinstance(t, NamespacedType):
        return "/".join(t.namespaces + [t.name])
    if isinstance(t, BasicType):
        return {"boolean": "bool", "octet": "byte", "double": "float64", "float": "float32"}.get(t.typename, t.typename)
    if isinstance(t, (AbstractString, AbstractWString)):
        return "string"
    if isinstance(t, Array):
        return f"{_describe(t.value_type)}[{t.size}]"
    if isinstance(t, BoundedSequence):
        return f"{_describe(t.value_type)}[<={t.maximum_size}]"
    if isinstance(t, AbstractSequence):
        return f"{_describe(t.value_type)}[]"
    return str(t)


def _scalar_in(t: BasicType, v: Any, path: str) -> Any:
    tn = t.typename
    if tn == "boolean":
        if isinstance(v, bool):
            return v
        raise ConversionError(f"{path}: expected a bool (true/false), got {v!r}")
    if tn in FLOAT_TYPES:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            if isinstance(v, str) and v.strip().lower() in ("nan", ".nan", "inf", ".inf", "-inf", "-.inf"):
                return float(v.strip().lstrip(".").replace("-.", "-"))
            raise ConversionError(f"{path}: expected a number ({_describe(t)}), got {v!r}")
        v = float(v)
        if tn == "float" and math.isfinite(v) and abs(v) > 3.4028234663852886e38:
            raise ConversionError(f"{path}: {v!r} does not fit a float32")
        return v
    # integers, char, octet
    if tn == "octet" and isinstance(v, (bytes, bytearray)) and len(v) == 1:
        v = v[0]
    if tn == "char" and isinstance(v, str) and len(v) == 1:
        v = ord(v)
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            raise ConversionError(f"{path}: expected an integer ({_describe(t)}), got {v!r}")
    lo, hi = INT_RANGES[tn]
    if not lo <= v <= hi:
        raise ConversionError(f"{path}: {v} is out of range for {_describe(t)} [{lo}, {hi}]")
    return bytes([v]) if tn == "octet" else v


def _value_in(t: Any, v: Any, path: str, now: Callable[[], Any] | None, current: Any) -> Any:
    if isinstance(t, NamespacedType):
        cls = _nested_class(t)
        if isinstance(v, str):
            full = "/".join(t.namespaces + [t.name])
            if v in ("now", "auto") and full == "builtin_interfaces/msg/Time":
                return _now(now, path)
            if v == "auto" and full == "std_msgs/msg/Header":
                h = cls()
                h.stamp = _now(now, path)
                return h
        if isinstance(v, cls):
            return v
        if not isinstance(v, dict):
            raise ConversionError(f"{path}: expected a mapping ({_describe(t)}), got {v!r}")
        msg = current if isinstance(current, cls) else cls()
        return _fill(msg, v, path, now)
    if isinstance(t, (AbstractString, AbstractWString)):
        if not isinstance(v, str):
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                v = str(v)  # YAML made a number of what the user meant as text
            else:
                raise ConversionError(f"{path}: expected a string, got {v!r}")
        if getattr(t, "maximum_size", None) is not None and len(v) > t.maximum_size:
            raise ConversionError(f"{path}: longer than {t.maximum_size} characters")
        return v
    if isinstance(t, BasicType):
        return _scalar_in(t, v, path)
    if isinstance(t, AbstractNestedType):
        if isinstance(v, (bytes, bytearray)) and isinstance(t.value_type, BasicType):
            v = list(v)
        if not isinstance(v, (list, tuple)):
            raise ConversionError(f"{path}: expected a list ({_describe(t)}), got {v!r}")
        if ELLIPSIS in [x for x in v if isinstance(x, str)] and not isinstance(t.value_type, (AbstractString, AbstractWString)):
            raise ConversionError(f"{path}: the list was abbreviated ('...'): echo it with --full to get every item")
        if isinstance(t, Array) and len(v) != t.size:
            raise ConversionError(f"{path}: expected exactly {t.size} items ({_describe(t)}), got {len(v)}")
        if isinstance(t, BoundedSequence) and len(v) > t.maximum_size:
            raise ConversionError(f"{path}: at most {t.maximum_size} items ({_describe(t)}), got {len(v)}")
        return [_value_in(t.value_type, x, f"{path}[{i}]", now, None) for i, x in enumerate(v)]
    raise ConversionError(f"{path}: unsupported field type {t!r}")


def _now(now: Callable[[], Any] | None, path: str) -> Any:
    if now is None:
        raise ConversionError(f"{path}: 'now'/'auto' needs a clock (not available here)")
    return now()


def _fill(msg: Any, data: dict, path: str, now: Callable[[], Any] | None) -> Any:
    fields = msg.get_fields_and_field_types()
    slots = dict(zip(fields, msg.SLOT_TYPES))
    for key, v in data.items():
        name = str(key)
        sub = f"{path}.{name}" if path else name
        if name not in slots:
            raise ConversionError(f"{type_name(msg)} has no field {sub!r} (fields: {', '.join(fields) or 'none'})")
        value = _value_in(slots[name], v, sub, now, getattr(msg, name))
        try:
            setattr(msg, name, value)
        except (AssertionError, TypeError, ValueError) as exc:
            raise ConversionError(f"{sub}: {exc}") from None
    return msg


def from_dict(cls_or_msg: Any, data: dict | None, now: Callable[[], Any] | None = None) -> Any:
    """A message of the class (or the given message, updated) with the fields in `data` set;
    fields not named keep their defaults. ConversionError names the offending field."""
    msg = cls_or_msg() if isinstance(cls_or_msg, type) else cls_or_msg
    if data is None:
        return msg
    if not isinstance(data, dict):
        raise ConversionError(f"{type_name(msg)}: expected a mapping of field: value, got {data!r}")
    return _fill(msg, data, "", now)


# --- YAML, CSV, field paths ------------------------------------------------------------------

class _Dumper(yaml.SafeDumper):
    pass


def _repr_array(dumper: yaml.SafeDumper, data: Any) -> Any:
    return dumper.represent_list(list(data))


_Dumper.add_representer(array.array, _repr_array)


def to_yaml(data: Any, flow: bool = False) -> str:
    """YAML text of a dict from to_dict (block style like ros2cli; `flow` for one line)."""
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, allow_unicode=True,
                     default_flow_style=flow, width=1 << 30)


def parse_yaml(text: str, what: str = "value") -> Any:
    """yaml.safe_load (with YAML 1.2 numbers: `1e9` is a number, capsule_params.cli) with a
    one-line error."""
    try:
        return load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1} column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConversionError(f"malformed YAML {what}{where}: {problem}: {text!r}") from None


def get_field(data: Any, path: str) -> Any:
    """data['a']['b'] for 'a.b' (list items by index: 'events.0.t')."""
    cur = data
    done = []
    for part in path.split("."):
        if isinstance(cur, dict) and part in cur:
            cur = cur[part]
        elif isinstance(cur, list) and part.lstrip("-").isdigit() and -len(cur) <= int(part) < len(cur):
            cur = cur[int(part)]
        else:
            where = ".".join(done) or "the message"
            have = ", ".join(cur) if isinstance(cur, dict) else (f"{len(cur)} items" if isinstance(cur, list) else "a value")
            raise ConversionError(f"no field {path!r}: {where} has {have}")
        done.append(part)
    return cur


def leaves(data: Any) -> Iterable[Any]:
    """Leaf values in field order (what --csv prints)."""
    if isinstance(data, dict):
        for v in data.values():
            yield from leaves(v)
    elif isinstance(data, list):
        for v in data:
            yield from leaves(v)
    else:
        yield data


def to_csv(data: Any) -> str:
    """One line: every leaf value, comma-separated (like `ros2 topic echo --csv`)."""
    def fmt(v: Any) -> str:
        if isinstance(v, bool):
            return "True" if v else "False"
        s = str(v)
        return f'"{s}"' if ("," in s or '"' in s) else s
    return ",".join(fmt(v) for v in leaves(data))
