"""The supervisor's ears on the run's ROS graph: which required part stopped asserting its
liveliness (`~/alive`, capsule_graph.liveliness), and the model time the run had reached.

A node of its own (its own rclpy context on the run's domain, spun by a thread of its own)
subscribes to each part's `~/alive` with the same lease; rclpy's liveliness-changed event says
when a writer that was alive is not any more (a SIGSTOPped part, or one whose loop is stuck), and `on_lost(name,
why)` tells the supervisor. A part that exits cleanly goes from alive to gone, not to "not
alive": that is its exit, which the supervisor sees as a process. /clock gives the model time
of the loss for the error text.
"""
from __future__ import annotations

import threading
import time
from typing import Callable


class LivenessWatch:
    def __init__(self, domain_id: int, parts: dict[str, str], on_lost: Callable[[str, str], None]) -> None:
        """parts: child name -> its node's fully qualified name (e.g. "control": "/capsule_controller")."""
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
        self._ctx = rclpy.Context()
        rclpy.init(context=self._ctx, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("capsule_demo_supervisor", context=self._ctx)
        for name, fqn in parts.items():
            topic = alive_topic(fqn)

            def changed(info, name=name, topic=topic) -> None:
                if info.alive_count_change > 0:
                    with self._alive_cond:
                        self._alive.add(name)
                        self._alive_cond.notify_all()
                if info.not_alive_count_change > 0 and name not in self._lost:
                    self._lost.add(name)
                    at = f" (model time {self.model_time:.3f} s)" if self.model_time is not None else ""
                    on_lost(name, f"{name} froze: its liveliness on {topic} (lease {qos.LIVELINESS_LEASE:g} s) "
                                  f"lapsed{at}: stopped, or its loop stuck")
            self.node.create_subscription(Empty, topic, lambda _m: None, qos.LIVELINESS,
                                          event_callbacks=SubscriptionEventCallbacks(liveliness=changed))

        def clock(m) -> None:
            self.model_time = to_seconds(m.clock)
        self.node.create_subscription(Clock, "/clock", clock, qos.CLOCK)
        self._ex = SingleThreadedExecutor(context=self._ctx)
        self._ex.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="liveness", daemon=True)
        self._thread.start()

    def wait_alive(self, name: str, timeout: float) -> bool:
        """Whether part `name` has been heard alive (within `timeout` s)."""
        with self._alive_cond:
            return self._alive_cond.wait_for(lambda: name in self._alive, timeout)

    def _spin(self) -> None:
        while self._ctx.ok():
            try:
                self._ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - the context shut down under us
                if not self._ctx.ok():
                    return
                time.sleep(0.05)

    def close(self) -> None:
        import rclpy
        try:
            rclpy.shutdown(context=self._ctx)
        except Exception:  # noqa: BLE001 - already shut down
            pass
        self._thread.join(timeout=2.0)
        self._ex.shutdown(timeout_sec=0.5)
        self.node.destroy_node()
