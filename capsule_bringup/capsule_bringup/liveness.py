"""The supervisor's ears on the run's ROS graph: which required part stopped asserting its
liveliness (`~/alive`, capsule_graph.liveliness), and the model time the run had reached.

One node per watched part, each in an rclpy context of its own (so a DDS participant of its own,
on the run's domain) spun by a thread of its own, subscribes to that part's `~/alive` with the
same lease; rclpy's liveliness-changed event says when a writer that was alive is not any more (a
SIGSTOPped part, or one whose loop is stuck), and `on_lost(name, why)` tells the supervisor. A
part that exits cleanly goes from alive to gone, not to "not alive": that is its exit, which the
supervisor sees as a process. /clock (on the first part's node) gives the model time of the loss
for the error text.

Why a participant per part: Fast DDS (2.14.5 here; its master reads the same) keeps one
liveliness timer per participant for all the MANUAL_BY_TOPIC writers its readers match, armed at
the earliest deadline. A writer that leaves the graph while it holds that deadline leaves the
timer armed at it (LivelinessManager::remove_writer re-arms with restart_timer, a no-op on an
armed timer), and when it fires, timer_expired declares not alive whichever writer holds the
earliest deadline then, another part, without looking at its time; only an assertion of another
writer in between re-arms the timer. A part leaving within one assertion period before its lease
ran out so made a live recorder "froze" at the end of a demo (the controller's lease ran out
about 3 s after its SIGINT, STUCK_AFTER after its executor stopped, about when its drain of
acknowledgements let it leave). bench/liveliness_crosstalk.py: a writer removed 60 ms before to
20 ms after its lease's end beside one that asserts throughout; the other called not alive in
10 of 24 rounds with one participant watching both, 0 of 24 with this watcher. With one watched
writer per participant, no other part is there to blame.
"""
from __future__ import annotations

from capsule_graph import topics as T
import threading
import time
from typing import Callable


class LivenessWatch:
    def __init__(self, domain_id: int, parts: dict[str, str], on_lost: Callable[[str, str], None],
                 log: Callable[[str], None] | None = None) -> None:
        """parts: child name -> its node's fully qualified name (e.g. "control": "/capsule_controller");
        log: says each liveliness change of each part (the supervisor's verbose log)."""
        import rclpy
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Empty

        from capsule_graph import qos
        from capsule_graph.liveliness import alive_topic
        from capsule_graph.ros_time import to_seconds

        self.model_time: float | None = None
        self._lost: set[str] = set()
        self._alive: set[str] = set()
        self._alive_cond = threading.Condition()
        self._watchers: list[tuple] = []   # (context, node, executor, thread), one per part
        for name, fqn in parts.items():
            topic = alive_topic(fqn)

            def changed(info, name=name, topic=topic) -> None:
                if log is not None:
                    log(f"{name}: liveliness changed: alive {info.alive_count} ({info.alive_count_change:+d}), "
                        f"not alive {info.not_alive_count} ({info.not_alive_count_change:+d})")
                if info.alive_count_change > 0:
                    with self._alive_cond:
                        self._alive.add(name)
                        self._alive_cond.notify_all()
                if info.not_alive_count_change > 0 and name not in self._lost:
                    self._lost.add(name)
                    at = f" (model time {self.model_time:.3f} s)" if self.model_time is not None else ""
                    on_lost(name, f"{name} froze: its liveliness on {topic} (lease {qos.LIVELINESS_LEASE:g} s) "
                                  f"lapsed{at}: stopped, or its loop stuck")
            ctx = rclpy.Context()
            rclpy.init(context=ctx, domain_id=domain_id,
                       signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
            # a listener only: no /rosout writer, no parameter services (fewer endpoints for every
            # participant of the run to discover, one participant per part)
            node = rclpy.create_node(f"capsule_demo_supervisor_{_node_name(name)}", context=ctx,
                                     enable_rosout=False, start_parameter_services=False)
            node.create_subscription(Empty, topic, lambda _m: None, qos.LIVELINESS,
                                     event_callbacks=SubscriptionEventCallbacks(liveliness=changed))
            if not self._watchers:
                def clock(m) -> None:
                    self.model_time = to_seconds(m.clock)
                node.create_subscription(Clock, T.CLOCK.name, clock, qos.CLOCK)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            th = threading.Thread(target=self._spin, args=(ctx, ex), name=f"liveness-{name}", daemon=True)
            self._watchers.append((ctx, node, ex, th))
        for *_, th in self._watchers:
            th.start()

    def wait_alive(self, name: str, timeout: float) -> bool:
        """Whether part `name` has been heard alive (within `timeout` s)."""
        with self._alive_cond:
            return self._alive_cond.wait_for(lambda: name in self._alive, timeout)

    @staticmethod
    def _spin(ctx, ex) -> None:
        while ctx.ok():
            try:
                ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context shut down under us
                if not ctx.ok():
                    return
                time.sleep(0.05)

    def close(self) -> None:
        import rclpy
        for ctx, *_ in self._watchers:
            try:
                rclpy.shutdown(context=ctx)
            except Exception:  # noqa: BLE001 - already shut down
                pass
        for _ctx, node, ex, th in self._watchers:
            th.join(timeout=2.0)
            ex.shutdown(timeout_sec=0.5)
            node.destroy_node()


def _node_name(name: str) -> str:
    """A part's name as a ROS node name's tail (letters, digits, underscores)."""
    return "".join(ch if ch.isalnum() else "_" for ch in name)
