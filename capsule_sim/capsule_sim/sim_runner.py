"""The simulator's loop body without ROS: the model, the hybrid state and the coil driver,
advanced one chunk of model time at a time.

`SimRunner.step(t1)` asks the driver what excitation it applies up to t1 (linear pieces of A
and f) and calls the model's `advance` once per piece, so the trajectory is exactly what
`advance` gives for those inputs (the tests replay it bit for bit). Commands and transitions
reach the driver only between chunks, which keeps a run reproducible from the sequence of
(chunk, command) pairs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


from capsule_coil.contract import CoilDriverBase, DriverState, Piece, Transition
from capsule_model import HybridState, Model, Segment, advance, initial_state
from .sim_config import SimConfig


@dataclass
class Chunk:
    """One step: every output sample in (t0, t1] (and t0 itself for the first chunk of a run),
    the excitation pieces that produced them, and the run counters at its start."""

    t0: float
    t1: float
    seg: Segment
    pieces: list[Piece]
    batch_seq: int
    first_event_seq: int


class SimRunner:
    def __init__(self, config: SimConfig) -> None:
        self.config = config
        self.dt = float(config["sample_period"])
        self.model: Model = config.model
        self.driver: CoilDriverBase = config.make_driver()
        self.state: HybridState = initial_state(self.model, dt_out=self.dt)
        self.batch_seq = 0
        self.event_seq = 0
        self.reset()

    def reset(self, x_c: float | None = None, v_c: float | None = None, x_r: float | None = None,
              v_r: float | None = None, model: Model | None = None) -> None:
        """Back to model time 0 with sequence numbers 0, the given (or configured) initial
        state and a fresh driver: at start-up activated from zero if coil.auto_activate; on a
        later reset in the lifecycle state the old driver was in (active again from zero
        amplitude, a fault stays a fault)."""
        c = self.config
        if model is not None:
            self.model = model
        self.state = initial_state(
            self.model, c["x_c0"] if x_c is None else x_c, c["v_c0"] if v_c is None else v_c,
            c["x_r0"] if x_r is None else x_r, c["v_r0"] if v_r is None else v_r, dt_out=self.dt)
        old = self.driver if getattr(self, "_reset_once", False) else None
        self._reset_once = True
        self.driver = c.make_driver()
        # a reset restarts model time, never the coil's lifecycle: the fresh driver (its clock
        # and phase at t = 0) is brought to the state the old one was in, fault included
        # (a fault is left only through the driver's own reset_fault transition)
        S = DriverState
        target = old.state if old is not None else (S.ACTIVE if c["coil.auto_activate"] else S.UNCONFIGURED)
        if target != S.UNCONFIGURED:
            self.driver.transition(Transition.CONFIGURE)
        if target in (S.ACTIVE, S.FAULT):
            self.driver.transition(Transition.ACTIVATE)
        if target == S.FAULT:
            self.driver.fault(old.fault_reason or "fault before the simulator reset")
        self.batch_seq = 0
        self.event_seq = 0

    def warm_up(self) -> None:
        """Run the integrator once on a throw-away state so that numba's compilation (or
        its cache load) happens before the node says it is ready, not in the first chunk."""
        st = initial_state(self.model, dt_out=self.dt)
        advance(self.model, st, 2 * self.dt, 0.1, self.driver.limits.frequency_min, dt_out=self.dt)

    @property
    def t(self) -> float:
        return self.state.t

    def next_boundary(self, limit: float = 0.0) -> float:
        """End of the next chunk: the next multiple of `chunk` (so chunks do not drift with
        float rounding), or `limit` (> 0) if that comes first."""
        t = self.state.t
        chunk = self.config.chunk
        k = math.floor(t / chunk + 1e-9) + 1
        t1 = k * chunk
        if t1 - t < 1e-9 * chunk:
            t1 = (k + 1) * chunk
        if limit and t1 > limit - 1e-9 * chunk:
            t1 = max(limit, t)
        return t1

    def step(self, t1: float | None = None, pieces: list[Piece] | None = None) -> Chunk:
        """Integrate to t1 (default: the next chunk boundary) under the driver's excitation, or
        under `pieces` (coil.driver external: what a driver node applied, covering the chunk
        from the current time; the chunk then ends where they end)."""
        t0 = self.state.t
        if t1 is None:
            t1 = self.next_boundary()
        if pieces is None:
            pieces = self.driver.update(t1)
        elif pieces:
            t1 = pieces[-1].t1
        parts = []
        for p in pieces:
            self.state, seg = advance(self.model, self.state, p.t1, p.amplitude0, p.frequency0,
                                      p.amplitude1, p.frequency1, dt_out=self.dt, phase=p.phase0)
            parts.append(seg)
        if not parts:  # t1 == t0: nothing to integrate
            self.state, seg = advance(self.model, self.state, t1, 0.0, self.driver.f, dt_out=self.dt)
            parts.append(seg)
        seg = Segment.concat(parts)
        chunk = Chunk(t0, t1, seg, pieces, self.batch_seq, self.event_seq)
        self.batch_seq += 1
        self.event_seq += len(seg.events)
        return chunk

