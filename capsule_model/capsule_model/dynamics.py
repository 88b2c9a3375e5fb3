"""Hybrid dynamics of the vibro-impact capsule (paper Section 2.2): the Python face of the kernel.

`Model` holds the parameters and the fold force; `initial_state` builds a consistent hybrid
state; `advance` integrates to a later time under an excitation that may ramp linearly in A and f
(phase-continuous: the phase integrates 2 pi f); `simulate` runs a whole trajectory. The simulator
node, the sweeps, the continuation and the tests all go through these functions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from . import _kernel as K
from .contact import FoldPPoly, fit_to_ppoly, merge_ppolys
from .params import CapsuleParams, FoldFit, ParameterError, check_number, validate_excitation

TWO_PI = 2.0 * math.pi

# Table 3 names, index = 6 sigma + 2 delta + theta.
MODE_NAMES = tuple(f"{s}-{d}-{t}" for s in ("Nck", "Ck1", "Ck2") for d in ("Vc0", "Vcp", "Vcn")
                   for t in ("Ncb", "Cb"))
def decode_mode(mode: int) -> tuple[int, int, int, int]:
    """(h1, h2, slide, fold contact) of a Table 3 mode index (6 sigma + 2 delta + theta)."""
    sigma, rest = divmod(int(mode), 6)
    delta, theta = divmod(rest, 2)
    return int(sigma == 1), int(sigma == 2), (0, 1, -1)[delta], theta


EVENT_NAMES = ("impact_k1_begin", "impact_k1_end", "impact_k2_begin", "impact_k2_end", "stick",
               "slip_forward", "slip_backward", "reverse", "fold_contact_begin", "fold_contact_end",
               "fold_segment")

EVENT_DTYPE = np.dtype([("t", "f8"), ("kind", "i4"), ("x_c", "f8"), ("v_c", "f8"), ("x_r", "f8"),
                        ("v_r", "f8"), ("mode_before", "i4"), ("mode_after", "i4")])
POINCARE_DTYPE = np.dtype([("t", "f8"), ("x_c", "f8"), ("v_c", "f8"), ("x_r", "f8"), ("v_r", "f8"),
                           ("period", "i8")])


def _as_ppoly(fold: FoldPPoly | FoldFit | Sequence[FoldFit | FoldPPoly] | None) -> FoldPPoly:
    if fold is None:
        return FoldPPoly.empty()
    if isinstance(fold, FoldPPoly):
        return fold
    if isinstance(fold, FoldFit):
        return fit_to_ppoly(fold)
    return merge_ppolys([_as_ppoly(f) for f in fold])


@dataclass(frozen=True)
class Model:
    """Parameters, fold force and integration tolerances of one capsule model."""

    params: CapsuleParams = field(default_factory=CapsuleParams)
    fold: FoldPPoly = field(default_factory=FoldPPoly.empty)
    rtol: float = 1e-10
    atol: tuple[float, float, float, float] = (1e-13, 1e-10, 1e-13, 1e-10)
    max_step: float = 2e-3
    closed_form: bool = True     # exact solution in the linear modes; False: Runge-Kutta everywhere

    @staticmethod
    def build(params: CapsuleParams | None = None,
              fold: FoldPPoly | FoldFit | Sequence[FoldFit | FoldPPoly] | None = None,
              rtol: float = 1e-10, max_step: float = 2e-3, closed_form: bool = True) -> "Model":
        rtol = check_number("rtol", rtol, 1e-14, 1e-3)
        max_step = check_number("max_step", max_step, 0.0, 1.0, lo_open=True, unit="s")
        atol = (1e-13 * rtol / 1e-10, 1e-10 * rtol / 1e-10, 1e-13 * rtol / 1e-10, 1e-10 * rtol / 1e-10)
        return Model(params or CapsuleParams(), _as_ppoly(fold), rtol, atol, max_step, bool(closed_form))

    @property
    def P(self) -> np.ndarray:
        p = self.params
        v = np.zeros(K.N_PARAMS)
        v[K.P_MM], v[K.P_MC], v[K.P_K], v[K.P_C] = p.m_m, p.m_c, p.k, p.c
        v[K.P_K1], v[K.P_K2], v[K.P_G1], v[K.P_G2] = p.k1, p.k2, p.g1, p.g2
        v[K.P_MUG] = p.mu * p.G
        return v


@dataclass(frozen=True)
class HybridState:
    """Continuous and discrete state at model time t. phase is wrapped to [0, 2 pi);
    `period` counts completed excitation periods; `sample` is the next output sample index."""

    t: float = 0.0
    x_c: float = 0.0
    v_c: float = 0.0
    x_r: float = 0.0
    v_r: float = 0.0
    h1: int = 0
    h2: int = 0
    slide: int = 0
    seg: int = -1
    phase: float = 0.0
    period: int = 0
    sample: int = 0

    @property
    def x_m(self) -> float:
        return self.x_c + self.x_r

    @property
    def v_m(self) -> float:
        return self.v_c + self.v_r

    @property
    def mode(self) -> int:
        return int(K.mode_index(self.h1, self.h2, self.slide, 0))


def initial_state(model: Model, x_c: float = 0.0, v_c: float = 0.0, x_r: float = 0.0,
                  v_r: float = 0.0, t: float = 0.0, phase: float = 0.0, dt_out: float = 1e-4) -> HybridState:
    """A hybrid state consistent with (x_c, v_c, x_r, v_r): contacts from x_r (Eq. 22-23), the
    fold piece from x_c, stick if v_c = 0 and |F_i + F_x| < mu G (Eq. 18)."""
    dt_out = check_number("dt_out", dt_out, 1e-7, 1.0, lo_open=True, unit="s")
    units = {"x_c": "m", "v_c": "m/s", "x_r": "m", "v_r": "m/s", "t": "s", "phase": "rad"}
    vals = {}
    for name, v in (("x_c", x_c), ("v_c", v_c), ("x_r", x_r), ("v_r", v_r), ("t", t), ("phase", phase)):
        vals[name] = check_number(name, v, -1e3, 1e3, unit=units[name])
    p = model.params
    h1 = 1 if vals["x_r"] >= p.g1 else 0
    h2 = 1 if vals["x_r"] <= -p.g2 else 0
    seg = int(K.segment_of(vals["x_c"], model.fold.breaks))
    if vals["v_c"] != 0.0:
        slide = 1 if vals["v_c"] > 0 else -1
    else:
        f_net = K.interaction_force(vals["x_r"], vals["v_r"], h1, h2, model.P) + \
            K.fold_force(vals["x_c"], seg, model.fold.breaks, model.fold.coef)
        slide = int(K.slide_from_rest(f_net, model.P))
    ph = vals["phase"] % TWO_PI
    return HybridState(vals["t"], vals["x_c"], vals["v_c"], vals["x_r"], vals["v_r"], h1, h2, slide,
                       seg, ph, 0, int(math.ceil(vals["t"] / dt_out - 1e-9)))


@dataclass
class Segment:
    """What `advance` produced: output samples, located events and Poincare points."""

    t: np.ndarray
    x_c: np.ndarray
    v_c: np.ndarray
    x_r: np.ndarray
    v_r: np.ndarray
    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray
    f_e: np.ndarray
    f_i: np.ndarray
    f_b: np.ndarray
    f_f: np.ndarray
    mode: np.ndarray
    fold_contact: np.ndarray
    seq: np.ndarray
    events: np.ndarray
    poincare: np.ndarray
    steps: int = 0
    rejected: int = 0

    @property
    def x_m(self) -> np.ndarray:
        return self.x_c + self.x_r

    @property
    def v_m(self) -> np.ndarray:
        return self.v_c + self.v_r

    FIELDS = ("t", "x_c", "v_c", "x_r", "v_r", "amplitude", "frequency", "phase", "f_e", "f_i",
              "f_b", "f_f", "mode", "fold_contact", "seq")

    @staticmethod
    def concat(parts: Sequence["Segment"]) -> "Segment":
        if len(parts) == 1:
            return parts[0]
        kw: dict[str, Any] = {f: np.concatenate([getattr(p, f) for p in parts]) for f in Segment.FIELDS}
        kw["events"] = np.concatenate([p.events for p in parts])
        kw["poincare"] = np.concatenate([p.poincare for p in parts])
        kw["steps"] = sum(p.steps for p in parts)
        kw["rejected"] = sum(p.rejected for p in parts)
        return Segment(**kw)


class IntegrationError(RuntimeError):
    """The integrator could not proceed (Zeno accumulation of events, step size underflow)."""


def advance(model: Model, state: HybridState, t_end: float, amplitude: float, frequency: float,
            amplitude_end: float | None = None, frequency_end: float | None = None,
            dt_out: float = 1e-4, phase: float | None = None) -> tuple[HybridState, Segment]:
    """Integrate from state.t to t_end. A and f go linearly from (amplitude, frequency) at state.t
    to (amplitude_end, frequency_end) at t_end (constant if None); the phase is continuous.
    `phase` [rad]: the drive phase at state.t as the coil driver applied it (the piece's phase0:
    the driver owns the phase); None: continue state.phase (a driverless run). Output samples
    fall on the grid k * dt_out (every k with state.t <= k dt_out <= t_end that was not already
    emitted, tracked by state.sample)."""
    A0, f0 = validate_excitation(amplitude, frequency)
    A1, f1 = validate_excitation(A0 if amplitude_end is None else amplitude_end,
                                 f0 if frequency_end is None else frequency_end)
    dt_out = check_number("dt_out", dt_out, 1e-7, 1.0, lo_open=True, unit="s")
    t0 = state.t
    t_end = float(t_end)
    if not math.isfinite(t_end) or t_end < t0:
        raise ParameterError("t_end", t_end, f"[{t0:g}, inf) s")
    T = t_end - t0
    dA = (A1 - A0) / T if T > 0 else 0.0
    df = (f1 - f0) / T if T > 0 else 0.0
    P = model.P
    fold = model.fold
    y = np.array([state.x_c, state.v_c, state.x_r, state.v_r])
    disc = np.array([state.h1, state.h2, state.slide, state.seg], dtype=np.int64)
    n_out = max(int(math.floor(t_end / dt_out + 1e-9)) - state.sample + 1, 0) + 1
    out_t = np.empty(n_out)
    out_y = np.empty((n_out, 4))
    out_disc = np.empty((n_out, 4), dtype=np.int64)
    est_ev = int(40 * max(f0, f1) * T) + 256
    atol = np.array(model.atol)
    parts_ev, parts_pc = [], []
    counts = np.zeros(6, dtype=np.int64)
    counts[3] = state.sample
    t_cur, ph_cur, period = t0, state.phase, state.period
    if phase is not None:
        ph_cur = check_number("phase", phase, -1e3, 1e3, unit="rad") % TWO_PI
        # the driver's phase may sit just across 2 pi from ours: count that period once
        jump = ph_cur - state.phase
        period += 1 if jump < -math.pi else (-1 if jump > math.pi else 0)
        state = replace(state, phase=ph_cur, period=period)
    A_cur, f_cur = A0, f0
    h_guess = 0.0
    while True:
        ev_buf = np.empty((est_ev, 8))
        pc_buf = np.empty((int(max(f0, f1) * (t_end - t_cur)) + 16, 6))
        counts[1] = counts[2] = 0
        status, t_reached, h_guess = K.integrate_kernel(
            y, disc, t_cur, t_end, A_cur, dA, ph_cur, f_cur, df, P, fold.breaks, fold.coef, fold.contact,
            model.rtol, atol, model.max_step, dt_out, counts[3], out_t, out_y, out_disc, ev_buf, pc_buf,
            counts, h_guess, model.closed_form)
        tau = t_reached - t_cur
        ph_end = ph_cur + TWO_PI * (f_cur * tau + 0.5 * df * tau * tau)
        pc = pc_buf[:counts[2]].copy()
        pc[:, 5] += period
        parts_ev.append(ev_buf[:counts[1]].copy())
        parts_pc.append(pc)
        period += int(math.floor(ph_end / TWO_PI))
        ph_cur = ph_end % TWO_PI
        A_cur, f_cur = A_cur + dA * tau, f_cur + df * tau
        t_cur = t_reached
        if status == K.ST_DONE:
            break
        if status in (K.ST_ZENO, K.ST_STEP_TOO_SMALL):
            raise IntegrationError(f"integration stopped at t = {t_reached:.9g} s: "
                                   f"{'Zeno accumulation of events' if status == K.ST_ZENO else 'step size underflow'}")
        est_ev *= 2
    n = int(counts[0])
    seg = _make_segment(model, state, out_t[:n], out_y[:n], out_disc[:n], t0, A0, dA, f0, df,
                        np.concatenate(parts_ev), np.concatenate(parts_pc), int(counts[4]), int(counts[5]), P)
    new = HybridState(t_end, float(y[0]), float(y[1]), float(y[2]), float(y[3]), int(disc[0]),
                      int(disc[1]), int(disc[2]), int(disc[3]), ph_cur, period, int(counts[3]))
    return new, seg


def _make_segment(model, state, t, y, disc, t0, A0, dA, f0, df, ev, pc, steps, rejected, P=None) -> Segment:
    n = len(t)
    cols = np.empty((11, n))
    mode = np.empty(n, dtype=np.uint8)
    contact = np.empty(n, dtype=np.bool_)
    K.sample_columns(t, y, disc, t0, A0, dA, f0, df, state.phase, model.P if P is None else P,
                     model.fold.breaks, model.fold.coef, model.fold.contact, cols, mode, contact)
    x_c, v_c, x_r, v_r, amp, freq, phase, f_e, f_i, f_b, f_f = cols
    events = np.zeros(len(ev), dtype=EVENT_DTYPE)
    for j, name in enumerate(EVENT_DTYPE.names or ()):
        events[name] = ev[:, j]
    poincare = np.zeros(len(pc), dtype=POINCARE_DTYPE)
    for j, name in enumerate(POINCARE_DTYPE.names or ()):
        poincare[name] = pc[:, j]
    seq = np.arange(state.sample, state.sample + n, dtype=np.int64)
    return Segment(t, x_c, v_c, x_r, v_r, amp, freq, phase, f_e, f_i, f_b, f_f, mode, contact, seq,
                   events, poincare, steps, rejected)


def simulate(model: Model, amplitude: float, frequency: float, duration: float,
             state: HybridState | None = None, dt_out: float = 1e-4,
             chunk: float = 1.0) -> tuple[HybridState, Segment]:
    """Integrate for `duration` seconds at constant (A, f) from `state` (zero state by default)."""
    duration = check_number("duration", duration, 0.0, 1e5, unit="s")
    state = state or initial_state(model, dt_out=dt_out)
    t_end = state.t + duration
    parts = []
    while state.t < t_end:
        t_next = min(t_end, state.t + chunk)
        state, seg = advance(model, state, t_next, amplitude, frequency, dt_out=dt_out)
        parts.append(seg)
    if not parts:
        state, seg = advance(model, state, state.t, amplitude, frequency, dt_out=dt_out)
        parts.append(seg)
    return state, Segment.concat(parts)
