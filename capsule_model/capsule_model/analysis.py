"""Analysis primitives on the model's output: P-l-m-n classification, V_avg, PSD (paper Section 3).

classify() is what `./capsule classify`, the bifurcation sweeps and the tests use: simulate a
transient from the given state, then a window of whole excitation periods, read the Poincare
section (the state at every phase = 2 pi n) to find the period l, count back (k2) and front (k1)
impacts over l periods, and measure the average capsule velocity over the window.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from . import _kernel as K
from .dynamics import HybridState, Model, Segment, advance, initial_state
from .params import check_number, validate_excitation

# Poincare points closer than these (per component: x_r, v_r, v_c) are the same point.
PERIOD_TOL = (1e-7, 1e-5, 1e-5)
# |V_avg| below this is "stopped" [m/s] (0.01 mm/s: less than a millimetre in 100 s).
STOPPED_SPEED = 1e-5


@dataclass
class Classification:
    label: str                       # "P-l-m-n" or "irregular"
    period: int | None               # l, None if irregular
    back_impacts: int | None         # m: k2 contacts over l periods
    front_impacts: int | None        # n: k1 contacts over l periods
    v_avg: float                     # average capsule velocity over the window [m/s]
    direction: str                   # forward | backward | stopped
    amplitude: float                 # [N]
    frequency: float                 # [Hz]
    transient: float                 # [s]
    periods: int
    crossed: bool | None = None      # with a fold: x_c passed the fold's far end
    crossing_time: float | None = None   # first time x_c passed it [s]
    fold_far_end: float | None = None    # [m]
    x_c_final: float = 0.0
    poincare_v_r: list[float] = field(default_factory=list)   # v_r at each section in the window
    final_state: HybridState | None = None

    def to_json(self) -> dict:
        d = asdict(self)
        d.pop("final_state", None)
        return d


def find_period(points: np.ndarray, max_period: int, tol=PERIOD_TOL) -> int | None:
    """Smallest l <= max_period with points[i + l] == points[i] (within tol) over the window."""
    n = len(points)
    scale = np.asarray(tol)
    for l in range(1, max_period + 1):
        if n < 2 * l + 1:
            break
        d = np.abs(points[l:] - points[:-l]) / scale
        if np.all(d <= 1.0):
            return l
    return None


def direction_of(v_avg: float) -> str:
    if v_avg > STOPPED_SPEED:
        return "forward"
    if v_avg < -STOPPED_SPEED:
        return "backward"
    return "stopped"


def classify(model: Model, amplitude: float, frequency: float, transient: float = 3.0,
             periods: int = 100, max_period: int = 12, state: HybridState | None = None,
             fold_far_end: float | None = None, dt_out: float = 1e-3) -> Classification:
    """Classify the motion reached from `state` (zero state by default) at constant (A, f)."""
    A, f = validate_excitation(amplitude, frequency)
    transient = check_number("transient", transient, 0.0, 1e4, unit="s")
    periods = int(check_number("periods", periods, 1, 1e6))
    state = state or initial_state(model, dt_out=dt_out)
    t_start = state.t
    # run the transient up to a whole number of periods so that the window starts on the section
    n_tr = math.ceil(transient * f - 1e-9)
    parts = []
    st = state
    for t_end in _chunks(t_start, t_start + n_tr / f):
        st, seg = advance(model, st, t_end, A, f, dt_out=dt_out)
        parts.append(seg)
    st0 = st
    win = []
    for t_end in _chunks(st0.t, st0.t + periods / f):
        st, seg = advance(model, st, t_end, A, f, dt_out=dt_out)
        win.append(seg)
    w = Segment.concat(win)
    pc = w.poincare
    pts = np.stack([pc["x_r"], pc["v_r"], pc["v_c"]], axis=1)
    l = find_period(pts, max_period)
    duration = st.t - st0.t
    v_avg = (st.x_c - st0.x_c) / duration if duration > 0 else 0.0
    if l is not None and len(pc) >= l and periods % l:
        # average over whole orbit periods only, so that V_avg does not depend on the window's phase
        j = (len(pc) // l) * l - 1
        v_avg = (pc["x_c"][j] - st0.x_c) / (pc["t"][j] - st0.t)
    if l is None:
        label, m, n = "irregular", None, None
    else:
        ev = w.events
        k2 = np.count_nonzero(ev["kind"] == K.EV_K2_BEGIN)
        k1 = np.count_nonzero(ev["kind"] == K.EV_K1_BEGIN)
        m = int(round(k2 * l / periods))
        n = int(round(k1 * l / periods))
        label = f"P-{l}-{m}-{n}"
    res = Classification(label, l, m, n, float(v_avg), direction_of(v_avg), A, f, n_tr / f, periods,
                         x_c_final=st.x_c, poincare_v_r=[float(v) for v in pc["v_r"]], final_state=st)
    if fold_far_end is not None:
        all_parts = Segment.concat(parts + win)
        res.crossed, res.crossing_time = crossing_time(all_parts, fold_far_end)
        res.fold_far_end = fold_far_end
    return res


def crossed(t: np.ndarray, x_c: np.ndarray, far_end: float) -> float | None:
    """The one definition of "crossed a fold": x_c passed the fold's far end (x_c > far_end).
    Returns the time of the first sample beyond it, None if there is none. The classifier, the
    closed-loop harness and the demo all ask this; the controller's own belief (x_c past its
    stall point by clear_distance) is its estimate of it, not a second definition."""
    past = np.nonzero(np.asarray(x_c) > far_end)[0]
    return float(np.asarray(t)[past[0]]) if len(past) else None


def crossing_time(seg: Segment, far_end: float) -> tuple[bool, float | None]:
    """`crossed` on a segment, refined to the located fold event at far_end (moving forward)
    where the fold ends there: (crossed?, when)."""
    ev = seg.events
    at_end = ev[(np.abs(ev["x_c"] - far_end) <= 1e-12) & (ev["v_c"] > 0)
                & np.isin(ev["kind"], [K.EV_FOLD_END, K.EV_FOLD_SEGMENT])]
    if len(at_end):
        return True, float(at_end["t"][0])
    t = crossed(seg.t, seg.x_c, far_end)
    return t is not None, t


def _chunks(t0: float, t1: float, chunk: float = 1.0):
    t = t0
    while t < t1 - 1e-12:
        t = min(t1, t + chunk)
        yield t
    if t0 >= t1:
        yield t1


def average_velocity(seg: Segment, t_from: float | None = None) -> float:
    """(x_c(end) - x_c(t_from)) / elapsed over the samples of a segment [m/s]."""
    i = 0 if t_from is None else int(np.searchsorted(seg.t, t_from))
    if len(seg.t) - i < 2:
        return 0.0
    return float((seg.x_c[-1] - seg.x_c[i]) / (seg.t[-1] - seg.t[i]))


def velocity_psd(seg: Segment, t_from: float | None = None, nperseg: int | None = None):
    """Welch PSD of the capsule velocity v_c: (frequencies [Hz], PSD [(m/s)^2/Hz])."""
    from scipy.signal import welch

    i = 0 if t_from is None else int(np.searchsorted(seg.t, t_from))
    v = seg.v_c[i:]
    fs = 1.0 / float(np.median(np.diff(seg.t)))
    return welch(v, fs=fs, nperseg=nperseg or min(len(v), 2**14))
