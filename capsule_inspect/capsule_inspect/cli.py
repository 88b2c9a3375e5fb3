"""`./capsule topic|node|param|service|lifecycle ...`: the ros2cli verbs a user reaches for
first, for a pip-installed suite where ros2cli does not exist. Output follows ros2cli's
(`ros2 topic hz` lines, `ros2 param get` labels, YAML documents separated by `---`), so habits
and scripts carry over.

Discovery is the suite's: loopback only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set
otherwise), the domain from ROS_DOMAIN_ID or `--domain-id N`. Each command is a short-lived
hidden node (`_capsule_inspect_<pid>`, not listed by `node list`) that waits for discovery:
lists gather for `--spin-time` (and until the graph stops changing), a named topic, node or
service is waited for up to `--timeout` seconds.

Exit codes: 0 ok (a streaming command stopped by Ctrl-C included); 1 the target refused (a
parameter set or a lifecycle transition that the node rejected); 2 bad input (unknown topic,
node, service or type, malformed YAML, a type that does not match the topic, bad options),
printed as one line on stderr.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from collections import deque
from typing import Any, Callable

from .convert import (ConversionError, TypeLookupError, from_dict, get_field, get_interface,
                      parse_yaml, to_csv, to_dict, to_yaml, type_name)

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


class _Parser(argparse.ArgumentParser):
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


# --- topic -------------------------------------------------------------------------------------

def topic_list(ros: Ros, a) -> int:
    ros.settle(a.spin_time, lambda: (ros.topics(), ros.nodes()))
    topics = ros.topics()
    for name in sorted(topics):
        if hidden(name) and not a.include_hidden_topics:
            continue
        print(f"{name} [{', '.join(topics[name])}]" if a.show_types else name)
    if a.count_topics:
        print(len(topics))
    return 0


def topic_info(ros: Ros, a) -> int:
    name = absolute(a.topic)
    types = ros.find_topic(name, a.timeout)
    # endpoints of other participants arrive at their own time: gather like a list
    ros.settle(a.spin_time, lambda: (len(ros.node.get_publishers_info_by_topic(name)),
                                               len(ros.node.get_subscriptions_info_by_topic(name))))
    pubs = [i for i in ros.node.get_publishers_info_by_topic(name) if i.node_name != ros.node.get_name()]
    subs = [i for i in ros.node.get_subscriptions_info_by_topic(name) if i.node_name != ros.node.get_name()]
    print(f"Type: {', '.join(types)}")
    if a.verbose:
        print()
    for label, infos in (("Publisher", pubs), ("Subscription", subs)):
        print(f"{label} count: {len(infos)}")
        if not a.verbose:
            continue
        print()
        for i in infos:
            print(f"Node name: {i.node_name}")
            print(f"Node namespace: {i.node_namespace}")
            print(f"Topic type: {i.topic_type}")
            print(f"Topic type hash: {hash_str(i.topic_type_hash)}")
            print(f"Endpoint type: {i.endpoint_type.name}")
            print(f"GID: {'.'.join(f'{b:02x}' for b in i.endpoint_gid)}")
            print("QoS profile:")
            print("\n".join(qos_lines(i.qos_profile)))
            print()
    return 0


def _subscribe_target(ros: Ros, a, depth: int, observer: bool = False):
    """(name, message class, subscription QoS) for hz / bw / echo. `observer` (hz, bw): BEST_EFFORT,
    as ros2cli's hz and bw subscribe (qos_profile_sensor_data), so that measuring a rate never
    holds back the publisher it measures (the suite's lossless topics are RELIABLE KEEP_ALL:
    a reliable reader that falls behind makes the simulator's publish wait)."""
    name = absolute(a.topic)
    given = getattr(a, "type", None)
    if given is not None:
        cls = lookup(given, "msg")  # bad type: refused before waiting for the graph
        types = ros.wait_for(lambda: ros.topics().get(name), a.timeout) or []
        if not types:
            print(f"WARNING: topic {name} does not appear to be published yet: waiting", file=sys.stderr, flush=True)
        cls = check_type(given, types, "topic", name)
    else:
        types = ros.find_topic(name, a.timeout)
        cls = check_type(None, types, "topic", name)
    infos = ros.wait_for(lambda: ros.node.get_publishers_info_by_topic(name), 0.5) or []
    from capsule_graph.qos import adapted
    qos = adapted([i.qos_profile for i in infos], history="keep_last", depth=depth)
    if observer:
        from rclpy.qos import ReliabilityPolicy
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return name, cls, qos


def _received_wall(info: Any) -> float:
    ts = info.get("received_timestamp", 0) if isinstance(info, dict) else 0
    return ts * 1e-9 if ts else time.time()


def topic_hz(ros: Ros, a) -> int:
    name, cls, qos = _subscribe_target(ros, a, depth=max(1000, min(a.window, 10000)), observer=True)
    fields = cls.get_fields_and_field_types()
    use_stamp = a.use_sim_time and fields.get("header") == "std_msgs/Header"
    times: deque[float] = deque(maxlen=a.window + 1)
    new = [0]
    clock = ros.node.get_clock()

    if use_stamp:
        def cb(msg, info=None):
            s = msg.header.stamp
            times.append(s.sec + s.nanosec * 1e-9)
            new[0] += 1
        raw = False
    elif a.use_sim_time:
        def cb(msg, info=None):
            times.append(clock.now().nanoseconds * 1e-9)
            new[0] += 1
        raw = True
    else:
        def cb(msg, info):
            times.append(_received_wall(info))
            new[0] += 1
        raw = True
    ros.node.create_subscription(cls, name, cb, qos, raw=raw)
    what = ("sim time (header.stamp)" if use_stamp else "sim time (/clock)" if a.use_sim_time
            else "wall time (middleware receive stamps)")
    print(f"# {name}: rate in {what}", file=sys.stderr, flush=True)
    end = time.monotonic() + a.duration if a.duration else math.inf
    next_report = time.monotonic() + 1.0
    while True:
        ros.spin(max(0.0, min(next_report, end) - time.monotonic()))
        now = time.monotonic()
        if now >= next_report or now >= end:
            next_report = now + 1.0
            if new[0] == 0:
                print("no new messages", flush=True)
            elif len(times) >= 2:
                t = list(times)
                periods = [b - a_ for a_, b in zip(t, t[1:])]
                mean = (t[-1] - t[0]) / len(periods)
                std = math.sqrt(sum((p - mean) ** 2 for p in periods) / len(periods))
                rate = 1.0 / mean if mean > 0 else math.inf
                print(f"average rate: {rate:.3f}\n\tmin: {min(periods):.6f}s max: {max(periods):.6f}s "
                      f"std dev: {std:.5f}s window: {len(periods)}", flush=True)
            new[0] = 0
        if now >= end:
            return 0


def _size_str(n: float) -> str:
    if n < 1000:
        return f"{n:.2f} B"
    if n < 1e6:
        return f"{n / 1e3:.2f} KB"
    return f"{n / 1e6:.2f} MB"


def topic_bw(ros: Ros, a) -> int:
    name, cls, qos = _subscribe_target(ros, a, depth=max(1000, a.window), observer=True)
    samples: deque[tuple[float, int]] = deque(maxlen=a.window)
    new = [0]

    def cb(msg, info):
        samples.append((_received_wall(info), len(msg)))
        new[0] += 1
    ros.node.create_subscription(cls, name, cb, qos, raw=True)
    print(f"Subscribed to [{name}]", flush=True)
    end = time.monotonic() + a.duration if a.duration else math.inf
    next_report = time.monotonic() + 1.0
    while True:
        ros.spin(max(0.0, min(next_report, end) - time.monotonic()))
        now = time.monotonic()
        if now >= next_report or now >= end:
            next_report = now + 1.0
            if new[0] == 0 or len(samples) < 2:
                print("no new messages" if new[0] == 0 else f"{len(samples)} message(s): not enough for a rate", flush=True)
            else:
                s = list(samples)
                span = s[-1][0] - s[0][0]
                sizes = [n for _, n in s]
                total = sum(sizes[1:])  # bytes that arrived over the span
                bw = total / span if span > 0 else math.inf
                print(f"{_size_str(bw)}/s from {len(s)} messages\n\tMessage size mean: {_size_str(sum(sizes) / len(sizes))} "
                      f"min: {_size_str(min(sizes))} max: {_size_str(max(sizes))}", flush=True)
            new[0] = 0
        if now >= end:
            return 0


def _scalar_text(v: Any) -> str:
    text = to_yaml(v)
    return text[:-5] if text.endswith("\n...\n") else text.rstrip("\n")


def topic_echo(ros: Ros, a) -> int:
    name, cls, qos = _subscribe_target(ros, a, depth=10)
    truncate = None if a.full else a.truncate_length
    if a.field:  # check the path against the type before anything arrives
        try:
            get_field(to_dict(cls()), a.field)
        except ConversionError as exc:
            if not re.search(r"\.\d+(\.|$)", a.field):  # list items exist only in real messages
                raise BadInput(f"{type_name(cls)}: {exc}") from None
    count = [0]
    done = [False]

    def cb(msg):
        if done[0]:
            return
        d = to_dict(msg, truncate)
        if a.field:
            try:
                d = get_field(d, a.field)
            except ConversionError as exc:
                print(f"# {exc}", file=sys.stderr)
                return
        if a.csv:
            out = to_csv(d)
        elif isinstance(d, (dict, list)):
            out = to_yaml(d).rstrip("\n") + "\n---"
        else:
            out = _scalar_text(d) + "\n---"
        print(out, flush=True)
        count[0] += 1
        if a.once:
            done[0] = True
    ros.node.create_subscription(cls, name, cb, qos)
    while not done[0]:
        ros.spin(0.1)
    return 0


def topic_pub(ros: Ros, a) -> int:
    from rclpy.duration import Duration
    from capsule_graph.qos import serving
    name = absolute(a.topic)
    cls = lookup(a.type, "msg")
    data = yaml_arg(a.values, "message")
    build(cls, data, now=lambda: ros.node.get_clock().now().to_msg())  # refuse bad values first
    types = ros.wait_for(lambda: ros.topics().get(name), min(a.timeout, 1.0)) or []
    check_type(a.type, types, "topic", name)
    subs = ros.node.get_subscriptions_info_by_topic(name)
    qos = serving([s.qos_profile for s in subs], depth=10)
    pub = ros.node.create_publisher(cls, name, qos)
    times = 1 if a.once else a.times
    wait_n = a.wait_matching_subscriptions if a.wait_matching_subscriptions is not None else (1 if times else 0)
    if wait_n and not ros.wait_for(lambda: pub.get_subscription_count() >= wait_n, a.timeout):
        raise BadInput(f"topic {name}: {pub.get_subscription_count()} subscription(s) matched within {a.timeout:g} s, "
                       f"waited for {wait_n} (-w 0 publishes regardless)")
    print("publisher: beginning loop", flush=True)
    period = 1.0 / a.rate if a.rate > 0 else 0.0
    n = 0
    next_t = time.monotonic()
    while times is None or n < times:
        msg = build(cls, data, now=lambda: ros.node.get_clock().now().to_msg())
        pub.publish(msg)
        n += 1
        if a.print_nth and n % a.print_nth == 0:
            print(f"publishing #{n}: {msg!r}\n", flush=True)
        if times is not None and n >= times:
            break
        next_t += period
        ros.spin(max(0.0, next_t - time.monotonic()))
    pub.wait_for_all_acked(Duration(seconds=a.timeout))
    ros.spin(a.keep_alive)
    return 0


# --- node --------------------------------------------------------------------------------------

def node_list(ros: Ros, a) -> int:
    nodes = ros.settle(a.spin_time, ros.nodes)
    names = sorted({full_node_name(ns, n) for ns, n in nodes if a.all or not hidden(full_node_name(ns, n))})
    if a.count_nodes:
        print(len(names))
        return 0
    for n in names:
        print(n)
    return 0


def node_info(ros: Ros, a) -> int:
    ns, name = ros.find_node(a.node, a.timeout)
    n = ros.node

    def snapshot():
        return (sorted(map(tuple, n.get_subscriber_names_and_types_by_node(name, ns))),
                sorted(map(tuple, n.get_publisher_names_and_types_by_node(name, ns))),
                sorted(map(tuple, n.get_service_names_and_types_by_node(name, ns))),
                sorted(map(tuple, n.get_client_names_and_types_by_node(name, ns))))
    ros.settle(min(a.spin_time, 0.5), lambda: repr(snapshot()))  # one participant: all at once
    subs, pubs, srvs, clis = snapshot()

    def split_actions(entries):
        plain, actions = [], {}
        for topic, types in entries:
            m = re.fullmatch(r"(.*)/_action/(send_goal|cancel_goal|get_result|feedback|status)", topic)
            if m:
                t = types[0].rsplit("_", 1)[0].replace("/srv/", "/action/").replace("/msg/", "/action/")
                if m.group(2) == "send_goal":
                    actions[m.group(1)] = t
            elif a.include_hidden or not hidden(topic):
                plain.append((topic, types))
        return plain, sorted(actions.items())
    subs, _ = split_actions(subs)
    pubs, _ = split_actions(pubs)
    srvs, action_servers = split_actions(srvs)
    clis, action_clients = split_actions(clis)
    print(full_node_name(ns, name))
    for title, entries in (("Subscribers", subs), ("Publishers", pubs), ("Service Servers", srvs),
                           ("Service Clients", clis)):
        print(f"  {title}:")
        for topic, types in entries:
            print(f"    {topic}: {', '.join(types)}")
    for title, entries in (("Action Servers", action_servers), ("Action Clients", action_clients)):
        print(f"  {title}:")
        for topic, t in entries:
            print(f"    {topic}: {t}")
    return 0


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
    return 0


def _get_values(ros: Ros, a, names: list[str]):
    from rcl_interfaces.srv import GetParameters
    resp, full = _param_service(ros, a, "get_parameters", GetParameters, GetParameters.Request(names=names))
    return list(resp.values), full


def param_get(ros: Ros, a) -> int:
    values, full = _get_values(ros, a, [a.name])
    if not values or values[0].type == 0:
        raise BadInput(f"node {full} has no parameter {a.name!r} (see ./capsule param list {full})")
    v = param_value(values[0])
    text = _scalar_text(v) if not isinstance(v, list) else repr(v)
    if isinstance(v, bool):
        text = "True" if v else "False"  # what ros2cli prints
    elif isinstance(v, str):
        text = v
    print(text if a.hide_type else f"{PARAM_LABELS[values[0].type]} {text}")
    return 0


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
    return 0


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
    return 0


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
    return 0


# --- service -----------------------------------------------------------------------------------

def service_list(ros: Ros, a) -> int:
    ros.settle(a.spin_time, lambda: (ros.services(), ros.nodes()))
    services = ros.services()
    names = sorted(n for n in services if a.include_hidden_services or not hidden(n))
    if a.count_services:
        print(len(names))
        return 0
    for n in names:
        print(f"{n} [{', '.join(services[n])}]" if a.show_types else n)
    return 0


def service_type(ros: Ros, a) -> int:
    name = absolute(a.service, "service")
    for t in ros.find_service(name, a.timeout):
        print(t)
    return 0


def service_call(ros: Ros, a) -> int:
    name = absolute(a.service, "service")
    cls = lookup(a.type, "srv")
    data = yaml_arg(a.values, "request")
    now = lambda: ros.node.get_clock().now().to_msg()  # noqa: E731
    request = build(cls.Request, data, now=now)
    types = ros.find_service(name, a.timeout)
    check_type(a.type, types, "service", name, "srv")
    print(f"requester: making request: {request!r}\n", flush=True)
    response = ros.call(cls, name, request, a.timeout)
    print("response:")
    print(to_yaml(to_dict(response)), end="", flush=True)
    return 0


# --- lifecycle ---------------------------------------------------------------------------------

def _lifecycle_service(ros: Ros, a, suffix: str) -> str:
    ns, name = ros.find_node(a.node, a.timeout)
    full = full_node_name(ns, name)
    service = f"{full}/{suffix}"
    if not ros.wait_for(lambda: service in ros.services(), a.timeout):
        raise BadInput(f"node {full} is not a lifecycle node ({service} not found)")
    return service


def lifecycle_nodes(ros: Ros, a) -> int:
    services = ros.settle(a.spin_time, ros.services)
    nodes = sorted(s[: -len("/get_state")] for s, t in services.items()
                   if s.endswith("/get_state") and "lifecycle_msgs/srv/GetState" in t)
    for n in nodes:
        print(n)
    return 0


def _state(ros: Ros, a):
    from lifecycle_msgs.srv import GetState
    return ros.call(GetState, _lifecycle_service(ros, a, "get_state"), GetState.Request(), a.timeout).current_state


def _transitions(ros: Ros, a, all_: bool = False):
    from lifecycle_msgs.srv import GetAvailableTransitions
    suffix = "get_transition_graph" if all_ else "get_available_transitions"
    srv = _lifecycle_service(ros, a, suffix)
    return list(ros.call(GetAvailableTransitions, srv, GetAvailableTransitions.Request(), a.timeout).available_transitions)


def lifecycle_get(ros: Ros, a) -> int:
    s = _state(ros, a)
    print(f"{s.label} [{s.id}]")
    return 0


def lifecycle_list(ros: Ros, a) -> int:
    for t in _transitions(ros, a, a.all):
        print(f"- {t.transition.label} [{t.transition.id}]\n\tStart: {t.start_state.label}\n\tGoal: {t.goal_state.label}")
    return 0


def lifecycle_set(ros: Ros, a) -> int:
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    available = _transitions(ros, a)
    want = a.transition.strip()
    match = [t for t in available if t.transition.label == want or (want.isdigit() and t.transition.id == int(want))]
    if not match:
        state = _state(ros, a)
        offer = ", ".join(f"{t.transition.label} [{t.transition.id}]" for t in available) or "none"
        raise BadInput(f"transition {want!r} is not available in state {state.label} [{state.id}]; available: {offer}")
    t = match[0].transition
    srv = _lifecycle_service(ros, a, "change_state")
    resp = ros.call(ChangeState, srv, ChangeState.Request(transition=Transition(id=t.id, label=t.label)), a.timeout)
    if not resp.success:
        raise Refused("Transitioning failed")
    print("Transitioning successful")
    return 0


# --- argument parsing --------------------------------------------------------------------------

def _positive(kind):
    def conv(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not v > 0 or (isinstance(v, float) and not math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be > 0: {text!r}")
        return v
    return conv


def _nonneg(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return v


def _domain(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if not 0 <= v <= 232:
        raise argparse.ArgumentTypeError(f"{v} is outside 0..232")
    return v


def build_parser(cmd: str) -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    g = common.add_argument_group("discovery")
    g.add_argument("--domain-id", type=_domain, metavar="N",
                   help="ROS domain of the run (default: $ROS_DOMAIN_ID, else 0); a demo prints its domain")
    g.add_argument("--spin-time", type=_nonneg, default=DEFAULT_SPIN_TIME, metavar="S",
                   help=f"lists: gather discovery at least this long (default {DEFAULT_SPIN_TIME:g} s: "
                        "participants on this machine are discovered up to ~3 s after start)")
    g.add_argument("--timeout", type=_positive(float), default=DEFAULT_TIMEOUT, metavar="S",
                   help=f"wait this long for a named topic/node/service or a response (default {DEFAULT_TIMEOUT:g} s)")

    top = _Parser(prog=f"./capsule {cmd}", description=f"ros2 {cmd}, for a suite installed from pip")
    sub = top.add_subparsers(dest="verb", metavar="VERB", parser_class=_Parser)
    sub.required = True

    def verb(name: str, func, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, parents=[common], help=help_, description=help_)
        p.set_defaults(func=func)
        return p

    if cmd == "topic":
        p = verb("list", topic_list, "topics on the graph (like ros2 topic list)")
        p.add_argument("-t", "--show-types", action="store_true", help="append each topic's type")
        p.add_argument("-c", "--count-topics", action="store_true", help="print the number of topics at the end")
        p.add_argument("--include-hidden-topics", action="store_true")
        p = verb("info", topic_info, "a topic's type, publishers and subscribers (-v: nodes, QoS)")
        p.add_argument("topic")
        p.add_argument("-v", "--verbose", action="store_true", help="every endpoint with its node and QoS")
        p = verb("hz", topic_hz, "publishing rate, min/max/std of the period (every second)")
        p.add_argument("topic")
        p.add_argument("type", nargs="?", help="message type (default: the topic's)")
        p.add_argument("--window", "-w", type=_positive(int), default=10000, metavar="N",
                       help="periods the statistics are over (default 10000)")
        p.add_argument("--use-sim-time", action="store_true",
                       help="rate in sim time: from header.stamp when the type has one, else from /clock")
        p.add_argument("--duration", type=_positive(float), metavar="S", help="stop after S seconds (default: Ctrl-C)")
        p = verb("bw", topic_bw, "bandwidth used by a topic (every second)")
        p.add_argument("topic")
        p.add_argument("type", nargs="?")
        p.add_argument("--window", "-w", type=_positive(int), default=100, metavar="N",
                       help="messages the statistics are over (default 100)")
        p.add_argument("--duration", type=_positive(float), metavar="S", help="stop after S seconds (default: Ctrl-C)")
        p = verb("echo", topic_echo, "print messages as YAML documents (---), or CSV lines")
        p.add_argument("topic")
        p.add_argument("type", nargs="?", help="message type (default: the topic's; if given, must match)")
        p.add_argument("--once", action="store_true", help="print one message and exit")
        p.add_argument("--field", metavar="A.B", help="print only this field (list items by index: events.0.t)")
        p.add_argument("--csv", action="store_true", help="one comma-separated line of leaf values per message")
        p.add_argument("--full", action="store_true", help="print arrays whole")
        p.add_argument("--truncate-length", "-l", type=_positive(int), default=DEFAULT_TRUNCATE, metavar="N",
                       help=f"arrays longer than N: the first N items, then '...' (default {DEFAULT_TRUNCATE})")
        p = verb("pub", topic_pub, "publish a message given as YAML (1 Hz until Ctrl-C, or --once / -t N)")
        p.add_argument("topic")
        p.add_argument("type", help="message type, pkg/msg/Type or pkg/Type")
        p.add_argument("values", nargs="?", default="{}", help="YAML mapping of field: value ('now'/'auto' stamps)")
        p.add_argument("-r", "--rate", type=_positive(float), default=1.0, metavar="HZ", help="publishing rate (default 1)")
        p.add_argument("-1", "--once", action="store_true", help="publish once and exit")
        p.add_argument("-t", "--times", type=_positive(int), metavar="N", help="publish N times and exit")
        p.add_argument("-w", "--wait-matching-subscriptions", type=int, metavar="N",
                       help="wait for N matched subscriptions before publishing (default 1 with --once/-t, else 0)")
        p.add_argument("-p", "--print", dest="print_nth", type=int, default=1, metavar="N",
                       help="print every N-th published message (0: none)")
        p.add_argument("--keep-alive", type=_nonneg, default=0.1, metavar="S",
                       help="stay on the graph this long after the last message (default 0.1 s)")
    elif cmd == "node":
        p = verb("list", node_list, "nodes on the graph")
        p.add_argument("-a", "--all", action="store_true", help="also hidden nodes (names starting with _)")
        p.add_argument("-c", "--count-nodes", action="store_true", help="only the number of nodes")
        p = verb("info", node_info, "a node's subscribers, publishers, services and actions")
        p.add_argument("node")
        p.add_argument("--include-hidden", action="store_true")
    elif cmd == "param":
        p = verb("list", param_list, "a node's parameter names")
        p.add_argument("node")
        p.add_argument("--filter", metavar="REGEX", help="only names matching")
        p.add_argument("--param-type", action="store_true", help="print each parameter's type")
        p = verb("get", param_get, "a parameter's value")
        p.add_argument("node")
        p.add_argument("name")
        p.add_argument("--hide-type", action="store_true", help="print the value alone")
        p = verb("set", param_set, "set a parameter (the node enforces its ranges; a refusal exits 1)")
        p.add_argument("node")
        p.add_argument("name")
        p.add_argument("value", help="YAML value: 0.5, true, text, [1, 2]")
        p = verb("dump", param_dump, "every parameter of a node as a params file (YAML)")
        p.add_argument("node")
        p = verb("describe", param_describe, "a parameter's type, description and range")
        p.add_argument("node")
        p.add_argument("name")
    elif cmd == "service":
        p = verb("list", service_list, "services on the graph")
        p.add_argument("-t", "--show-types", action="store_true")
        p.add_argument("-c", "--count-services", action="store_true")
        p.add_argument("--include-hidden-services", action="store_true")
        p = verb("type", service_type, "a service's type")
        p.add_argument("service")
        p = verb("call", service_call, "call a service with a request given as YAML; print the response as YAML")
        p.add_argument("service")
        p.add_argument("type", help="service type, pkg/srv/Type or pkg/Type")
        p.add_argument("values", nargs="?", default="{}", help="YAML mapping of request field: value")
    elif cmd == "lifecycle":
        p = verb("nodes", lifecycle_nodes, "nodes with lifecycle services")
        p = verb("get", lifecycle_get, "a lifecycle node's current state")
        p.add_argument("node")
        p = verb("list", lifecycle_list, "transitions available now (-a: every transition)")
        p.add_argument("node")
        p.add_argument("-a", "--all", action="store_true")
        p = verb("set", lifecycle_set, "trigger a transition by label or id (a refused transition exits 1)")
        p.add_argument("node")
        p.add_argument("transition")
    else:
        raise ValueError(cmd)
    return top


STREAMING = {("topic", "hz"), ("topic", "bw"), ("topic", "echo"), ("topic", "pub")}


def main(argv: list[str]) -> int:
    cmd = argv[0] if argv else "topic"
    prog = f"./capsule {cmd}"
    args = None
    try:
        parser = build_parser(cmd)
        args = parser.parse_args(argv[1:])
        prog = f"{prog} {args.verb}"
        if getattr(args, "once", False) and getattr(args, "times", None):
            raise BadInput("--once and --times exclude each other")
        ros = Ros(args.domain_id, use_sim_time=getattr(args, "use_sim_time", False))
        try:
            return int(args.func(ros, args) or 0)
        finally:
            ros.close()
    except BadInput as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    except Refused as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0 if args is not None and (cmd, args.verb) in STREAMING else 130
    except BrokenPipeError:  # `topic echo ... | head`
        sys.stderr.close()
        return 0
