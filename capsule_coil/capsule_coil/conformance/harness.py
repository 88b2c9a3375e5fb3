"""The conformance suite's harness: one driver on a synthetic clock, commanded as a driver node
would command it, recording every piece it applies and what its status says; and the result
row every check returns. (node.py gives the same face to a driver node over ROS.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..contract import CoilDriverBase, CoilLimits, DriverState, Piece, Transition

STEP = 0.01      # [s] driver clock per update(), as a driver node at 100 Hz
RESEND = 0.1     # [s] commands re-sent this often (watchdog feed)


@dataclass
class Row:
    """One line of the report: a check's measured figure against its limit."""

    check: str
    measured: str
    limit: str
    passed: bool
    detail: str = ""


FAULTS_SEEN: list[str] = []   # fault reasons met by the running check (named on its failed rows)


class Harness:
    """One driver on a synthetic clock; records every piece it applies and its status."""

    def __init__(self, driver: CoilDriverBase, limits: CoilLimits) -> None:
        self.d = driver
        self.lim = limits   # the limits the driver was given (not what it says it has)
        self.pieces: list[Piece] = []
        self.status_error = 0.0   # max |status applied - last piece end| seen
        self.cmd: tuple | None = None
        self._last_send = -math.inf
        self.recording = True

    @property
    def t(self) -> float:
        return self.d.t

    def tr(self, transition: Transition) -> bool:
        return self.d.transition(transition).success

    def start(self) -> str:
        for tr in (Transition.CONFIGURE, Transition.ACTIVATE):
            r = self.d.transition(tr)
            if not r.success:
                return r.message
        return ""

    def send(self, *cmd: float, hold: bool = True):
        """Command now; with hold, keep re-sending it every RESEND while advancing."""
        self.cmd = cmd if hold else None
        self._last_send = self.t
        return self.d.command(*cmd)

    def advance(self, duration: float) -> None:
        end = self.t + duration
        while self.t < end - 1e-12:
            if self.cmd is not None and self.t - self._last_send >= RESEND - 1e-12:
                self.d.command(*self.cmd)
                self._last_send = self.t
            new = self.d.update(min(end, round((self.t + STEP) / STEP) * STEP))
            if self.recording:
                self.pieces.extend(new)
            if self.d.state == DriverState.FAULT and self.d.fault_reason not in FAULTS_SEEN:
                FAULTS_SEEN.append(self.d.fault_reason)
            if new and self.recording:
                s = self.d.status()
                self.status_error = max(self.status_error, abs(s.applied_amplitude - new[-1].amplitude1),
                                        abs(s.applied_frequency - new[-1].frequency1))

    def t_command(self) -> float:
        """When the driver last accepted a command, on its clock."""
        t = getattr(self.d, "t_command", None)
        return self._last_send if t is None else float(t)

    def status_row(self) -> Row:
        return Row("status", f"max |status - applied| {self.status_error:.3g}", "0 (reports the last piece)",
                   self.status_error <= 1e-12)

    def wait_zero(self, limit: float = 5.0) -> bool:
        end = self.t + limit
        while self.t < end:
            self.advance(STEP)
            if self.d.status().applied_amplitude == 0.0:
                return True
        return False

    def finish(self) -> None:
        """Leave the driver unconfigured (releases a port); what it applies meanwhile is not recorded."""
        self.cmd = None
        self.recording = False
        if self.d.state == DriverState.ACTIVE:
            self.d.transition(Transition.DEACTIVATE)
        self.wait_zero()
        if self.d.state == DriverState.FAULT:
            self.d.transition(Transition.RESET_FAULT)
        if self.d.state == DriverState.INACTIVE:
            self.d.transition(Transition.CLEANUP)


def harness(driver: Any, limits: CoilLimits) -> Harness:
    """The harness for a driver object, or for a proxy of a driver node (node.py)."""
    make = getattr(driver, "harness", None)
    return make(limits) if make is not None else Harness(driver, limits)
