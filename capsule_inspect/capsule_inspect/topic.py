"""`topic list | info | hz | bw | echo | pub`, with ros2cli's output."""
from __future__ import annotations

import math
import re
import sys
import time
from collections import deque
from typing import Any

from capsule_graph import exits

from .convert import ConversionError, get_field, to_csv, to_dict, to_yaml, type_name
from .graph import (BadInput, Refused, Ros, absolute, build, check_type, hash_str, hidden, lookup,
                    qos_lines, scalar_text, yaml_arg)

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
    return exits.OK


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
    return exits.OK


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

    def report() -> None:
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
    return _every_second(ros, a.duration, report)


def _every_second(ros: Ros, duration: float, report) -> int:
    """Spin, calling `report()` every second of wall time and once at the end of `duration` s
    (0: until interrupted), as `ros2 topic hz` and `bw` print."""
    end = time.monotonic() + duration if duration else math.inf
    next_report = time.monotonic() + 1.0
    while True:
        ros.spin(max(0.0, min(next_report, end) - time.monotonic()))
        now = time.monotonic()
        if now >= next_report or now >= end:
            next_report = now + 1.0
            report()
        if now >= end:
            return exits.OK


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

    def report() -> None:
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
    return _every_second(ros, a.duration, report)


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
            out = scalar_text(d) + "\n---"
        print(out, flush=True)
        count[0] += 1
        if a.once:
            done[0] = True
    ros.node.create_subscription(cls, name, cb, qos)
    while not done[0]:
        ros.spin(0.1)
    return exits.OK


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
    take_over = _commander_check(ros, name, a.type, a.take_over, a.timeout)
    pub = ros.node.create_publisher(cls, name, qos)
    times = 1 if a.once else a.times
    wait_n = a.wait_matching_subscriptions if a.wait_matching_subscriptions is not None else (1 if times else 0)
    def matched() -> bool:
        # the type is checked again while waiting: a topic the graph did not have yet within the
        # first second (a loaded machine) has its type found here, and another type never matches
        me = ros.node.get_name()
        infos = ros.node.get_publishers_info_by_topic(name) + ros.node.get_subscriptions_info_by_topic(name)
        check_type(a.type, sorted({i.topic_type for i in infos if i.node_name != me}), "topic", name)
        return pub.get_subscription_count() >= wait_n
    if wait_n and not ros.wait_for(matched, a.timeout):
        raise BadInput(f"topic {name}: {pub.get_subscription_count()} subscription(s) matched within {a.timeout:g} s, "
                       f"waited for {wait_n} (-w 0 publishes regardless)")
    if take_over:   # matched first: our first message is the one the driver locks onto
        from std_srvs.srv import Trigger
        r = ros.call(Trigger, take_over, Trigger.Request(), a.timeout)
        print(f"take over: {r.message}", flush=True)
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
    return exits.OK


def _commander_check(ros: Ros, topic: str, msg_type: str, take_over: bool, timeout: float) -> str | None:
    """A coil driver (it serves <ns>/take_over beside <ns>/command) obeys one commander at a
    time (capsule_coil.commander): publishing to its command topic while another process does
    is refused here, before any message, unless the user asks to take over. Returns the
    take-over service to call, or None."""
    ns = topic.rsplit("/", 1)[0] or "/"
    service = f"{ns.rstrip('/')}/take_over"
    if type_name(lookup(msg_type, "msg")) != "capsule_msgs/msg/ExcitationCommand" \
            or not ros.wait_for(lambda: ros.node.get_subscriptions_info_by_topic(topic), timeout):
        return None
    # a coil's command topic with a reader: discovery shows the driver's services and names a
    # node after its endpoints, over up to seconds under load (a fixed 2 s missed it)
    if not ros.wait_for(lambda: service in ros.services(), timeout):
        return None
    # the driver itself says whether it has a commander (<ns>/commander): the graph of a fresh
    # process may not show the other commander yet (participants appear over up to ~2.7 s here)
    from std_srvs.srv import Trigger
    r = ros.call(Trigger, f"{ns.rstrip('/')}/commander", Trigger.Request(), timeout)
    if not r.success:
        return None   # nobody commands it: ours will be the first matched commander
    others = [r.message]
    if not take_over:
        raise Refused(f"{topic} already has a commander ({', '.join(others)}); its driver obeys one at a "
                      "time and would refuse these messages: --take-over to command it instead")
    return service
