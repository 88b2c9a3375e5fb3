"""Inspect a running suite the way a ROS user does, without ros2cli.

`./capsule topic|node|param|service|lifecycle ...` mirror the ros2cli verbs of the same names,
in ros2cli's shape: one module per noun (topic, node, param, service, lifecycle), a shared graph
module (`graph`: the hidden inspector node, lookups, YAML input, QoS text), argument parsing in
`cli`; `capsule_inspect.convert` turns any installed message type into a dict / YAML and back
(used by echo, pub and service call alike).
"""
from .convert import (ConversionError, TypeLookupError, from_dict, get_interface, to_dict,
                      to_yaml, type_name)

__all__ = ["ConversionError", "TypeLookupError", "from_dict", "get_interface", "to_dict",
           "to_yaml", "type_name"]
