"""capsule_msgs contracts survive CDR serialization and DDS transport, field for field.

Every message and service in capsule_msgs/msg and capsule_msgs/srv is covered without being
named: `fill()` walks a type's rosidl introspection (SLOT_TYPES) and gives every field,
nested ones included, a distinctive non-default value (sequences non-empty, elements
distinct), so a field added to a .msg is tested the day it is added.

Run as a script (`python tests/test_foundation_msgs.py publish`) this module is the
publisher child of the DDS test: it publishes one filled message of each type, latched
(RELIABLE + TRANSIENT_LOCAL), and spins until SIGINT.
"""
from __future__ import annotations

import array
import importlib
import math
import sys
from pathlib import Path
from typing import Any

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
MSG_NAMES = sorted(p.stem for p in (REPO_ROOT / "capsule_msgs" / "msg").glob("*.msg"))
SRV_NAMES = sorted(p.stem for p in (REPO_ROOT / "capsule_msgs" / "srv").glob("*.srv"))
TOPIC_PREFIX = "/foundation_test/"

_INT_RANGES = {
    "int8": (-128, 127), "uint8": (0, 255), "int16": (-2**15, 2**15 - 1),
    "uint16": (0, 2**16 - 1), "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
    "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1),
    "octet": (0, 255), "char": (0, 255), "byte": (0, 255),
}


def msg_class(pkg: str, kind: str, name: str) -> type:
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class _Counter:
    """Hands out 1, 2, 3, ... so that no two leaves of a message get the same value."""

    def __init__(self) -> None:
        self.k = 0

    def __call__(self) -> int:
        self.k += 1
        return self.k


def _basic_value(typename: str, k: int) -> Any:
    if typename == "boolean":
        return True  # the default is False
    if typename in ("float", "double", "long double"):
        return 0.5 + 0.25 * k  # exact in float32 too
    if typename in _INT_RANGES:
        lo, hi = _INT_RANGES[typename]
        value = (k * 37) % hi + 1  # non-zero, distinct for small k, in range
        if lo < 0 and k % 2:
            value = -value
        return value
    raise TypeError(f"no filler for basic type {typename}")


def _value(slot: Any, count: _Counter) -> Any:
    from rosidl_parser import definition as d

    if isinstance(slot, d.BasicType):
        return _basic_value(slot.typename, count())
    if isinstance(slot, (d.AbstractString, d.AbstractWString)):
        text = f"s{count()}-capsule-\u00b5"
        if getattr(slot, "maximum_size", None):
            text = text[: slot.maximum_size]
        return text
    if isinstance(slot, d.NamespacedType):
        return fill(msg_class(slot.namespaces[0], slot.namespaces[1], slot.name)(), count)
    if isinstance(slot, d.AbstractNestedType):
        if isinstance(slot, d.Array):
            n = slot.size
        else:
            n = 3 if not isinstance(slot, d.BoundedSequence) else min(3, slot.maximum_size)
        items = [_value(slot.value_type, count) for _ in range(n)]
        if isinstance(slot.value_type, d.BasicType) and slot.value_type.typename == "boolean":
            items = [bool(i % 2 == 0) for i in range(n)]  # both values, distinct neighbours
        return items
    raise TypeError(f"no filler for {slot!r}")


def fill(msg: Any, count: _Counter | None = None) -> Any:
    """msg with every field set to a distinctive non-default value; returns msg."""
    count = count or _Counter()
    for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES):
        setattr(msg, name, _value(slot, count))
    return msg


