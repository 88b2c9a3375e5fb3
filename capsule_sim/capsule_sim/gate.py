"""Bring-up of the simulator node: who must listen before its first message, and how long to
wait for them (a message published before a subscriber matched never reaches it)."""
from __future__ import annotations

import time

from capsule_msgs.msg import ControllerStatus
from rclpy.qos import ReliabilityPolicy

from capsule_graph import exits, qos
from capsule_graph import topics as T
from capsule_graph.handshake import wait_for_recorder
from capsule_graph.ros_time import to_seconds


def ready(node) -> bool:
    """The recorder and the required subscribers matched, the driver node there (coil.driver
    external), commanders held: True if the run may start."""
    if not wait_for_subscribers(node):
        return False
    if node.external and not wait_for_driver(node):
        return False
    hold_for_commanders(node)
    return True


def follow_progress(node) -> None:
    """Fast mode: a controller's /controller/status stamps (the model time it has taken in) count
    as its progress as its commands do (the endpoint's client_seen). A controller with nothing to command (idle: its driver
    not active) still reports every status_period, so it is not waited for, and
    fast_lead_timeout is left for a client that neither commands nor reports: a starved or
    frozen one (the supervisor's liveliness watch finds a frozen one), or one gone. Best effort:
    a status lost is only a later sign of the same progress."""
    if node.loop.fast:
        node._progress_sub = node.create_subscription(
            ControllerStatus, T.CONTROLLER_STATUS.name,
            lambda m: node.coil.client_seen(to_seconds(m.header.stamp)), qos.OBSERVER)


def hold_for_commanders(node) -> None:
    """Fast mode: a commanding client matched on /coil/command before the start has seen
    model time 0 at most, so the lead limit holds from t = 0 (for fast_lead_timeout, as for
    any client) rather than from its first command (else a probe's first command acted from
    0.4 s of model time on a loaded machine)."""
    if node.loop.fast and node._command_sub.get_publisher_count() > 0:
        with node.loop.wake:
            if node.coil.client_time < node.loop.runner.t:
                node.coil.client_time, node.coil.client_wall = node.loop.runner.t, time.monotonic()

def wait_for_driver(node) -> bool:
    """coil.driver external: until a driver node publishes /coil/applied and hears /clock (else
    the first chunks would be zero force for nothing); bounded by subscriber_timeout."""
    timeout = node.config["subscriber_timeout"]
    node.get_logger().info("coil external: waiting for a driver node on /coil/applied and /clock")

    def missing() -> list[str]:
        # matched on our side, both ways: pieces published before the driver's writer matched
        # our reader never arrive (the first chunks starved a live driver under load)
        return [] if node._applied_sub.get_publisher_count() and node.clock_pub.get_subscription_count() \
            else ["a coil driver node"]
    return _wait_matched(node, missing, timeout, lambda short: short[0])


def lossless_subscribers(node, pub) -> int:
    """Matched subscribers that count for required_subscribers: the RELIABLE ones (an
    observer, the live view, is BEST_EFFORT and must not stand in for the controller)."""
    observers = sum(1 for i in node.get_subscriptions_info_by_topic(pub.topic_name)
                    if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT)
    return pub.get_subscription_count() - observers

def wait_for_subscribers(node) -> bool:
    stop = node.loop.stop_requested
    rec = node.config["wait_for_recorder"]
    if rec:
        pubs = [node.state_pub, node.batch_pub, node.events_pub, node.clock_pub,
                # coil.driver external: /coil/status and /coil/applied are the driver node's
                *([] if node.external else [node.coil.status_pub, node.applied_pub])]
        node.get_logger().info(f"waiting for the recorder {rec} on every published topic")
        timeout = node.config["subscriber_timeout"] or 1e9
        short = wait_for_recorder(node, pubs, rec, timeout=timeout, stop=stop)
        if stop.is_set():
            return False
        if short:
            node.get_logger().info(f"gave up after {timeout:g} s waiting for the recorder {rec} on {', '.join(short)}")
            node.loop.exit_code = exits.FAILED
            return False
    n = node.config["required_subscribers"]
    if n <= 0:
        return True
    by_topic = {T.STATE.relative: node.state_pub, T.STATE_BATCH.relative: node.batch_pub,
                T.EVENTS.relative: node.events_pub, T.COIL_STATUS.relative: getattr(node.coil, "status_pub", None),
                T.CLOCK.relative: node.clock_pub}
    pubs = [p for p in (by_topic[t.lstrip("/")] for t in node.config["required_topics"]) if p is not None]
    timeout = node.config["subscriber_timeout"]
    node.get_logger().info(f"waiting for {n} subscriber(s) on " + ", ".join(p.topic_name for p in pubs))

    def missing() -> list[str] | None:
        if node.conflict():
            node.loop.request_stop(drain=True)
            return None
        short = [p.topic_name for p in pubs if lossless_subscribers(node, p) < n]
        # a commander the graph shows but our /coil/command reader has not matched yet would
        # lose its first commands (published before the match): wait for it too
        if node._command_sub.get_publisher_count() < node.count_publishers(T.COIL_COMMAND.name):
            short.append(f"{node._command_sub.topic_name} (a commanding client not matched yet)")
        return short
    return _wait_matched(node, missing, timeout, lambda short: "subscribers on " + ", ".join(short))


def _wait_matched(node, missing, timeout: float, what) -> bool:
    """Poll `missing()` (what is not matched yet; None: give up now) every 10 ms until nothing
    is, then 0.2 s more (for the other side of discovery to match us too): True. False on a
    stop, or after `timeout` s (0: none), saying `what(missing)` and setting the exit code."""
    start = time.monotonic()
    while not node.loop.stop_requested.is_set():
        short = missing()
        if short is None:
            return False
        if not short:
            time.sleep(0.2)
            return True
        if timeout and time.monotonic() - start > timeout:
            node.get_logger().info(f"gave up after {timeout:g} s waiting for {what(short)}")
            node.loop.exit_code = exits.FAILED
            return False
        time.sleep(0.01)
    return False
