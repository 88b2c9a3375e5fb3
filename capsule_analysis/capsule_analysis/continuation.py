"""Path-following of periodic orbits of the hybrid capsule model (paper Section 4).

Method, and why:
- Periodic orbits by *single shooting* on the stroboscopic map: the flow map is the model's
  event-located integrator itself (any sequence of impacts, stick and slip is followed as the
  simulator follows it), and the unknowns are the state at phase 0. Multiple shooting over
  event-delimited segments (COCO's 'hspo') fixes the event sequence in advance and must be
  re-meshed whenever a segment appears or vanishes; single shooting needs no such bookkeeping
  and is well conditioned here because the orbits followed have moderate multipliers
  (|mu| < ~10 over their period). The period is l excitation periods (P-l-m-n).
- Translation invariance: without a fold the flow commutes with shifts of x_c, so the orbit is
  periodic in (v_c, x_r, v_r) only; x_c is dropped from the unknowns and the trivial multiplier
  1 of the shift is dropped from the spectrum. V_avg = (x_c(T) - x_c(0)) / T. An orbit held
  against a fold is periodic in x_c too and is solved in all four components.
- A section point that is stuck (v_c = 0 on the sliding manifold) has v_c fixed to 0 and
  removed from the unknowns (the dimension reduction of the stick phase).
- Monodromy from saltation matrices at every event (monodromy.py), exact for this piecewise
  affine field and checked against finite differences of the flow in the tests; the
  derivative of the map in A (and f) by central differences of the flow (one parameter, two
  extra shots).
- Pseudo-arclength continuation in scaled variables (mm, mN, 0.1 m/s), tangent from the
  null vector of the shooting Jacobian, Newton corrector on the bordered system, step control
  by Newton iteration count.
- Special points: fold of limit cycles where dA/ds changes sign (a multiplier crosses +1),
  period doubling where det(M + I) changes sign (a multiplier crosses -1), and V_avg = 0; each
  located by a secant search along the branch with the corrector re-run at every trial.
- Two-parameter continuation of V_avg = 0 in (A, f): the shooting equations bordered with
  V_avg = 0, followed by pseudo-arclength in (A, f) (Fig. 11a).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from capsule_model.analysis import classify
from capsule_model.dynamics import IntegrationError, Model
from .monodromy import FlowResult, GrazingError, flow

# Scales of (x_c, v_c, x_r, v_r) and of (A, f) in the continuation's coordinates.
STATE_SCALE = np.array([1e-3, 0.1, 1e-3, 0.1])
A_SCALE = 1e-3      # N: arclength is measured in mN
F_SCALE = 1.0       # Hz
DA_FD = 1e-7        # N, central-difference step for d/dA
DF_FD = 1e-6        # Hz, central-difference step for d/df


class ContinuationError(RuntimeError):
    """The corrector could not converge to a periodic orbit."""


# What a failed corrector step can raise (ValueError: a trial left the model's parameter ranges).
_FAILURES = (ContinuationError, IntegrationError, GrazingError, np.linalg.LinAlgError, ValueError)


@dataclass
class OrbitPoint:
    """A periodic orbit on a branch: section state y0 (x_c = 0), parameters, stability."""

    amplitude: float
    frequency: float
    periods: int                  # l
    y0: np.ndarray                # (x_c, v_c, x_r, v_r) at phase 0
    stuck: bool                   # section point on the sliding manifold
    multipliers: np.ndarray       # nontrivial Floquet multipliers
    v_avg: float                  # [m/s]
    impacts: str                  # "m-n": back and front impacts over the period
    tangent: np.ndarray | None = None
    residual: float = 0.0

    @property
    def stable(self) -> bool:
        return bool(np.max(np.abs(self.multipliers)) < 1.0) if len(self.multipliers) else True

    @property
    def label(self) -> str:
        return f"P-{self.periods}-{self.impacts}"

    def to_json(self) -> dict:
        return {"amplitude": self.amplitude, "frequency": self.frequency, "label": self.label,
                "v_avg": self.v_avg, "stable": self.stable,
                "multipliers": [[float(m.real), float(m.imag)] for m in self.multipliers],
                "y0": [float(v) for v in self.y0], "stuck": self.stuck}


@dataclass
class SpecialPoint:
    type: str                     # fold | period_doubling | v_avg_zero
    amplitude: float
    frequency: float
    v_avg: float
    point: OrbitPoint | None = None

    def to_json(self) -> dict:
        return {"type": self.type, "amplitude": self.amplitude, "frequency": self.frequency,
                "v_avg": self.v_avg}


@dataclass
class Branch:
    points: list[OrbitPoint] = field(default_factory=list)
    special: list[SpecialPoint] = field(default_factory=list)
    stop_reason: str = ""
    event_changes: list[tuple[float, str, str]] = field(default_factory=list)   # (A, before, after)


class ShootingProblem:
    """G(z, p) = y(T; z, p)[active] - z for the orbit of l periods; p = (A,) or (A, f)."""

    def __init__(self, model: Model, periods: int, stuck: bool, translation_invariant: bool = True,
                 frequency: float | None = None):
        self.model = model
        self.l = int(periods)
        self.stuck = bool(stuck)
        self.translation_invariant = translation_invariant
        act = [] if translation_invariant else [0]
        act += [2, 3] if stuck else [1, 2, 3]
        self.active = np.array(act)
        self.frequency = frequency

    def full_state(self, z: np.ndarray) -> np.ndarray:
        y = np.zeros(4)
        y[self.active] = z
        return y

    def run(self, z: np.ndarray, A: float, f: float, monodromy: bool = True) -> FlowResult:
        r = flow(self.model, self.full_state(z), A, f, self.l, with_monodromy=monodromy,
                 stuck=True if self.stuck else None)
        if self.stuck != (r.start.slide == 0):
            raise ContinuationError("the section point left the sliding manifold (stick/slip at phase 0)")
        return r

    def residual(self, r: FlowResult) -> np.ndarray:
        return r.y1[self.active] - r.y0[self.active]

    def dparam(self, z: np.ndarray, A: float, f: float, which: str) -> tuple[np.ndarray, float]:
        """d y1[active] / dp and d V_avg / dp for p = A or f, by central differences."""
        if which == "A":
            h = DA_FD
            a = self.run(z, A + h, f, monodromy=False)
            b = self.run(z, A - h, f, monodromy=False)
        else:
            h = DF_FD
            a = self.run(z, A, f + h, monodromy=False)
            b = self.run(z, A, f - h, monodromy=False)
        dy = (a.y1[self.active] - b.y1[self.active]) / (2 * h)
        dv = (a.v_avg - b.v_avg) / (2 * h)
        return dy, dv

    def multipliers(self, M: np.ndarray) -> np.ndarray:
        Ma = M[np.ix_(self.active, self.active)]
        mu = np.linalg.eigvals(Ma)
        return mu[np.argsort(-np.abs(mu))]

    def point(self, z, A, f, r: FlowResult, tangent=None) -> OrbitPoint:
        return OrbitPoint(A, f, self.l, self.full_state(z), self.stuck, self.multipliers(r.monodromy),
                          r.v_avg, r.label(), tangent,
                          float(np.max(np.abs(self.residual(r) / STATE_SCALE[self.active]))))


def orbit_from_simulation(model: Model, amplitude: float, frequency: float, transient: float = 3.0,
                          periods: int = 100, state=None):
    """The attractor that direct simulation reaches (from rest by default): (Classification, y0, stuck)."""
    c = classify(model, amplitude, frequency, transient=transient, periods=periods, state=state)
    if c.period is None:
        raise ContinuationError(f"direct simulation at A = {amplitude * 1e3:g} mN, f = {frequency:g} Hz "
                                f"reaches an irregular motion: no periodic orbit to start from")
    s = c.final_state
    return c, np.array([s.x_c, s.v_c, s.x_r, s.v_r]), s.slide == 0


def correct_at(prob: ShootingProblem, y0: np.ndarray, A: float, f: float, tol: float = 1e-11,
               max_iter: int = 12) -> OrbitPoint:
    """Newton on G(z) = 0 at fixed (A, f) from an approximate section state y0."""
    z = np.array(y0, dtype=float)[prob.active]
    if not prob.translation_invariant:
        pass
    sc = STATE_SCALE[prob.active]
    for _ in range(max_iter):
        r = prob.run(z, A, f)
        G = prob.residual(r)
        if np.max(np.abs(G / sc)) < tol:
            return prob.point(z, A, f, r)
        M = r.monodromy[np.ix_(prob.active, prob.active)]
        dz = np.linalg.solve(M - np.eye(len(z)), -G)
        z = z + dz
    raise ContinuationError(f"Newton did not converge at A = {A * 1e3:.6g} mN (|G| = {np.max(np.abs(G / sc)):.3g})")


class _Arclength:
    """Pseudo-arclength machinery on w = (z / scale, params / scale)."""

    def __init__(self, prob: ShootingProblem, f: float, two_param: bool = False):
        self.prob = prob
        self.f = f
        self.two = two_param
        sc = list(STATE_SCALE[prob.active]) + [A_SCALE] + ([F_SCALE] if two_param else [])
        self.sc = np.array(sc)
        self.n = len(prob.active)

    def unpack(self, w):
        x = w * self.sc
        z = x[:self.n]
        A = x[self.n]
        f = x[self.n + 1] if self.two else self.f
        return z, A, f

    def pack(self, z, A, f):
        x = list(z) + [A] + ([f] if self.two else [])
        return np.array(x) / self.sc

    def system(self, w):
        """(F, DF, flow result): shooting equations (+ V_avg = 0) and their Jacobian in w."""
        z, A, f = self.unpack(w)
        r = self.prob.run(z, A, f)
        act = self.prob.active
        scz = self.sc[:self.n]
        G = self.prob.residual(r) / scz
        M = r.monodromy[np.ix_(act, act)]
        DGz = ((M - np.eye(self.n)) * scz[None, :]) / scz[:, None]
        dyA, dvA = self.prob.dparam(z, A, f, "A")
        cols = [DGz, (dyA * A_SCALE / scz)[:, None]]
        if not self.two:
            return G, np.hstack(cols), r
        dyf, dvf = self.prob.dparam(z, A, f, "f")
        cols.append((dyf * F_SCALE / scz)[:, None])
        # V_avg = (x_c(T) - x_c(0)) / T with x_c(0) = 0 (or the x_c unknown); T = l / f
        T = r.duration
        dv_dz = (r.monodromy[0, act] - (act == 0)) / T * scz
        V_SCALE = 1e-3
        F = np.concatenate([G, [r.v_avg / V_SCALE]])
        row = np.concatenate([dv_dz, [dvA * A_SCALE, dvf * F_SCALE]]) / V_SCALE
        return F, np.vstack([np.hstack(cols), row[None, :]]), r

    @staticmethod
    def tangent(DF, prev=None):
        _, _, vt = np.linalg.svd(DF)
        t = vt[-1]
        if prev is not None and float(t @ prev) < 0:
            t = -t
        return t / np.linalg.norm(t)

    def correct(self, w_pred, t_pred, tol=1e-10, max_iter=10):
        w = w_pred.copy()
        for it in range(max_iter):
            F, DF, r = self.system(w)
            Fa = np.concatenate([F, [t_pred @ (w - w_pred)]])
            if np.max(np.abs(F)) < tol and it > 0:
                return w, DF, r, it
            Ja = np.vstack([DF, t_pred[None, :]])
            dw = np.linalg.solve(Ja, -Fa)
            w = w + dw
            if np.max(np.abs(dw)) < 1e-12 and np.max(np.abs(F)) < 1e-8:
                F, DF, r = self.system(w)
                return w, DF, r, it + 1
        raise ContinuationError(f"corrector did not converge (|F| = {np.max(np.abs(F)):.3g})")


def _det_plus_one(mu: np.ndarray) -> float:
    return float(np.real(np.prod(mu + 1.0)))


def continue_amplitude(model: Model, start: OrbitPoint, direction: int = +1, a_min: float = 0.0,
                       a_max: float = 10.0, ds: float = 0.05, ds_min: float = 1e-4, ds_max: float = 0.25,
                       max_steps: int = 400, translation_invariant: bool = True,
                       progress: Callable[[OrbitPoint], None] | None = None) -> Branch:
    """Follow the orbit `start` in A (direction +1 up, -1 down) until A leaves [a_min, a_max],
    max_steps, or the corrector fails at the smallest step. ds is in mN of arclength."""
    prob = ShootingProblem(model, start.periods, start.stuck, translation_invariant)
    arc = _Arclength(prob, start.frequency)
    w = arc.pack(start.y0[prob.active], start.amplitude, start.frequency)
    F, DF, r = arc.system(w)
    t = arc.tangent(DF)
    if t[arc.n] * direction < 0:
        t = -t
    branch = Branch()
    cur = prob.point(*arc.unpack(w), r, tangent=t)
    branch.points.append(cur)
    seq = _event_sequence(r)
    ws = [w]
    for _ in range(max_steps):
        try:
            w_new, DF_new, r_new, its = arc.correct(w + ds * t, t)
        except _FAILURES:
            ds *= 0.5
            if ds < ds_min:
                branch.stop_reason = "corrector failed at the smallest step"
                break
            continue
        t_new = arc.tangent(DF_new, t)
        # a corrector that lands far from its predictor, or a tangent that turns sharply, has
        # jumped to another part of the branch (typical near corner collisions of events)
        if (np.linalg.norm(w_new - (w + ds * t)) > 0.5 * ds or float(t_new @ t) < 0.8) and ds > 2 * ds_min:
            ds *= 0.5
            continue
        nxt = prob.point(*arc.unpack(w_new), r_new, tangent=t_new)
        if any(_retraces(ws, v, tol=2e-3) for v in _shifted_copies(arc, prob, w_new)):
            branch.stop_reason = (f"branch retraces itself at A = {nxt.amplitude * 1e3:.4f} mN "
                                  f"(turned back at a non-smooth point)")
            break
        ws.append(w_new)
        seq_new = _event_sequence(r_new)
        if seq_new != seq:
            branch.event_changes.append((nxt.amplitude, seq, seq_new))
        _detect(arc, prob, branch, w, t, ds, cur, nxt)
        branch.points.append(nxt)
        if progress:
            progress(nxt)
        w, t, cur, seq = w_new, t_new, nxt, seq_new
        ds = min(ds_max, ds * 1.5) if its <= 3 else (ds * 0.6 if its >= 6 else ds)
        if not (a_min <= cur.amplitude <= a_max):
            branch.stop_reason = f"A left [{a_min * 1e3:g}, {a_max * 1e3:g}] mN"
            break
    else:
        branch.stop_reason = f"{max_steps} steps"
    return branch


def _shifted_copies(arc, prob, w) -> list[np.ndarray]:
    """w and the section points of the same orbit 1 .. l-1 excitation periods later: an orbit of
    period l is l fixed points of the l-period map, and a branch may turn from one to another."""
    out = [w]
    if prob.l == 1:
        return out
    z, A, f = arc.unpack(w)
    y = prob.full_state(z)
    for _ in range(prob.l - 1):
        r = flow(prob.model, y, A, f, 1, with_monodromy=False, stuck=True if prob.stuck else None)
        y = r.y1.copy()
        if prob.translation_invariant:
            y[0] = 0.0
        out.append(arc.pack(y[prob.active], A, f))
    return out


def _retraces(ws, w, tol) -> bool:
    """w lies within tol (scaled units) of the polyline through the branch points older than
    the last five: the continuation has turned back onto the part of the branch it came by."""
    if len(ws) < 7:
        return False
    P = np.array(ws[:-5])
    a, b = P[:-1], P[1:]
    ab = b - a
    s = np.clip(np.einsum("ij,ij->i", w - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
    d = np.linalg.norm(a + s[:, None] * ab - w, axis=1)
    return bool(np.min(d) < tol)


def _event_sequence(r: FlowResult) -> str:
    return ",".join(str(int(k)) for k in r.events["kind"])


def _detect(arc, prob, branch, w, t, ds, a: OrbitPoint, b: OrbitPoint):
    """Locate special points between consecutive branch points a and b."""
    tests = {
        "fold": lambda p: float(p.tangent[arc.n]),
        "period_doubling": lambda p: _det_plus_one(p.multipliers),
        "v_avg_zero": lambda p: p.v_avg,
    }
    if not prob.translation_invariant:
        tests.pop("v_avg_zero")        # an orbit held by the fold has V_avg = 0 identically
    for name, phi in tests.items():
        fa, fb = phi(a), phi(b)
        if fa == 0.0 or fa * fb >= 0.0:
            continue
        p = _locate(arc, prob, w, t, ds, phi, fa, fb)
        if p is None:
            continue
        if any(s.type == name and abs(s.amplitude - p.amplitude) < 1e-8 for s in branch.special):
            continue
        branch.special.append(SpecialPoint(name, p.amplitude, p.frequency, p.v_avg, p))


def _locate(arc, prob, w, t, ds, phi, fa, fb, tol=1e-7, max_iter=40) -> OrbitPoint | None:
    """Root of phi along the step from w: Illinois (regula falsi) in the step fraction."""
    lo, hi, flo, fhi = 0.0, 1.0, fa, fb
    best = None
    side = 0
    for _ in range(max_iter):
        th = hi - fhi * (hi - lo) / (fhi - flo)
        if not (lo < th < hi):
            th = 0.5 * (lo + hi)
        try:
            w_th, DF, r, _ = arc.correct(w + th * ds * t, t)
        except _FAILURES:
            return best
        p = prob.point(*arc.unpack(w_th), r, tangent=arc.tangent(DF, t))
        v = phi(p)
        best = p
        if (hi - lo) * ds < tol or v == 0.0:
            break
        if v * flo < 0:
            hi, fhi = th, v
            if side == -1:
                flo *= 0.5
            side = -1
        else:
            lo, flo = th, v
            if side == 1:
                fhi *= 0.5
            side = 1
    return best


def continue_v_avg_zero(model: Model, p0: SpecialPoint, f_min: float, f_max: float, ds: float = 0.1,
                        ds_min: float = 1e-4, ds_max: float = 0.5, max_steps: int = 200,
                        directions=(+1, -1), progress=None) -> list[OrbitPoint]:
    """Follow V_avg = 0 in (A, f) from the V_avg = 0 orbit p0.point until f leaves [f_min, f_max]."""
    start = p0.point
    prob = ShootingProblem(model, start.periods, start.stuck, True)
    arc = _Arclength(prob, start.frequency, two_param=True)
    out: list[list[OrbitPoint]] = []
    for direction in directions:
        w = arc.pack(start.y0[prob.active], start.amplitude, start.frequency)
        w, DF, r, _ = arc.correct(w, arc.tangent(arc.system(w)[1]))
        t = arc.tangent(DF)
        if t[-1] * direction < 0:
            t = -t
        pts = [prob.point(*arc.unpack(w), r, tangent=t)]
        h = ds
        for _ in range(max_steps):
            try:
                w_new, DF_new, r_new, its = arc.correct(w + h * t, t)
            except _FAILURES:
                h *= 0.5
                if h < ds_min:
                    break
                continue
            t = arc.tangent(DF_new, t)
            w = w_new
            p = prob.point(*arc.unpack(w), r_new, tangent=t)
            pts.append(p)
            if progress:
                progress(p)
            h = min(ds_max, h * 1.5) if its <= 3 else (h * 0.6 if its >= 6 else h)
            if not (f_min <= p.frequency <= f_max):
                break
        out.append(pts)
    back = out[1][::-1] if len(out) > 1 else []
    return back[:-1] + out[0] if back else out[0]
