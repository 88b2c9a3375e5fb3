"""How the suite's nodes meet and part on the graph: producers start once the recorder is
matched, drain their lossless topics before they exit, and notice a second publisher of a topic
that should have one (two runs mixing on one domain).

Discovery must have matched a subscriber before a publisher's first message, or that message
never reaches it. The recorder prints `READY ...` once it has a subscription on every requested
topic; a producer then waits until each of its publishers counts the recorder among its
subscriptions (`wait_for_recorder`), and before exiting, until everything it published is
acknowledged (`wait_acked`).
"""
from __future__ import annotations

import os
import time
from typing import Callable, Iterable

from rclpy.duration import Duration

RECORDER_NODE = "capsule_recorder"    # the recorder's default node name (`record --node-name`)


def wait_for_subscribers(publishers: Iterable, count: int = 1,
                         timeout: float = 10.0, stop=None, settle: float = 0.2) -> list[str]:
    """Wait until every publisher has at least `count` subscriptions, at most `timeout` s
    (or until the `stop` threading.Event is set). Returns the topics still short of that
    (empty: all matched). Once matched, waits `settle` s more: the publisher's side of
    discovery may finish before the subscriber's, and a subscriber drops samples from a
    writer it does not know yet."""
    pubs = list(publishers)
    return _poll(lambda: [p.topic_name for p in pubs if p.get_subscription_count() < count],
                 timeout, stop, settle, 0.005)


def _poll(short_of, timeout: float, stop, settle: float, period: float) -> list[str]:
    """Call `short_of` every `period` s until it returns nothing (then wait `settle` s), the
    `timeout` passes or `stop` is set; its last answer."""
    end = time.monotonic() + timeout
    while True:
        short = short_of()
        if not short:
            if settle > 0:
                time.sleep(settle)
            return short
        if time.monotonic() >= end or (stop is not None and stop.is_set()):
            return short
        time.sleep(period)


def wait_for_recorder(node, publishers: Iterable, recorder: str = RECORDER_NODE,
                      timeout: float = 30.0, stop=None, settle: float = 0.2) -> list[str]:
    """Wait until the node named `recorder` subscribes to every one of `publishers` and is
    matched to it, at most `timeout` s (or until `stop`, a threading.Event, is set). Returns
    the topics still short (empty: the recorder gets everything from the first message).

    A subscription count alone cannot say that the recorder is among the subscribers (the
    controller and the simulator subscribe to each other's topics too): here the recorder
    must be in the graph's list of the topic's subscriptions, and the publisher matched to
    at least as many subscriptions as that list holds. Used by every producer of the suite
    when a run is recorded (simulator, controller, driver node, player)."""
    pubs = list(publishers)

    def short_of() -> list[str]:
        out = []
        for p in pubs:
            infos = node.get_subscriptions_info_by_topic(p.topic_name)
            if not any(i.node_name == recorder for i in infos) or \
                    p.get_subscription_count() < len(infos):
                out.append(p.topic_name)
        return out

    return _poll(short_of, timeout, stop, settle, 0.01)


def wait_acked(pubs, timeout: float, abort: Callable[[], bool] | None = None) -> list[str]:
    """Wait until every matched subscriber has acknowledged every message of each publisher in
    `pubs` (RELIABLE KEEP_ALL), within one deadline of `timeout` s for all of them (a dead
    subscriber costs it once); the names of the topics not acknowledged in time. A process
    that exits with samples in flight loses them, a tail no sequence gap shows. `abort`
    (checked every 0.1 s) gives up at once, on every publisher not yet acknowledged: a SIGKILLed
    reader stays matched until Fast DDS's participant lease runs out (a frozen controller killed
    by the demo cost the whole 10 s), and giving up one publisher at a time cost 0.1 s each
    (0.43 s from the second signal to the simulator's SUMMARY with five publishers)."""
    end = time.monotonic() + timeout
    late = []
    for pub in pubs:
        while pub.get_subscription_count():
            if abort is not None and abort():
                if not pub.wait_for_all_acked(Duration(seconds=0)):
                    late.append(pub.topic_name)
                break
            left = max(0.0, end - time.monotonic())
            if pub.wait_for_all_acked(Duration(seconds=min(left, 0.1) if abort is not None else left)):
                break
            if left <= 0.0:
                late.append(pub.topic_name)
                break
    return late


# What rmw names the node of an endpoint whose node has left the graph while its participant
# (the process's DDS side) is still there: a node destroyed before its process exits. Its
# publisher may still have messages in flight, so it is still a producer, but it has no name.
UNKNOWN_NAMESPACE = "_NODE_NAMESPACE_UNKNOWN_"
UNKNOWN_NAME = "_NODE_NAME_UNKNOWN_"
LEFT_NODE = "a publisher whose node has left the graph"


def node_path(namespace: str, name: str) -> str:
    """`/ns/name` of an endpoint's node, as `ros2 node list` prints it; LEFT_NODE for one whose
    node rmw no longer knows (never `_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_`)."""
    if namespace == UNKNOWN_NAMESPACE or name == UNKNOWN_NAME:
        return LEFT_NODE
    return f"{namespace.rstrip('/')}/{name}"


def second_publishers(node, topics: Iterable[str]) -> tuple[str, list[str]] | None:
    """The first of `topics` that has more than one publisher on the graph, with the publishing
    nodes' names; None when each has at most one. Such a topic should have one publisher per
    run, so a second one is another run on the same domain whose messages would mix with ours."""
    for topic in topics:
        if node.count_publishers(topic) < 2:
            continue
        infos = node.get_publishers_info_by_topic(topic)
        if len(infos) > 1:
            return topic, [node_path(i.node_namespace, i.node_name) for i in infos]
    return None


def conflict_text(topic: str, publishers: list[str], what: str) -> str:
    """The one CONFLICT line (simulator, driver node, recorder): the topic, its publishers and
    the domain, and what follows (`what`)."""
    return (f"CONFLICT: {len(publishers)} publishers of {topic} on ROS_DOMAIN_ID="
            f"{os.environ.get('ROS_DOMAIN_ID', '0')} ({', '.join(publishers)}): {what}")
