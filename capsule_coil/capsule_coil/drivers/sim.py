"""The ideal simulated coil: the force is exactly the limited setpoint, F_e = A sin(phase)."""
from __future__ import annotations

from ..contract import CoilDriverBase, CoilLimits


class SimulatedCoil(CoilDriverBase):
    """Ideal coil inside the simulator: the output stage is the identity."""

    name = "sim"
    PARAMETERS: dict[str, tuple[float, float, float, str, str]] = {}

    def __init__(self, limits: CoilLimits | None = None) -> None:
        super().__init__(limits)
