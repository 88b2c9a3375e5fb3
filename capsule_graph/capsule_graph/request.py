"""A request handed from an executor callback to the thread that owns the work (the simulation
thread, a driver's owner, the player's loop), answered by that thread: the one request object of
the suite's nodes.

ROS callbacks only queue requests; the owner takes them between its own steps, so what it owns
(the model, a driver, a bag reader) is only ever touched by one thread. The callback then waits
for the answer: `wait(timeout)` blocks (a callback on an executor with threads to spare), and
`await request` yields to the executor at each wake-up until the answer comes or `timeout` s of
wall time pass (a coroutine callback on a single-threaded executor, which meanwhile serves every
other callback: a blocking wait there would stall /coil/command and the parameter services).
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable


class Request:
    """One request: `kind`, its arguments, and the answer (`result`) once `done`.

    The first answer stands (`finish`): a request given up as busy, or answered when its owner
    stopped, is not answered again."""

    def __init__(self, kind: str, **args: Any) -> None:
        self.kind, self.args = kind, args
        self.done = threading.Event()
        self.result: Any = None
        self.timeout = 30.0
        # set by whoever queues it: wakes the executor that awaits it; takes it back from the
        # owner's queue (False once the owner took it: one it took, it answers, never half-done)
        self.wake: Callable[[], None] = lambda: None
        self.withdraw: Callable[["Request"], bool] = lambda r: True
        self.busy: Any = None     # the answer when it was not taken in time (await)
        self._lock = threading.Lock()

    def finish(self, result: Any) -> bool:
        """Answer it; False if it had its answer already."""
        return self._answer(result)

    def _answer(self, result: Any) -> bool:
        with self._lock:
            if self.done.is_set():
                return False
            self.result = result
            self.done.set()
        self.wake()
        return True

    def wait(self, timeout: float) -> bool:
        """Block until answered, at most `timeout` s; True if answered."""
        return self.done.wait(timeout)

    def __await__(self):
        deadline = time.monotonic() + self.timeout
        while not self.done.is_set():
            if time.monotonic() > deadline and self.withdraw(self):
                self._answer(self.busy)
                break
            yield
        return self
