"""`param list | get | set | dump | describe`, through the node's parameter services."""
from __future__ import annotations

import re
from typing import Any

from capsule_graph import exits

from .convert import ConversionError, parse_yaml, to_yaml
from .graph import BadInput, Refused, Ros, full_node_name, scalar_text

# --- param -------------------------------------------------------------------------------------

PARAM_TYPE_NAMES = {1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array",
                    6: "boolean array", 7: "integer array", 8: "double array", 9: "string array"}
PARAM_LABELS = {1: "Boolean value is:", 2: "Integer value is:", 3: "Double value is:",
                4: "String value is:", 5: "Byte values are:", 6: "Boolean values are:",
                7: "Integer values are:", 8: "Double values are:", 9: "String values are:"}


def _param_service(ros: Ros, a, suffix: str, srv_type: type, request: Any) -> Any:
    ns, name = ros.find_node(a.node, a.timeout)
    full = full_node_name(ns, name)
    service = f"{full}/{suffix}"
    if not ros.wait_for(lambda: service in ros.services(), a.timeout):
        raise BadInput(f"node {full} offers no parameter services ({service} not found)")
    return ros.call(srv_type, service, request, a.timeout), full


def param_value(pv) -> Any:
    t = pv.type
    return {1: lambda: pv.bool_value, 2: lambda: pv.integer_value, 3: lambda: pv.double_value,
            4: lambda: pv.string_value, 5: lambda: [b[0] if isinstance(b, bytes) else b for b in pv.byte_array_value],
            6: lambda: list(pv.bool_array_value), 7: lambda: list(pv.integer_array_value),
            8: lambda: list(pv.double_array_value), 9: lambda: list(pv.string_array_value)}.get(t, lambda: None)()


def _list_names(ros: Ros, a) -> tuple[list[str], str]:
    from rcl_interfaces.srv import ListParameters
    resp, full = _param_service(ros, a, "list_parameters", ListParameters, ListParameters.Request())
    return sorted(resp.result.names), full


def param_list(ros: Ros, a) -> int:
    names, full = _list_names(ros, a)
    if a.filter:
        try:
            rx = re.compile(a.filter)
        except re.error as exc:
            raise BadInput(f"--filter {a.filter!r}: not a regular expression: {exc}") from None
        names = [n for n in names if rx.search(n)]
    types = {}
    if a.param_type and names:
        from rcl_interfaces.srv import GetParameterTypes
        resp, _ = _param_service(ros, a, "get_parameter_types", GetParameterTypes, GetParameterTypes.Request(names=names))
        types = dict(zip(names, resp.types))
    for n in names:
        print(f"  {n} (type: {PARAM_TYPE_NAMES.get(types[n], 'not set')})" if a.param_type else f"  {n}")
    return exits.OK


def _get_values(ros: Ros, a, names: list[str]):
    from rcl_interfaces.srv import GetParameters
    resp, full = _param_service(ros, a, "get_parameters", GetParameters, GetParameters.Request(names=names))
    return list(resp.values), full


def param_get(ros: Ros, a) -> int:
    values, full = _get_values(ros, a, [a.name])
    if not values or values[0].type == 0:
        raise BadInput(f"node {full} has no parameter {a.name!r} (see ./capsule param list {full})")
    v = param_value(values[0])
    text = scalar_text(v) if not isinstance(v, list) else repr(v)
    if isinstance(v, bool):
        text = "True" if v else "False"  # what ros2cli prints
    elif isinstance(v, str):
        text = v
    print(text if a.hide_type else f"{PARAM_LABELS[values[0].type]} {text}")
    return exits.OK


