"""How a required part of a run shows that it is alive (issue 23): DDS liveliness on `~/alive`,
so that a frozen part is found within about a second by a supervisor, whether or not a queue
has filled.

Each required part (controller, recorder, coil driver node) asserts liveliness on its node's
`~/alive` (qos.LIVELINESS: MANUAL_BY_TOPIC, lease LIVELINESS_LEASE) from a thread of its own,
every ALIVE_PERIOD, as long as the part's work loop has beaten within STUCK_AFTER; a watcher
with the same lease hears through rclpy's liveliness-changed event that it stopped. So a
SIGSTOPped part (every thread stopped) lapses one lease after its last assertion, and a part
whose loop is stuck lapses STUCK_AFTER + a lease after its last beat.

Why a thread and not the loop itself: asserted from the executor (a timer among the part's
callbacks) or from the recorder's take loop, an assertion waits for whatever callback or write
runs before it, and a live controller at load 19 went a whole 0.5 s lease without one: the demo
called it frozen. The thread waits only for the GIL and the CPU; measured (bench/freeze_exit.py
--live, whole demos, nothing stopped): its longest gap 0.427 s at load 9-11 and a live
controller called frozen once in 6 demos at load 12.5-14 with a 0.5 s lease, so the lease is
1 s (LIVELINESS_LEASE). Why not AUTOMATIC liveliness (Fast DDS asserts from its own native
thread): a SIGSTOPped recorder was not found for 21 s in 2 of 3 demos at load 6-10 (the
controller and the driver node were, 0.4-1.0 s), and it shows that the process runs, not that
its loop works. A clean exit is "gone", not "not alive": a part closes its Heartbeat as its work
loop ends on a stop (`close()`: `~/alive` leaves the graph then, while alive), before its drain
or its bag's close, rather than letting its lease run out STUCK_AFTER + a lease after its last
beat, about when it leaves (which Fast DDS blamed on another part: capsule_bringup.liveness).
The topic carries no message.
"""
from __future__ import annotations

import threading
import time

from .qos import LIVELINESS, LIVELINESS_LEASE

ALIVE_PERIOD = 0.1       # [s] ten assertions per lease
STUCK_AFTER = 2.0        # [s] a work loop this long without a beat is stuck (an assumption: about 5x the
#                          longest gap between the recorder's loop passes measured loaded, 0.388 s)
ALIVE_TOPIC = "~/alive"


def alive_topic(node_fqn: str) -> str:
    """`~/alive` of the node `/ns/name`."""
    return f"{node_fqn.rstrip('/')}/alive"


class Heartbeat:
    """`~/alive` of `node`, asserted by a thread of its own while the part's work loop calls
    `beat()` (cheap: it stores the time); `on_timer(node)` beats from the node's executor (a
    steady-clock timer, so that a paused /clock does not read as a freeze). Not alive before the
    first beat: a part that blocks before its loop runs (waiting for the recorder) is not yet
    alive, rather than alive and then lapsed."""

    def __init__(self, node) -> None:
        from std_msgs.msg import Empty
        self.pub = node.create_publisher(Empty, ALIVE_TOPIC, LIVELINESS)
        self._node = node
        self._log = node.get_logger()
        self._context = node.context
        self._beat: float | None = None
        self._last: float | None = None
        self.longest_gap = 0.0   # [s] the longest wall time between two assertions
        self.failures = 0        # assertions that raised (said once, at the first)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="liveliness", daemon=True)
        self._thread.start()

    def beat(self) -> None:
        self._beat = time.monotonic()

    def _run(self) -> None:
        from rclpy.exceptions import InvalidHandle
        while not self._stop.wait(ALIVE_PERIOD):
            b = self._beat
            if b is None or time.monotonic() - b > STUCK_AFTER:
                continue            # not yet alive, or its loop is stuck: let the lease lapse
            try:
                self._assert()
            except Exception as e:  # noqa: BLE001 - see below
                # closed, the node destroyed or rclpy shut down: nothing left to assert. Otherwise one
                # failed assertion must not end the thread: a thread that returned here let a
                # live part lapse for good, and said nothing (stopfreeze)
                if self._stop.is_set() or isinstance(e, InvalidHandle) or not self._context.ok():
                    return
                self.failures += 1
                if self.failures == 1:
                    self._log.error(f"liveliness: assertion failed ({type(e).__name__}: {e}); trying on")

    def _assert(self) -> None:
        now = time.monotonic()
        if self._last is not None:
            gap = now - self._last
            self.longest_gap = max(self.longest_gap, gap)
            if gap > LIVELINESS_LEASE / 2:   # half the lease: close to a live part called frozen
                self._log.warning(f"liveliness: asserted {gap:.3f} s after the previous assertion "
                                  f"(lease {LIVELINESS_LEASE:g} s)")
        self._last = now
        pub = self.pub
        if pub is None:      # closed under us
            return
        pub.assert_liveliness()

    def close(self) -> None:
        """No more assertions, and `~/alive` leaves the graph now (a part's clean stop, once its
        work loop has ended, before whatever it does on its way out): gone while alive, never a
        lease that runs out while the process finishes (a drain of acknowledgements, the bag's
        close), nor one that runs out as the writer leaves (see capsule_bringup.liveness: Fast DDS
        then blames another writer its watcher matches). Idempotent."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(1.0)
        pub, self.pub = self.pub, None
        if pub is not None:
            try:
                self._node.destroy_publisher(pub)
            except Exception:  # noqa: BLE001 - the node or rclpy already gone: so is the writer
                pass

    @classmethod
    def on_timer(cls, node) -> "Heartbeat":
        from rclpy.clock import Clock, ClockType
        hb = cls(node)
        node.create_timer(ALIVE_PERIOD, hb.beat, clock=Clock(clock_type=ClockType.STEADY_TIME))
        return hb
