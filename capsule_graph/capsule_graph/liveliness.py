"""How a required part of a run shows that it is alive (issue 23): DDS liveliness on `~/alive`,
so that a frozen part is found within about a second by a supervisor, whether or not a queue
has filled.

Each required part (controller, recorder, coil driver node) has a publisher on its node's
`~/alive` (`announce(node)`) with AUTOMATIC liveliness (qos.LIVELINESS): Fast DDS asserts it
from its own native thread, every 2/3 of the lease (rmw_fastrtps's announcement period), so a
part is alive while its process runs, with no Python in the way. A watcher with the same lease
hears through rclpy's liveliness-changed event that it stopped: a SIGSTOPped part lapses
between a third of a lease and a lease after the stop. A clean exit is "gone", not "not alive".
The topic carries no message.

Why not MANUAL_BY_TOPIC, asserted by the part (what this was): asserted from the executor or the
recorder's take loop, an assertion waited for whatever callback or write ran before it, and a
live controller on a machine at load 19 went 0.5 s without one: the demo called it frozen.
Asserted from a thread of its own every 0.1 s, it still waits for the GIL: in 10 loaded demos
(bench/freeze_exit.py --live 10 --busy 2, load 9-11) the recorder's thread went 0.427 s without
an assertion once (from its take loop before: up to 0.388 s in 10 demos at load 5-8). What it
gives up: a live process whose Python loop is stuck is not found by its liveliness (by its
silence: the controller's commands stop and the coil's watchdog takes it to zero, a recorder
that takes nothing back-pressures the simulator).
"""
from __future__ import annotations

from .qos import LIVELINESS

ALIVE_TOPIC = "~/alive"


def alive_topic(node_fqn: str) -> str:
    """`~/alive` of the node `/ns/name`."""
    return f"{node_fqn.rstrip('/')}/alive"


def announce(node):
    """The publisher of `node`'s `~/alive` (kept by the node: its existence is the assertion)."""
    from std_msgs.msg import Empty
    return node.create_publisher(Empty, ALIVE_TOPIC, LIVELINESS)
