"""The real-time schedule of the simulator node: when to publish the message stamped with model
time t, given the real-time factor; how late each deadline was met. Pure: the clock and the
sleep are arguments (a test drives it with a fake clock)."""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

LATE_REANCHOR = 0.1  # [s] wall: further behind than this, the real-time schedule restarts from now
LATENESS_BINS = 10001  # histogram of publish time - deadline: 10 us bins up to 100 ms (the last: later)


class Pacer:
    """Model time t is due at wall time anchor_wall + (t - anchor_model) / rtf. The first
    call after a (re)start anchors the schedule at (now, t) and does not wait."""

    def __init__(self, rtf: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.rtf = rtf
        self.clock, self.sleep = clock, sleep
        self.anchor: tuple[float, float] | None = None  # (wall, model) of the real-time schedule
        self.lateness = np.zeros(LATENESS_BINS, dtype=np.int64)

    def restart(self) -> None:
        """The next call anchors the schedule anew (after a pause, a reset, an rtf change)."""
        self.anchor = None

    def set_rtf(self, rtf: float) -> None:
        self.rtf = rtf
        self.anchor = None

    def pace(self, t: float) -> bool:
        """Sleep until model time t is due. True if it was more than LATE_REANCHOR behind: the
        schedule then restarts from now (no burst to catch up)."""
        now = self.clock()
        if self.anchor is None:
            self.anchor = (now, t)
            return False
        wall0, model0 = self.anchor
        deadline = wall0 + (t - model0) / self.rtf
        delay = deadline - now
        if delay > 0:
            self.sleep(delay)
            now = self.clock()
        self.lateness[min(max(int((now - deadline) * 1e5), 0), LATENESS_BINS - 1)] += 1
        if delay < -LATE_REANCHOR:
            self.anchor = (now, t)
            return True
        return False

    def summary(self) -> str | None:
        """Lateness p50, p99 and max over the deadlines met so far; None if there were none."""
        n = int(self.lateness.sum())
        if not n:
            return None
        cum = np.cumsum(self.lateness)
        p50, p99 = (int(np.searchsorted(cum, q * n)) * 0.01 for q in (0.5, 0.99))
        worst = int(np.nonzero(self.lateness)[0][-1]) * 0.01
        return (f"lateness p50 {p50:.2f} ms, p99 {p99:.2f} ms, max {worst:.2f} ms"
                f"{'+' if worst >= 100 else ''} over {n} deadlines")