def to_plain(value: Any) -> Any:
    """A message as nested dicts and lists, for comparisons whose diff names the field."""
    if hasattr(value, "get_fields_and_field_types"):
        return {n: to_plain(getattr(value, n)) for n in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple, array.array)):
        return [to_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays of fixed-size fields
        return value.tolist()
    if isinstance(value, bytes):
        return list(value)
    return value


def leaves(plain: Any, path: str = "") -> list[tuple[str, Any]]:
    if isinstance(plain, dict):
        return [x for k, v in plain.items() for x in leaves(v, f"{path}.{k}" if path else k)]
    if isinstance(plain, list):
        return [(path, plain)] if not plain else \
            [x for i, v in enumerate(plain) for x in leaves(v, f"{path}[{i}]")]
    return [(path, plain)]


def filled(name: str, kind: str = "msg") -> Any:
    if kind == "msg":
        return fill(msg_class("capsule_msgs", "msg", name)())
    raise ValueError(kind)


def assert_all_non_default(msg: Any) -> None:
    """Guards the filler: a field left at its default would prove nothing."""
    default = dict(leaves(to_plain(type(msg)())))
    for path, value in leaves(to_plain(msg)):
        assert value != [], f"{path} is empty"
        assert not (isinstance(value, float) and math.isnan(value)), path
        if "[" not in path:  # elements of sequences have no default to differ from
            assert value != default[path], f"{path} left at default {value!r}"


# --- (a) serialization --------------------------------------------------------------------

def test_every_msg_and_srv_file_was_built() -> None:
    import capsule_msgs.msg as msgs
    import capsule_msgs.srv as srvs

    assert MSG_NAMES, "capsule_msgs/msg is empty"
    assert [n for n in MSG_NAMES if not hasattr(msgs, n)] == []
    assert [n for n in SRV_NAMES if not hasattr(srvs, n)] == []


@pytest.mark.parametrize("name", MSG_NAMES)
def test_message_round_trips_through_cdr_field_for_field(name: str) -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    msg = filled(name)
    assert_all_non_default(msg)
    data = serialize_message(msg)
    back = deserialize_message(data, type(msg))
    assert to_plain(back) == to_plain(msg)
    assert back == msg
    # Not `serialize_message(back) == data`: Fast CDR leaves alignment padding uninitialized.


# --- (c) services -------------------------------------------------------------------------

@pytest.mark.parametrize("name", SRV_NAMES)
def test_service_request_and_response_round_trip_through_cdr(name: str) -> None:
    from rclpy.serialization import deserialize_message, serialize_message

    srv = msg_class("capsule_msgs", "srv", name)
    for part in (srv.Request, srv.Response):
        msg = fill(part())
        assert_all_non_default(msg)
        back = deserialize_message(serialize_message(msg), part)
        assert to_plain(back) == to_plain(msg), f"{name}.{part.__name__}"


# --- (b) over DDS, between processes ------------------------------------------------------

def latched_qos() -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def publish_main() -> int:
    """Child process: publish one filled message of each type, latched, until SIGINT."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init()
    try:
        node = rclpy.create_node("foundation_publisher")
        pubs = []
        for name in MSG_NAMES:
            pub = node.create_publisher(msg_class("capsule_msgs", "msg", name),
                                        TOPIC_PREFIX + name, latched_qos())
            pub.publish(filled(name))
            pubs.append(pub)
        print(f"PUBLISHED {len(pubs)}", flush=True)
        rclpy.spin(node)
    except ExternalShutdownException:
        pass
    finally:
        rclpy.try_shutdown()
    return 0


def test_every_message_crosses_dds_between_processes_field_for_field(ros_procs) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    pub = ros_procs.start_python([__file__, "publish"], name="foundation publisher")
    pub.wait_for_line(rf"^PUBLISHED {len(MSG_NAMES)}$", timeout=30)

    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    received: dict[str, Any] = {}
    try:
        node = rclpy.create_node("foundation_subscriber", context=ctx)
        for name in MSG_NAMES:
            node.create_subscription(msg_class("capsule_msgs", "msg", name), TOPIC_PREFIX + name,
                                     lambda m, n=name: received.setdefault(n, m), latched_qos())
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        import time

        deadline = time.monotonic() + 20
        while len(received) < len(MSG_NAMES) and time.monotonic() < deadline and pub.alive:
            executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)

    assert sorted(received) == MSG_NAMES, f"publisher output:\n{pub.output()}"
    for name in MSG_NAMES:
        assert to_plain(received[name]) == to_plain(filled(name)), name
    assert pub.stop() == 0
    assert "STOPPED" in pub.lines


if __name__ == "__main__":
    if sys.argv[1:] == ["publish"]:
        try:
            publish_main()
        except KeyboardInterrupt:  # SIGINT from the test: the expected way to stop
            pass
        print("STOPPED", flush=True)
        sys.exit(0)
    sys.exit(f"usage: {sys.argv[0]} publish")