def to_parameter_value(value: Any, current_type: int | None, text: str):
    """A YAML-parsed value as rcl_interfaces/ParameterValue (an int given for a double
    parameter is taken as that double, which ros2cli refuses as a type mismatch)."""
    from rcl_interfaces.msg import ParameterType as T
    from rcl_interfaces.msg import ParameterValue
    pv = ParameterValue()
    if isinstance(value, bool):
        pv.type, pv.bool_value = T.PARAMETER_BOOL, value
    elif isinstance(value, int):
        if current_type == T.PARAMETER_DOUBLE:
            pv.type, pv.double_value = T.PARAMETER_DOUBLE, float(value)
        else:
            pv.type, pv.integer_value = T.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        pv.type, pv.double_value = T.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        pv.type, pv.string_value = T.PARAMETER_STRING, value
    elif isinstance(value, list):
        if all(isinstance(x, bool) for x in value) and value:
            pv.type, pv.bool_array_value = T.PARAMETER_BOOL_ARRAY, value
        elif all(isinstance(x, int) and not isinstance(x, bool) for x in value) and value \
                and current_type != T.PARAMETER_DOUBLE_ARRAY:
            pv.type, pv.integer_array_value = T.PARAMETER_INTEGER_ARRAY, value
        elif all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value) and value:
            pv.type, pv.double_array_value = T.PARAMETER_DOUBLE_ARRAY, [float(x) for x in value]
        elif all(isinstance(x, str) for x in value):
            pv.type, pv.string_array_value = T.PARAMETER_STRING_ARRAY, value
        else:
            raise BadInput(f"value {text!r}: a parameter array holds one type (bools, ints, doubles or strings)")
    elif value is None:
        pv.type, pv.string_value = T.PARAMETER_STRING, text
    else:
        raise BadInput(f"value {text!r}: not a parameter value (bool, int, double, string or a list of one of them)")
    return pv


def param_set(ros: Ros, a) -> int:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import GetParameterTypes, SetParameters
    try:
        value = parse_yaml(a.value, "value")
    except ConversionError as exc:
        raise BadInput(str(exc)) from None
    types, full = _param_service(ros, a, "get_parameter_types", GetParameterTypes, GetParameterTypes.Request(names=[a.name]))
    current = types.types[0] if types.types else None
    pv = to_parameter_value(value, current, a.value)
    resp, _ = _param_service(ros, a, "set_parameters", SetParameters,
                             SetParameters.Request(parameters=[Parameter(name=a.name, value=pv)]))
    r = resp.results[0]
    if not r.successful:
        raise Refused("Set parameter failed" + (f": {r.reason}" if r.reason else ""))
    print("Set parameter successful")
    return exits.OK


def param_dump(ros: Ros, a) -> int:
    names, full = _list_names(ros, a)
    values, _ = _get_values(ros, a, names) if names else ([], full)
    tree: dict[str, Any] = {}
    for n, v in zip(names, values):
        if v.type == 0:
            continue
        cur = tree
        parts = n.split(".")
        for p in parts[:-1]:
            nxt = cur.setdefault(p, {})
            if not isinstance(nxt, dict):  # 'a' and 'a.b' both set: keep the dotted name flat
                cur = None
                break
            cur = nxt
        if cur is None:
            tree[n] = param_value(v)
        else:
            cur[parts[-1]] = param_value(v)
    print(to_yaml({full: {"ros__parameters": tree}}), end="")
    return exits.OK


def param_describe(ros: Ros, a) -> int:
    from rcl_interfaces.srv import DescribeParameters
    resp, full = _param_service(ros, a, "describe_parameters", DescribeParameters, DescribeParameters.Request(names=[a.name]))
    if not resp.descriptors or resp.descriptors[0].type == 0:
        raise BadInput(f"node {full} has no parameter {a.name!r} (see ./capsule param list {full})")
    d = resp.descriptors[0]
    print(f"Parameter name: {a.name}")
    print(f"  Type: {PARAM_TYPE_NAMES.get(d.type, 'not set')}")
    if d.description:
        print(f"  Description: {d.description}")
    print("  Constraints:")
    if d.read_only:
        print("    Read only: true")
    for r in d.floating_point_range:
        print(f"    Min value: {r.from_value}\n    Max value: {r.to_value}" + (f"\n    Step: {r.step}" if r.step else ""))
    for r in d.integer_range:
        print(f"    Min value: {r.from_value}\n    Max value: {r.to_value}" + (f"\n    Step: {r.step}" if r.step else ""))
    if d.additional_constraints:
        print(f"    {d.additional_constraints}")
    return exits.OK


