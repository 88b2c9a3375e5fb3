"""The controller node's input and output rules without ROS: when a driver status reaches the
logic (DriverStatusGate) and when a command goes out (command_due). The node, the replay of a
bag (capsule_control.replay) and the closed-loop re-run of one (capsule_analysis.replay_closed_loop)
all apply these, so the logic sees the same sequence in each."""
from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .logic import DriverInfo


def command_due(cmd, last_sent, t: float, t_last: float, period: float) -> bool:
    """The node's send rule: a command goes out when it changes and every `period` of model
    time (also used by capsule_control.replay)."""
    return cmd is not None and (cmd != last_sent or t - t_last >= period - 1e-9)


class DriverStatusGate:
    """When a /coil/status reaches the logic: before the first state stamped after it.

    The node receives state and driver status on two topics, delivered independently; taking
    them as they happen to arrive would make the commands depend on scheduling (a status
    applied one state earlier or later changes when a frequency change leaves zero amplitude),
    and a recording could not be replayed to the same commands. Ordered by stamps, the
    logic's input is what the bag holds (capsule_control.replay applies the same gate). A
    status whose stamp is not yet passed waits; after a reset (time going back) or when the
    state stream is lost, whatever waits is applied at once."""

    def __init__(self, apply) -> None:
        self.apply = apply
        self.pending: deque = deque()      # (stamp [s], DriverInfo), in arrival order
        self.t_state = -math.inf

    def offer(self, stamp: float, info: DriverInfo) -> None:
        self.pending.append((stamp, info))

    def before_state(self, t: float) -> None:
        if t < self.t_state:
            self.flush()
        while self.pending and self.pending[0][0] < t:
            self.apply(self.pending.popleft()[1])
        self.t_state = t

    def flush(self) -> None:
        while self.pending:
            self.apply(self.pending.popleft()[1])


class StalePoints:
    """Where a recorded controller went STALE, for a replay: right after the state sample its
    STALE status is stamped with (ControllerStatus stamps are the logic's model time: the last
    state the node had taken), not where that status lies among the recorded inputs.

    The node's staleness check is on wall time (no state received for stale_timeout), so it
    fires after the last state the node had *received*; the simulator may have sent more by
    then (a machine under load: issue 19's case5 bag, tests/fixtures/bags/stale_sent_late.mcap,
    stale stamped 0.260 s and sent after the batch of 0.5401 s). Applied at its place in the sent
    order, the stale came 29 batches late in the replay, the commands after it restarted 10 ms
    off the recorded grid, and the replay diverged at command 28 (0.551 s replayed, 0.561 s
    recorded).

    `statuses`: the recorded /controller/status as (stamp [ns], phase, message) in sent order;
    a STALE point is each status that enters STALE (its predecessor was not STALE: while stale,
    the node repeats its status every 0.5 s of wall time with the same stamp). A simulator
    reset sends model time back: each point belongs to the run in which it was stamped (the
    count of times the status stamps went back before it), and is due only in that run of
    the replayed states (the count of times their stamps went back)."""

    def __init__(self, statuses, stale_phase: int) -> None:
        self.points: deque = deque()        # (run, stamp [ns], message)
        prev, prev_ns, run = None, None, 0
        for ns, phase, message in statuses:
            if prev_ns is not None and ns < prev_ns:
                run += 1
            if phase == stale_phase and prev != stale_phase:
                self.points.append((run, ns, message))
            prev, prev_ns = phase, ns
        self.run, self._t_ns = 0, None

    def due(self, t_ns: int) -> str | None:
        """After the sample stamped `t_ns` [ns] (in the order fed): the reason of the STALE that
        the recorded node entered after it (taken), or None."""
        if self._t_ns is not None and t_ns < self._t_ns:
            self.run += 1
        self._t_ns = t_ns
        while self.points and self.points[0][0] < self.run:   # a run that ended before its stale
            self.points.popleft()
        if self.points and self.points[0][0] == self.run and t_ns >= self.points[0][1]:
            return self.points.popleft()[2]
        return None

    def rest(self) -> int:
        """STALE points not reached by any sample (stamped after the last state fed)."""
        return len(self.points)
