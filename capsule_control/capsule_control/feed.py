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
