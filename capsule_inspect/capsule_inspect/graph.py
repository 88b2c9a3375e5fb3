"""The inspector's shared graph module (ros2cli's `api`): the short-lived hidden node every
verb uses (`Ros`: discovery waits, service calls), name and type lookups, YAML input, QoS text.
The verbs live in one module per noun (topic, node, param, service, lifecycle); cli.py parses."""
from __future__ import annotations

import argparse
import os
import re
import time
from typing import Any, Callable

from capsule_params.cli import NegativeValues

from .convert import (ConversionError, TypeLookupError, from_dict, get_interface, parse_yaml, to_yaml,
                      type_name)

# Lists: gather discovery at least this long [s]. Measured here (Fast DDS, loopback): a new
# participant sees the others 0.04-2.7 s after it starts, each at its own time, so a list
# that stops at the first quiet moment misses nodes (ros2cli without its daemon does).
DEFAULT_SPIN_TIME = 3.0
DEFAULT_TIMEOUT = 5.0        # a named target must appear within this [s]
SETTLE_TIME = 0.3            # lists: ... and until the graph has not changed for this long
SETTLE_MAX = 2.0             # lists: ... but no longer than spin time + this (an empty graph)
DEFAULT_TRUNCATE = 16        # echo: arrays longer than this are abbreviated unless --full


class BadInput(Exception):
    """Exit 2 with this one line."""


class Refused(Exception):
    """Exit 1 with this one line: the request was well formed, the target said no."""


class _Parser(NegativeValues, argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage + line)
        raise BadInput(f"{message} (see {self.prog} --help)")


# --- the ROS side ------------------------------------------------------------------------------

