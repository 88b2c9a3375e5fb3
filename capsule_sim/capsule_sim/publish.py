"""Publishing on the simulator's RELIABLE KEEP_ALL topics with their back-pressure: a subscriber
that is behind slows the run; one that stops acknowledging is given up (a required one fails
the run) rather than freezing the model."""
from __future__ import annotations

import time

from rclpy._rclpy_pybind11 import RCLError


def publish(node, pub, msg) -> None:
    """Publish on a RELIABLE KEEP_ALL topic. When a subscriber is behind and the history is
    full for Fast DDS's max_blocking_time, rcl reports an error and the sample was not
    taken: that is back-pressure, so wait and offer it again (a second Ctrl-C gives up)."""
    topic, loop = pub.topic_name, node.loop
    if topic in node.stuck:
        return  # a subscriber stopped acknowledging: no longer published (said so once)
    t_block = None
    while True:
        try:
            pub.publish(msg)
            if t_block is not None:
                loop.max_stall = max(loop.max_stall, time.monotonic() - t_block)
            return
        except RCLError:
            loop.counts["blocked"] += 1
            now = time.monotonic()
            if t_block is None:
                t_block = now
            if loop.stop_requested.is_set() and not loop.drain:
                loop.counts["dropped"] += 1
                return
            if now - t_block > node.config["publish_timeout"]:
                give_up(node, pub, now - t_block)
                return

def is_required(config, topic: str, subs: str) -> bool:
    """A topic whose subscriber the run needs: a required topic, or one the recorder
    (wait_for_recorder) is among the subscribers (`subs`, their names) of."""
    return (topic.lstrip("/") in [t.lstrip("/") for t in config["required_topics"]]
            and config["required_subscribers"] > 0) \
        or bool(config["wait_for_recorder"] and config["wait_for_recorder"] in subs)


def give_up(node, pub, stalled: float) -> None:
    """A lossless subscriber has not acknowledged for publish_timeout (dead, stuck): stop
    publishing that topic rather than freeze the model; a required topic fails the run."""
    topic = pub.topic_name
    node.stuck.add(topic)
    node.loop.max_stall = max(node.loop.max_stall, stalled)
    node.loop.counts["dropped"] += 1
    subs = ", ".join(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in
                     node.get_subscriptions_info_by_topic(topic)) or "none left"
    required = is_required(node.config, topic, subs)
    node.get_logger().info(f"{topic}: publish blocked {stalled:.2f} s (publish_timeout {node.config['publish_timeout']:g} s): "
        f"a subscriber is not acknowledging (dead or stuck; subscribers: {subs}); stopped publishing {topic}"
        + ("; it is a required topic: ending the run as FAILED" if required else ""))
    if required:
        node.loop.fail()
        node.loop.request_stop(drain=True)
