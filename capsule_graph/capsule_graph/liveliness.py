"""How a required part of a run shows that it is alive (issue 23): DDS liveliness on `~/alive`,
so that a frozen part is found within about a second by a supervisor, whether or not a queue
has filled.

Each required part (controller, recorder, coil driver node) asserts liveliness on its node's
`~/alive` (qos.LIVELINESS: MANUAL_BY_TOPIC, so only the part's own loop asserts it and a stuck
loop lapses as a SIGSTOPped process does) every ALIVE_PERIOD; a watcher with the same lease
hears through rclpy's liveliness-changed event that it stopped. Measured here: a SIGSTOPped
publisher's 0.5 s lease lapsed 0.53 s after the stop; a clean exit is "gone", not "not alive".
The topic carries no message.
"""
from __future__ import annotations

import time

from .qos import LIVELINESS

ALIVE_PERIOD = 0.1       # [s] five assertions per lease: one late callback does not lapse it
ALIVE_TOPIC = "~/alive"


def alive_topic(node_fqn: str) -> str:
    """`~/alive` of the node `/ns/name`."""
    return f"{node_fqn.rstrip('/')}/alive"


class Heartbeat:
    """`~/alive` of `node`: `beat()` from the part's work loop (asserts at most every
    ALIVE_PERIOD), or `on_timer(node)` for a node spun by an executor (a steady-clock timer, so
    that a paused /clock does not read as a freeze)."""

    def __init__(self, node) -> None:
        from std_msgs.msg import Empty
        self.pub = node.create_publisher(Empty, ALIVE_TOPIC, LIVELINESS)
        self._next = 0.0

    def beat(self) -> None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + ALIVE_PERIOD
            self.pub.assert_liveliness()

    @classmethod
    def on_timer(cls, node) -> "Heartbeat":
        """The first assertion comes with the executor's first spin, not before: a node that
        blocks before it spins (waiting for the recorder) is not yet alive, rather than alive
        and then lapsed (under load a controller's wait read as a freeze)."""
        from rclpy.clock import Clock, ClockType
        hb = cls(node)
        node.create_timer(ALIVE_PERIOD, hb.pub.assert_liveliness, clock=Clock(clock_type=ClockType.STEADY_TIME))
        return hb