class Ros:
    """A hidden node in a context of its own, spun by hand."""

    def __init__(self, domain_id: int | None, use_sim_time: bool = False) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions
        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        try:
            rclpy.init(context=self.ctx, domain_id=domain_id, args=[],
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # e.g. an invalid ROS_DOMAIN_ID in the environment
            raise BadInput(f"cannot start ROS: {str(exc).splitlines()[0]}") from None
        overrides = [Parameter("use_sim_time", value=True)] if use_sim_time else []
        self.node = rclpy.create_node(f"_capsule_inspect_{os.getpid()}", context=self.ctx,
                                      start_parameter_services=False, enable_rosout=False,
                                      use_global_arguments=False, parameter_overrides=overrides)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.domain_id = domain_id if domain_id is not None else int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
        self.t0 = time.monotonic()

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            if self.ctx.ok():
                self.rclpy.shutdown(context=self.ctx)

    def spin(self, seconds: float) -> None:
        """Run callbacks for `seconds` (at least one spin)."""
        end = time.monotonic() + seconds
        while True:
            self.executor.spin_once(timeout_sec=max(0.0, min(0.05, end - time.monotonic())))
            if time.monotonic() >= end:
                return

    def wait_for(self, pred: Callable[[], Any], timeout: float) -> Any:
        """Spin until pred() is truthy (returned) or the timeout passes (None)."""
        end = time.monotonic() + timeout
        while True:
            got = pred()
            if got:
                return got
            if time.monotonic() >= end:
                return None
            self.executor.spin_once(timeout_sec=0.05)

    def settle(self, spin_time: float, snapshot: Callable[[], Any]) -> Any:
        """Gather discovery for at least spin_time, until a node that is not hidden (other
        inspectors are) has been seen (first discovery takes up to ~1 s with Fast DDS here;
        a node's name arrives after its endpoints) and snapshot() has not changed for
        SETTLE_TIME; at most spin_time + SETTLE_MAX. Returns the last snapshot."""
        end_min = time.monotonic() + spin_time
        end_max = end_min + SETTLE_MAX
        last, since = snapshot(), time.monotonic()
        while True:
            now = time.monotonic()
            if now >= end_max or (now >= end_min and now - since >= SETTLE_TIME and self.visible_nodes()):
                return last
            self.executor.spin_once(timeout_sec=0.05)
            cur = snapshot()
            if cur != last:
                last, since = cur, time.monotonic()

    # --- graph
    def topics(self) -> dict[str, list[str]]:
        return {n: list(t) for n, t in self.node.get_topic_names_and_types()}

    def services(self) -> dict[str, list[str]]:
        return {n: list(t) for n, t in self.node.get_service_names_and_types()}

    def nodes(self) -> list[tuple[str, str]]:
        """(namespace, name) of every node but this one."""
        me = self.node.get_name()
        return sorted((ns, n) for n, ns in self.node.get_node_names_and_namespaces() if n != me)

    def visible_nodes(self) -> list[tuple[str, str]]:
        return [(ns, n) for ns, n in self.nodes() if not hidden(full_node_name(ns, n))]

    def find_topic(self, name: str, timeout: float) -> list[str]:
        types = self.wait_for(lambda: self.topics().get(name), timeout)
        if not types:
            raise BadInput(f"unknown topic {name}: not on the ROS graph of domain {self.domain_id} within "
                           f"{timeout:g} s (see ./capsule topic list)")
        return types

    def find_node(self, full: str, timeout: float) -> tuple[str, str]:
        ns, name = split_node_name(full)
        if not self.wait_for(lambda: (ns, name) in self.nodes(), timeout):
            raise BadInput(f"unknown node {full}: not on the ROS graph of domain {self.domain_id} within "
                           f"{timeout:g} s (see ./capsule node list)")
        return ns, name

    def find_service(self, name: str, timeout: float) -> list[str]:
        types = self.wait_for(lambda: self.services().get(name), timeout)
        if not types:
            raise BadInput(f"unknown service {name}: not on the ROS graph of domain {self.domain_id} within "
                           f"{timeout:g} s (see ./capsule service list)")
        return types

    def call(self, srv_type: type, name: str, request: Any, timeout: float) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            if not self.wait_for(client.service_is_ready, timeout):
                raise BadInput(f"service {name} ({type_name(srv_type)}) did not become available within {timeout:g} s")
            fut = client.call_async(request)
            if not self.wait_for(fut.done, timeout):
                raise Refused(f"service {name}: no response within {timeout:g} s")
            return fut.result()
        finally:
            self.node.destroy_client(client)


def split_node_name(full: str) -> tuple[str, str]:
    full = full if full.startswith("/") else "/" + full
    ns, _, name = full.rpartition("/")
    if not name or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise BadInput(f"invalid node name {full!r}: expected /namespace/name or name")
    return ns or "/", name


def full_node_name(ns: str, name: str) -> str:
    return f"{ns.rstrip('/')}/{name}"


def absolute(name: str, what: str = "topic") -> str:
    from rclpy.validate_full_topic_name import validate_full_topic_name
    full = name if name.startswith("/") else "/" + name
    try:
        validate_full_topic_name(full, is_service=(what == "service"))
    except Exception as exc:
        raise BadInput(f"invalid {what} name {name!r}: {str(exc).splitlines()[0]}") from None
    return full


def hidden(name: str) -> bool:
    return any(part.startswith("_") for part in name.split("/") if part)


def lookup(name: str, kind: str) -> type:
    try:
        return get_interface(name, kind)
    except TypeLookupError as exc:
        raise BadInput(str(exc)) from None


def check_type(given: str | None, graph_types: list[str], what: str, name: str, kind: str = "msg") -> type:
    """The class of the topic's / service's type; the given type must be one of the graph's."""
    if given is not None:
        cls = lookup(given, kind)
        full = type_name(cls)
        if graph_types and full not in graph_types:
            raise BadInput(f"{what} {name} has type {', '.join(graph_types)}, not {full}")
        return cls
    if len(graph_types) > 1:
        raise BadInput(f"{what} {name} has several types ({', '.join(graph_types)}): name one")
    return lookup(graph_types[0], kind)


def yaml_arg(text: str, what: str) -> Any:
    try:
        data = parse_yaml(text, what)
    except ConversionError as exc:
        raise BadInput(str(exc)) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise BadInput(f"{what} must be a YAML mapping of field: value, e.g. '{{data: true}}', got {text!r}")
    return data


def build(cls: type, data: dict, now: Callable[[], Any] | None = None) -> Any:
    try:
        return from_dict(cls, data, now=now)
    except ConversionError as exc:
        raise BadInput(str(exc)) from None


# --- QoS helpers -------------------------------------------------------------------------------

def hash_str(h: Any) -> str:
    """RIHS01_<hex>, as ros2cli prints a type hash."""
    value = getattr(h, "value", h)
    if isinstance(value, (bytes, bytearray)):
        return f"RIHS{getattr(h, 'version', 1):02d}_{bytes(value).hex()}"
    return str(h)


def qos_lines(q) -> list[str]:
    def inf(d) -> str:
        ns = d.nanoseconds
        return "Infinite" if ns in (0, 9223372036854775807) or ns >= 2**63 - 1 else f"{ns} nanoseconds"
    return [
        f"  Reliability: {q.reliability.name}",
        f"  History (Depth): {q.history.name}" + (f" ({q.depth})" if q.history.name == "KEEP_LAST" else ""),
        f"  Durability: {q.durability.name}",
        f"  Lifespan: {inf(q.lifespan)}",
        f"  Deadline: {inf(q.deadline)}",
        f"  Liveliness: {q.liveliness.name}",
        f"  Liveliness lease duration: {inf(q.liveliness_lease_duration)}",
    ]


def scalar_text(v: Any) -> str:
    text = to_yaml(v)
    return text[:-5] if text.endswith("\n...\n") else text.rstrip("\n")
