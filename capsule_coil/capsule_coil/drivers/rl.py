"""A coil with inductance L and resistance R behind a current-controlled amplifier.

The amplifier compensates the coil impedance in steady state (so the force amplitude reaches
the setpoint), but the envelope of the coil current follows a change of setpoint with the
coil's time constant tau = L / R: tau dA/dt = A_sp - A (first order). The phase is the
driver's phase (the amplifier's waveform), so the force stays A sin(phase) and the model's
`advance` integrates it unchanged; only the amplitude profile differs from `SimulatedCoil`.
"""
from __future__ import annotations

import math

from ..contract import CoilDriverBase, CoilLimits, Piece


class RLCoil(CoilDriverBase):
    """First-order current lag on the amplitude; within each tick the envelope is linear
    between the exact values of the lag at the tick ends (tick << tau)."""

    name = "rl_coil"
    PARAMETERS = {
        "inductance": (0.02, 1e-6, 10.0, "H", "coil inductance L"),
        "resistance": (1.0, 1e-3, 1e3, "ohm", "coil resistance R (tau = L / R)"),
    }

    def __init__(self, limits: CoilLimits | None = None, inductance: float = 0.02,
                 resistance: float = 1.0) -> None:
        self.inductance, self.resistance = float(inductance), float(resistance)
        self.tau = self.inductance / self.resistance
        self.response_time = 5.0 * self.tau  # the boost budget keeps this in reserve
        super().__init__(limits)

    def _output(self, sp: Piece) -> Piece:
        dt = sp.t1 - sp.t0
        k = (sp.amplitude1 - sp.amplitude0) / dt if dt > 0 else 0.0
        y0 = self.A
        # tau y' = s - y with s = s0 + k t, exactly: y = s - k tau + (y0 - s0 + k tau) e^(-t/tau)
        y1 = sp.amplitude1 - k * self.tau + (y0 - sp.amplitude0 + k * self.tau) * math.exp(-dt / self.tau)
        y1 = max(0.0, y1)
        if k == 0.0 and abs(y1 - sp.amplitude1) <= 1e-12:
            y1 = sp.amplitude1  # settled: lets constant stretches merge into one piece
        return Piece(sp.t0, sp.t1, y0, sp.frequency0, y1, sp.frequency1)
