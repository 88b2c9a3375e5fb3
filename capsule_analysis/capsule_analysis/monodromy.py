"""Stroboscopic flow map of the hybrid model and its Jacobian (monodromy) from saltation matrices.

The flow map is the model's own event-located integrator (`model.dynamics.advance`): nothing
here re-implements the equations. Its Jacobian is built along the integrated trajectory, event
by event: between two events the discrete state (h1, h2, slide, fold piece) is fixed and the
vector field of Eq. (19) is affine in the state away from the fold, so the segment's transition
matrix is exactly expm(J dt), with J the Jacobian of the kernel's `_rhs` in that discrete state
(obtained by central differences of `_rhs`, which are exact for an affine field up to rounding).
Where the fold force acts (F_b is cubic in x_c) J varies along the segment and the transition
matrix is a product of expm(J(y_k) dt_k) over finely spaced samples of the same trajectory.
At every event the perturbation is mapped across the switching surface h(y) = 0 by the
saltation matrix S = I + (f+ - f-) n^T / (n . f-) (n = grad h, f-/f+ the fields before and after).
Sticking (v_c -> 0 with |F_i + F_b| < mu G) is the dimension reduction of the sliding
manifold v_c = 0: its saltation matrix maps every v_c perturbation to zero, and a stuck start
or end of the window is projected the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from capsule_model import _kernel as K
from capsule_model.dynamics import HybridState, Model, Segment, advance, decode_mode, initial_state

# Central-difference steps for the Jacobian of _rhs per state component (x_c, v_c, x_r, v_r).
_FD_STEP = np.array([1e-8, 1e-6, 1e-8, 1e-6])
# Samples per excitation period used to integrate the variational equation where F_b acts.
_FOLD_SAMPLES_PER_PERIOD = 4000


_PADE6 = np.array([1.0, 1 / 2, 5 / 44, 1 / 66, 1 / 792, 1 / 15840, 1 / 665280])


@njit(cache=True)
def expm(A):
    """exp(A) by scaling and squaring with the (6, 6) Pade approximant (small dense matrices;
    scipy's expm costs milliseconds per 4x4 call, this microseconds)."""
    n = A.shape[0]
    norm = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += abs(A[i, j])
        norm = max(norm, s)
    sq = 0
    if norm > 0.5:
        sq = int(math.ceil(math.log2(norm / 0.5)))
    X = A / (2.0 ** sq)
    eye = np.eye(n)
    N = eye * _PADE6[0]
    D = eye * _PADE6[0]
    P = eye.copy()
    sign = -1.0
    for k in range(1, 7):
        P = P @ X
        N = N + _PADE6[k] * P
        D = D + sign * _PADE6[k] * P
        sign = -sign
    E = np.ascontiguousarray(np.linalg.solve(D, N))
    for _ in range(sq):
        E = E @ E
    return E


@dataclass
class FlowResult:
    """One application of the flow map over `periods` excitation periods from phase 0."""

    start: HybridState
    end: HybridState
    events: np.ndarray           # structured, as Segment.events
    monodromy: np.ndarray | None  # 4x4 d y(T) / d y(0) (None if not requested)
    duration: float

    @property
    def y0(self) -> np.ndarray:
        s = self.start
        return np.array([s.x_c, s.v_c, s.x_r, s.v_r])

    @property
    def y1(self) -> np.ndarray:
        s = self.end
        return np.array([s.x_c, s.v_c, s.x_r, s.v_r])

    @property
    def v_avg(self) -> float:
        return (self.end.x_c - self.start.x_c) / self.duration

    def label(self) -> str:
        kinds = self.events["kind"]
        m = int(np.count_nonzero(kinds == K.EV_K2_BEGIN))
        n = int(np.count_nonzero(kinds == K.EV_K1_BEGIN))
        return f"{m}-{n}"


def _disc(state: HybridState) -> list[int]:
    return [state.h1, state.h2, state.slide, state.seg]


def rhs(model: Model, A: float, f: float, t: float, y: np.ndarray, disc) -> np.ndarray:
    """The kernel's vector field at absolute time t (phase 2 pi f t) in discrete state disc."""
    out = np.empty(4)
    fold = model.fold
    K._rhs(t, np.asarray(y, dtype=float), A, 0.0, 0.0, f, 0.0, int(disc[0]), int(disc[1]), int(disc[2]),
           int(disc[3]), model.P, fold.breaks, fold.coef, out)
    return out


def jacobian(model: Model, A: float, f: float, t: float, y: np.ndarray, disc) -> np.ndarray:
    """d rhs / d y in a fixed discrete state, by central differences of the kernel's _rhs."""
    J = np.empty((4, 4))
    y = np.asarray(y, dtype=float)
    for j in range(4):
        e = np.zeros(4)
        e[j] = _FD_STEP[j]
        J[:, j] = (rhs(model, A, f, t, y + e, disc) - rhs(model, A, f, t, y - e, disc)) / (2 * _FD_STEP[j])
    return J


def _net_force_grad(model: Model, y: np.ndarray, disc) -> tuple[float, np.ndarray]:
    """f_net = F_i + F_b (the force the friction must hold, Eq. 18) and its gradient in y."""
    P, fold = model.P, model.fold

    def fnet(v):
        return (K.interaction_force(v[2], v[3], int(disc[0]), int(disc[1]), P)
                + K.fold_force(v[0], int(disc[3]), fold.breaks, fold.coef))

    g = np.zeros(4)
    for j in (0, 2, 3):
        e = np.zeros(4)
        e[j] = _FD_STEP[j]
        g[j] = (fnet(y + e) - fnet(y - e)) / (2 * _FD_STEP[j])
    return fnet(y), g


def saltation(model: Model, A: float, f: float, t: float, y: np.ndarray, kind: int, before, after) -> np.ndarray:
    """Saltation matrix of an event of the given kind at (t, y) from discrete state before to after."""
    y = np.asarray(y, dtype=float)
    n = np.zeros(4)
    if kind in (K.EV_K1_BEGIN, K.EV_K1_END, K.EV_K2_BEGIN, K.EV_K2_END):
        n[2] = 1.0                                   # x_r = g1 or x_r = -g2
    elif kind in (K.EV_STICK, K.EV_REVERSE):
        n[1] = 1.0                                   # v_c = 0
    elif kind in (K.EV_SLIP_FWD, K.EV_SLIP_BWD):
        fn, g = _net_force_grad(model, y, before)    # |f_net| = mu G
        n = math.copysign(1.0, fn) * g
    else:
        n[0] = 1.0                                   # x_c at a break of the fold force
    f_minus = rhs(model, A, f, t, y, before)
    # at STICK/REVERSE the kernel records the state with v_c already set to 0; the field before
    # the event is the sliding one at v_c = 0- (same value: v_c enters only through x_c' = v_c)
    f_plus = rhs(model, A, f, t, y, after)
    denom = float(n @ f_minus)
    if abs(denom) < 1e-300:
        raise GrazingError(f"grazing event (kind {kind}) at t = {t:.9g} s: n . f- = 0")
    return np.eye(4) + np.outer(f_plus - f_minus, n) / denom


class GrazingError(ArithmeticError):
    """An event was met tangentially: the flow map is not differentiable there."""


def _after_event(disc: list[int], e) -> list[int]:
    """Discrete state after a recorded event, read from the kernel's record (mode_after is the
    Table 3 mode the kernel switched to), not re-derived here."""
    h1, h2, slide, _ = decode_mode(int(e["mode_after"]))
    return [h1, h2, slide, disc[3]]


def _stuck_projection() -> np.ndarray:
    Pj = np.eye(4)
    Pj[1, 1] = 0.0
    return Pj


def _fold_active(model: Model, seg: int) -> bool:
    coef = model.fold.coef
    return 0 <= seg < coef.shape[0] and bool(np.any(coef[seg, 1:] != 0.0))


def flow(model: Model, y0, A: float, f: float, periods: int, with_monodromy: bool = True,
         stuck: bool | None = None) -> FlowResult:
    """Integrate `periods` excitation periods from y0 = (x_c, v_c, x_r, v_r) at t = 0, phase 0.

    stuck: force the start to be on the sliding manifold (v_c = 0, stuck) or off it; default:
    decided by `initial_state` from y0 (Eq. 18).
    """
    x_c, v_c, x_r, v_r = (float(v) for v in y0)
    T = periods / f
    has_fold = model.fold.breaks.shape[0] >= 2
    dt_out = min(1.0, T / (_FOLD_SAMPLES_PER_PERIOD * periods)) if (has_fold and with_monodromy) else 1.0
    st0 = initial_state(model, x_c=x_c, v_c=0.0 if stuck else v_c, x_r=x_r, v_r=v_r, dt_out=dt_out)
    st1, seg = advance(model, st0, T, A, f, dt_out=dt_out)
    M = _monodromy(model, A, f, st0, st1, seg) if with_monodromy else None
    return FlowResult(st0, st1, seg.events, M, T)


def _monodromy(model: Model, A: float, f: float, st0: HybridState, st1: HybridState, seg: Segment) -> np.ndarray:
    disc = _disc(st0)
    y_start = np.array([st0.x_c, st0.v_c, st0.x_r, st0.v_r])
    M = _stuck_projection() if disc[2] == 0 else np.eye(4)
    t_prev, y_prev = 0.0, y_start
    ev = seg.events
    bounds = list(ev) + [None]
    for e in bounds:
        if e is None:
            t_e = st1.t
            y_e = np.array([st1.x_c, st1.v_c, st1.x_r, st1.v_r])
        else:
            t_e = float(e["t"])
            y_e = np.array([e["x_c"], e["v_c"], e["x_r"], e["v_r"]])
        dt = t_e - t_prev
        if dt > 0:
            if _fold_active(model, disc[3]) and disc[2] != 0:
                M = _segment_with_fold(model, A, f, seg, t_prev, t_e, disc) @ M
            else:
                J = jacobian(model, A, f, 0.5 * (t_prev + t_e), y_prev, disc)
                M = expm(J * dt) @ M
        if e is None:
            break
        after = _after_event(disc, e)
        # fold-piece events: the kernel knows the direction, we take it from the velocity sign
        if int(e["kind"]) in (K.EV_FOLD_BEGIN, K.EV_FOLD_END, K.EV_FOLD_SEGMENT):
            after[3] = int(K.segment_of(float(e["x_c"]) + (1e-12 if disc[2] > 0 else -1e-12),
                                        model.fold.breaks))
        S = saltation(model, A, f, t_e, y_e, int(e["kind"]), disc, after)
        M = S @ M
        disc = after
        t_prev, y_prev = t_e, y_e
    if st1.slide == 0:
        M = _stuck_projection() @ M
    return M


def _segment_with_fold(model, A, f, seg: Segment, t0: float, t1: float, disc) -> np.ndarray:
    """Transition matrix over (t0, t1) where F_b'(x_c) varies: midpoint product of expm."""
    idx = np.nonzero((seg.t > t0) & (seg.t < t1))[0]
    ts = np.concatenate([[t0], seg.t[idx], [t1]])
    ys = np.stack([seg.x_c, seg.v_c, seg.x_r, seg.v_r], axis=1)
    M = np.eye(4)
    for k in range(len(ts) - 1):
        # state at the midpoint from the samples (linear interpolation is second order)
        tm = 0.5 * (ts[k] + ts[k + 1])
        ym = np.array([np.interp(tm, seg.t, ys[:, i]) for i in range(4)])
        J = jacobian(model, A, f, tm, ym, disc)
        M = expm(J * (ts[k + 1] - ts[k])) @ M
    return M


def finite_difference_monodromy(model: Model, y0, A: float, f: float, periods: int,
                                steps=(1e-9, 1e-7, 1e-9, 1e-7), stuck: bool | None = None) -> np.ndarray:
    """d y(T) / d y(0) by central differences of the flow map (a check on `flow`)."""
    y0 = np.asarray(y0, dtype=float)
    M = np.empty((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = steps[j]
        a = flow(model, y0 + e, A, f, periods, with_monodromy=False, stuck=stuck).y1
        b = flow(model, y0 - e, A, f, periods, with_monodromy=False, stuck=stuck).y1
        M[:, j] = (a - b) / (2 * steps[j])
    return M
