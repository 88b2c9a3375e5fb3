"""Analysis primitives on the model's output: P-l-m-n classification, V_avg, PSD (paper Section 3).

classify() is what `./capsule classify`, the bifurcation sweeps and the tests use: simulate a
transient from the given state, then a window of whole excitation periods, read the Poincare
section (the state at every phase = 2 pi n) to find the period l, count back (k2) and front (k1)
impacts over l periods, and measure the average capsule velocity over the window.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .params import check_number, validate_excitation

if TYPE_CHECKING:
    from .dynamics import HybridState, Model, Segment
# The kernel (numba) and the integrator are imported by the functions that integrate: the
# crossing events and their names are read off a bag by the demo and `./capsule analyze`, and
# importing numba for them took 0.5 s of each such process.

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
    from . import _kernel as K
    from .dynamics import Segment, advance, initial_state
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
    from . import _kernel as K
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


# --- The crossing events of a run --------------------------------------------------------------
# Each has one name, used as written here by the demo's outcome, `./capsule analyze`, the
# controller's status text and the README ("Crossing events"). The first three are facts of the
# trajectory; `engaged_at` and `cleared_at` are the controller's own beliefs, read from its status.
CROSSING_EVENTS = {
    "engaged_at": "model time at which the controller engaged the fold (its phase turned 'engaged': "
                  "progress stalled); the last engagement before the fold was crossed",
    "crossed_at": "model time at which the capsule first passed the fold's far end: the first output "
                  "sample with x_c beyond it (crossed())",
    "time_to_cross": "crossed_at - engaged_at: how long the controller took from engagement to crossing",
    "contact": "fold contact episodes: the recorded H_fold flag set (x_c on the fold), from the first "
               "sample in contact to the first out of it, gaps shorter than merge_gap joined; each left "
               "forward (past the far end), backward, or still in contact at the end",
    "cleared_at": "model time at which the controller believed the fold behind the capsule (x_c past "
                  "its stall point by clear_distance, phase 'crossed'): its estimate, after crossed_at",
}


@dataclass
class ContactEpisode:
    begin: float
    end: float | None          # None: still in contact when the data ends
    x_begin: float
    x_end: float | None

    @property
    def left(self) -> str | None:
        """'forward' or 'backward' (None: still in contact). Contact begins at one end of the fold
        and ends at one of its two ends, so ending ahead of where it began is leaving past the far
        end, which `crossed` says with the fold's geometry."""
        if self.end is None or self.x_end is None:
            return None
        return "forward" if self.x_end > self.x_begin else "backward"


def contact_episodes(t, contact, x_c, merge_gap: float = 0.05) -> list[ContactEpisode]:
    """Fold contact intervals of a sampled run (gaps shorter than merge_gap joined: impacts make
    contact flicker while a fold is being crossed)."""
    t, x_c = np.asarray(t), np.asarray(x_c)
    c = np.asarray(contact, dtype=bool)
    if not c.any():
        return []
    edges = np.diff(c.astype(np.int8), prepend=0, append=0)
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]   # ends exclusive
    spans: list[list[int]] = []
    for a, b in zip(starts.tolist(), ends.tolist()):
        if spans and t[a] - t[spans[-1][1] - 1] < merge_gap:
            spans[-1][1] = b
        else:
            spans.append([a, b])
    out = []
    for a, b in spans:
        open_end = b >= len(t)
        out.append(ContactEpisode(float(t[a]), None if open_end else float(t[b]), float(x_c[a]),
                                  None if open_end else float(x_c[b])))
    return out


@dataclass
class FoldCrossing:
    """The crossing events (CROSSING_EVENTS) of one fold, in model time [s]; None: did not happen."""

    fold: int                  # 1, 2, ... in order along x
    g_b: float | None          # where contact with the fold begins [m] (None: unknown)
    far_end: float | None      # where it ends [m] (None: unknown, crossed_at then unknown too)
    crossed_at: float | None = None
    engaged_at: float | None = None
    time_to_cross: float | None = None
    cleared_at: float | None = None
    contact: list[ContactEpisode] = field(default_factory=list)

    def to_json(self) -> dict:
        d = asdict(self)
        d["contact"] = [{**asdict(e), "left": e.left} for e in self.contact]
        return d

    @classmethod
    def from_json(cls, d: dict) -> "FoldCrossing":
        eps = [ContactEpisode(e["begin"], e["end"], e["x_begin"], e["x_end"]) for e in d["contact"]]
        return cls(**{**d, "contact": eps})


def phase_entries(stamps, labels, label: str) -> list[float]:
    """Stamps at which a controller status sequence enters phase `label` (from another phase)."""
    out, prev = [], None
    for s, lab in zip(stamps, labels):
        lab = str(lab)
        if lab == label and prev != label:
            out.append(float(s))
        prev = lab
    return out


def crossing_events(t, x_c, folds: list[tuple[float | None, float | None]], contact=None,
                    status: tuple | None = None, merge_gap: float = 0.05) -> list[FoldCrossing]:
    """The crossing events of a sampled run, one FoldCrossing per fold of `folds` ((g_b, far end)
    in x order). `contact`: the H_fold flag per sample (contact episodes); `status`: the
    controller's (stamps, phase labels) in order (engaged_at, cleared_at). A fold's engagement is
    the controller's last one after the previous fold was crossed and at or before this one was
    (a kick can carry the capsule over two folds: the second then has none); its clearing the
    first entry into 'crossed' after that engagement."""
    engaged = phase_entries(status[0], status[1], "engaged") if status is not None else []
    cleared = phase_entries(status[0], status[1], "crossed") if status is not None else []
    episodes = contact_episodes(t, contact, x_c, merge_gap) if contact is not None else []
    out: list[FoldCrossing] = []
    prev = -math.inf
    for k, (g_b, far_end) in enumerate(folds, start=1):
        fc = FoldCrossing(k, g_b, far_end)
        fc.crossed_at = crossed(t, x_c, far_end) if far_end is not None else None
        until = fc.crossed_at if fc.crossed_at is not None else math.inf
        mine = [e for e in engaged if prev < e <= until]
        fc.engaged_at = mine[-1] if mine else None
        if fc.engaged_at is not None:
            fc.cleared_at = next((c for c in cleared if c >= fc.engaged_at), None)
            if fc.crossed_at is not None:
                fc.time_to_cross = fc.crossed_at - fc.engaged_at
        if g_b is not None and far_end is not None:   # the episodes that began on this fold
            fc.contact = [e for e in episodes if g_b - 1e-6 <= e.x_begin <= far_end + 1e-6]
        out.append(fc)
        if fc.crossed_at is not None:
            prev = fc.crossed_at
    return out


def _t(v: float | None) -> str:
    return "none" if v is None else f"{v:.3f} s"


def format_crossing(fc: FoldCrossing) -> str:
    """One line with the events of a fold, under their CROSSING_EVENTS names."""
    where = (f" (g_b {fc.g_b * 1e3:.2f} mm, far end {fc.far_end * 1e3:.2f} mm)"
             if fc.g_b is not None and fc.far_end is not None else "")
    contact = "; ".join(f"{e.begin:.4f}..{e.end:.4f} s left {e.left}" if e.end is not None
                        else f"{e.begin:.4f} s.. still in contact" for e in fc.contact) or "none"
    return (f"fold {fc.fold}{where}: engaged_at {_t(fc.engaged_at)}, crossed_at {_t(fc.crossed_at)}, "
            f"time_to_cross {_t(fc.time_to_cross)}, cleared_at {_t(fc.cleared_at)}; contact {contact}")
