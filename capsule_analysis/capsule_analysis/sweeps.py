"""Parameter sweeps over the model: what one point of a sweep computes, tasks, and ranges.

A point is the steady motion reached at (A, f) from a given hybrid state: its Poincare values
of v_r, the P-l-m-n label, V_avg, and, with a fold, its fate: crossed or not, and whether the
steady motion is free (backward, forward) or held by the fold (forward stopped by the fold,
backward stopped by the fold: the backgrounds of the paper's Figs. 3 and 6). Tasks are lists of
points: independent points from rest (parallel), or chains that carry the last state on to the
next amplitude (the paper's forward and backward sweeps for coexisting attractors). Tasks are
plain picklable objects run by `run_task` on any executor (executor.py).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from decimal import Decimal, InvalidOperation
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from capsule_model.dynamics import HybridState, Model
# The integrator (numba) is imported where a point is computed: `./capsule sweep` checks its
# options (parse_range, SweepInputError) first, without it.

# Motions (background colours of the paper's bifurcation diagrams).
MOTIONS = ("backward", "forward", "forward_stopped", "backward_stopped", "stopped", "undecided")
# A capsule this far (m) from the fold's ends is out of reach of it within a period.
FOLD_MARGIN = 2e-3
DT_OUT = 1e-3


class SweepInputError(ValueError):
    """A sweep's input is unusable (range, fold, scheduler): raised before any work starts."""


def parse_range(text: str, name: str = "amplitude", unit: str = "N") -> np.ndarray:
    """'START:STOP:STEP' (STOP included) or a single value, in `unit`; for amplitudes an
    explicit 'mN' suffix on a value means millinewtons (e.g. 5mN:220mN:1mN)."""
    s = str(text).strip()
    if not s:
        raise SweepInputError(f"--{name}: empty range (expected START:STOP:STEP or a single value)")
    parts = s.split(":")
    if len(parts) not in (1, 3):
        raise SweepInputError(f"--{name} {s!r}: expected START:STOP:STEP or a single value")
    vals = [_parse_value(p, name, unit) for p in parts]
    if len(vals) == 1:
        return np.array([float(vals[0])])
    start, stop, step = vals
    if step <= 0:
        raise SweepInputError(f"--{name} {s!r}: step must be positive (got {step})")
    if stop < start:
        raise SweepInputError(f"--{name} {s!r}: reversed range (STOP < START); give it increasing, "
                              f"sweeps in both directions come from --both-directions")
    n = (stop - start) / step
    count = int(n.to_integral_value(rounding="ROUND_FLOOR")) + 1
    out = np.array([float(start + i * step) for i in range(count)])
    if len(out) == 0:
        raise SweepInputError(f"--{name} {s!r}: empty range")
    if len(out) > 200000:
        raise SweepInputError(f"--{name} {s!r}: {len(out)} values, more than 200000")
    return out


def _parse_value(p: str, name: str, unit: str) -> Decimal:
    p = p.strip()
    scale = Decimal(1)
    low = p.lower()
    # a unit suffix only after a number: "nan" does not end in the unit N ("'na' is not a number")
    if unit == "N" and low.endswith("mn") and (low[:-2][-1:].isdigit() or low[:-2].endswith(".")):
        p, scale = p[:-2], Decimal("0.001")
    elif unit and low.endswith(unit.lower()) and (low[:-len(unit)][-1:].isdigit() or low[:-len(unit)].endswith(".")):
        p = p[:-len(unit)]
    try:
        v = Decimal(p.strip()) * scale
    except InvalidOperation:
        raise SweepInputError(f"--{name}: {p!r} is not a number") from None
    if not v.is_finite():
        raise SweepInputError(f"--{name}: {p!r} is not a finite number")
    return v


@dataclass
class PointSettings:
    transient: float = 3.0        # [s] skipped before the first window
    # 120 periods: a whole number of orbit periods for l = 1-6, 8, 10, 12, so that V_avg over the
    # window does not depend on where in its orbit the window starts
    periods: int = 120            # excitation periods per analysis window
    max_time: float = 200.0       # [s] of model time to decide a fold's fate before "undecided"


@dataclass
class PointResult:
    amplitude: float
    frequency: float
    sweep: str                    # rest | forward | backward
    label: str
    period: int | None
    v_avg: float
    direction: str
    motion: str                   # one of MOTIONS
    crossed: bool | None          # with a fold: x_c passed its far end at some time
    crossing_time: float | None   # [s] after the point's start (skipped periods included)
    x_c_final: float
    model_time: float             # model time simulated (skipped periods included) [s]
    poincare_v_r: np.ndarray
    final_state: HybridState | None = field(default=None, repr=False)
    error: str = ""


def _fold_extent(model: Model) -> tuple[float, float] | None:
    b = model.fold.breaks
    if b.shape[0] < 2:
        return None
    return float(b[0]), float(b[-1])


def _shift(state: HybridState, dx: float) -> HybridState:
    """The same phase of the same periodic orbit a whole number of orbit periods later, moved by
    dx: exact for a periodic orbit away from the fold (the flow is invariant under shifts of x_c
    there). The clock is not moved (the phase is what the dynamics sees): model time stays
    small, where the integrator's event location has its full resolution."""
    return replace(state, x_c=state.x_c + dx)


def settle(model: Model, amplitude: float, frequency: float, state: HybridState | None = None,
           settings: PointSettings = PointSettings(), sweep: str = "rest") -> PointResult:  # noqa: B008 (frozen)
    """The steady motion from `state` (rest by default) at constant (A, f), and with a fold its fate.

    Without a fold this is one `classify`. With a fold, analysis windows follow one another
    until the capsule is beyond the fold moving forward (forward, crossed), before it moving
    backward (backward), or periodic with V_avg = 0 in contact with it (forward/backward
    stopped by the fold, by the side it is held on). While a periodic capsule is still far
    from the fold, whole periods are skipped by translation (see _shift), which keeps slow
    approaches (0.5 mm/s at 35 Hz) cheap.
    """
    from capsule_model.analysis import classify
    from capsule_model.dynamics import initial_state
    extent = _fold_extent(model)
    state = state or initial_state(model, dt_out=DT_OUT)
    t0 = state.t
    far = extent[1] if extent else None
    c = classify(model, amplitude, frequency, settings.transient, settings.periods, state=state,
                 fold_far_end=far, dt_out=DT_OUT)
    if extent is None:
        return _result(c, sweep, c.direction if c.direction != "stopped" else "stopped", None, None, t0)
    g_b, far = extent
    crossed, t_cross = bool(c.crossed), c.crossing_time
    motion = "undecided"
    skipped = 0.0         # [s] of orbit periods skipped by translation
    windows = 1
    settled = False       # the last window followed a transient with the fold out of reach
    while True:
        s = c.final_state
        x = s.x_c
        periodic = c.period is not None
        in_contact = 0 <= s.seg < model.fold.contact.shape[0] and model.fold.contact[s.seg] == 1
        free = ((c.direction == "forward" and x > far + FOLD_MARGIN)
                or (c.direction == "backward" and x < g_b - FOLD_MARGIN))
        if free and not settled and (crossed or windows > 1):
            # the window may hold the transient of leaving the fold: skip one more transient
            c = classify(model, amplitude, frequency, settings.transient, settings.periods, state=s,
                         fold_far_end=far, dt_out=DT_OUT)
            settled = True
            windows += 1
            continue
        if free:
            motion = c.direction
            break
        if c.direction == "stopped" and periodic:
            if in_contact or g_b - FOLD_MARGIN < x < far + FOLD_MARGIN:
                motion = "forward_stopped" if x < 0.5 * (g_b + far) else "backward_stopped"
            else:
                motion = "stopped"
            break
        if s.t - t0 > settings.max_time:     # simulated time only: skipped periods are free
            break
        if periodic and c.v_avg != 0.0 and settings.periods % c.period == 0:
            step = c.v_avg * c.period / frequency          # displacement per orbit period
            if c.direction == "forward" and x + FOLD_MARGIN < g_b:
                n = int((g_b - FOLD_MARGIN - x) / step)
            elif c.direction == "backward" and x - FOLD_MARGIN > far:
                n = int((x - FOLD_MARGIN - far) / -step)
            else:
                n = 0
            if n > 0:
                s = _shift(s, n * step)
                skipped += n * c.period / frequency
        c = classify(model, amplitude, frequency, 0.0, settings.periods, state=s, fold_far_end=far,
                     dt_out=DT_OUT)
        windows += 1
        settled = False
        if c.crossed and not crossed:
            crossed, t_cross = True, c.crossing_time + skipped
    return _result(c, sweep, motion, crossed, t_cross, t0, skipped)


def _result(c, sweep, motion, crossed, t_cross, t0, skipped=0.0) -> PointResult:
    s = c.final_state
    t_cross = None if t_cross is None else t_cross - t0
    return PointResult(c.amplitude, c.frequency, sweep, c.label, c.period, c.v_avg, c.direction, motion,
                       crossed, t_cross, s.x_c, s.t - t0 + skipped, np.asarray(c.poincare_v_r), s)


@dataclass
class Task:
    """Points of one sweep: from rest each (chain=False) or carrying the state along (chain=True)."""

    model: Model
    sweep: str
    amplitudes: list[float]
    frequencies: list[float]
    chain: bool
    settings: PointSettings = field(default_factory=PointSettings)
    skip_first: bool = False      # a chain's first point duplicates the from-rest point

    def __len__(self) -> int:
        return len(self.amplitudes) - (1 if self.skip_first else 0)


def run_task(task: Task) -> list[PointResult]:
    """Run a task's points in order (picklable entry point for process pools and Dask)."""
    from capsule_model.dynamics import IntegrationError
    out: list[PointResult] = []
    state = None
    for i, (A, f) in enumerate(zip(task.amplitudes, task.frequencies)):
        try:
            r = settle(task.model, A, f, state if task.chain else None, task.settings, task.sweep)
        except IntegrationError as exc:
            r = PointResult(A, f, task.sweep, "error", None, float("nan"), "", "undecided", None, None,
                            float("nan"), 0.0, np.zeros(0), None, str(exc))
        if task.chain:
            state = r.final_state
            if state is not None:
                # the next point starts from this one's final state, on the output grid
                state = replace(state, sample=int(math.ceil(state.t / DT_OUT - 1e-9)))
        if not (task.skip_first and i == 0):
            out.append(r)
    return out


def chain_chunks(n: int, chain_length: int) -> list[tuple[int, int]]:
    """[start, stop) index ranges of chains of at most chain_length points (0: one chain)."""
    if chain_length <= 0 or chain_length >= n:
        return [(0, n)]
    return [(i, min(n, i + chain_length)) for i in range(0, n, chain_length)]


POINT_COLUMNS = ("sweep", "amplitude_N", "frequency_Hz", "label", "period", "v_avg_m_s", "direction",
                 "motion", "crossed", "crossing_time_s", "x_c_final_m", "model_time_s", "attractor",
                 "n_poincare", "error")


class ResultWriter:
    """Writes a sweep's results as they arrive, so that an interrupted sweep keeps what it did.

    points.csv and poincare.csv get one appended (and flushed) block per finished point;
    the .npz is rewritten at most every `npz_every` seconds and by `close()`, which also
    rewrites the CSVs sorted and records whether the sweep completed.
    """

    def __init__(self, out_dir, stem: str, meta: dict, npz_every: float = 10.0):
        import json
        from pathlib import Path

        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.stem = stem
        self.meta = dict(meta)
        self.results: list[PointResult] = []
        self.attractor: dict[int, int] = {}
        self.npz_every = npz_every
        self._last_npz = time.monotonic()
        self._json = json
        self._pts = open(self.dir / "points.csv", "w")
        self._pts.write(",".join(POINT_COLUMNS) + "\n")
        self._pc = open(self.dir / "poincare.csv", "w")
        self._pc.write("sweep,amplitude_N,frequency_Hz,v_r_m_s\n")

    @property
    def npz_path(self):
        return self.dir / f"{self.stem}.npz"

    def add(self, results: list[PointResult]) -> None:
        for r in results:
            self.results.append(r)
            self._pts.write(_csv_row(r, -1) + "\n")
            for v in r.poincare_v_r:
                self._pc.write(f"{r.sweep},{r.amplitude:.9g},{r.frequency:.9g},{v:.9g}\n")
        self._pts.flush()
        self._pc.flush()
        if time.monotonic() - self._last_npz > self.npz_every:
            self.write_npz(complete=False)

    def sorted_results(self) -> list[PointResult]:
        order = {"rest": 0, "forward": 1, "backward": 2}
        return sorted(self.results, key=lambda r: (order.get(r.sweep, 3), r.frequency, r.amplitude))

    def write_npz(self, complete: bool, attractor: dict | None = None) -> None:
        rs = self.sorted_results()
        att = attractor or {}
        counts = np.array([len(r.poincare_v_r) for r in rs], dtype=np.int64)
        arrays = dict(
            sweep=np.array([r.sweep for r in rs]), amplitude=np.array([r.amplitude for r in rs]),
            frequency=np.array([r.frequency for r in rs]), label=np.array([r.label for r in rs]),
            period=np.array([r.period or 0 for r in rs]), v_avg=np.array([r.v_avg for r in rs]),
            direction=np.array([r.direction for r in rs]), motion=np.array([r.motion for r in rs]),
            crossed=np.array([-1 if r.crossed is None else int(r.crossed) for r in rs]),
            crossing_time=np.array([np.nan if r.crossing_time is None else r.crossing_time for r in rs]),
            x_c_final=np.array([r.x_c_final for r in rs]), model_time=np.array([r.model_time for r in rs]),
            attractor=np.array([att.get(id(r), -1) for r in rs]),
            poincare_count=counts,
            poincare_offset=np.concatenate([[0], np.cumsum(counts)[:-1]]) if len(rs) else np.zeros(0, int),
            poincare_v_r=np.concatenate([r.poincare_v_r for r in rs]) if rs else np.zeros(0),
            meta=np.array(self._json.dumps({**self.meta, "complete": complete, "points": len(rs)})))
        tmp = self.dir / f".{self.stem}.tmp.npz"
        np.savez_compressed(tmp, **arrays)
        tmp.replace(self.npz_path)
        self._last_npz = time.monotonic()

    def close(self, complete: bool, attractor: dict | None = None) -> None:
        self._pts.close()
        self._pc.close()
        rs = self.sorted_results()
        att = attractor or {}
        with open(self.dir / "points.csv", "w") as fh:
            fh.write(",".join(POINT_COLUMNS) + "\n")
            for r in rs:
                fh.write(_csv_row(r, att.get(id(r), -1)) + "\n")
        with open(self.dir / "poincare.csv", "w") as fh:
            fh.write("sweep,amplitude_N,frequency_Hz,v_r_m_s\n")
            for r in rs:
                for v in r.poincare_v_r:
                    fh.write(f"{r.sweep},{r.amplitude:.9g},{r.frequency:.9g},{v:.9g}\n")
        self.write_npz(complete, attractor)


def _csv_row(r: PointResult, attractor: int) -> str:
    def opt(v, fmt="{:.9g}"):
        return "" if v is None else fmt.format(v)
    return ",".join([r.sweep, f"{r.amplitude:.9g}", f"{r.frequency:.9g}", r.label, opt(r.period, "{}"),
                     f"{r.v_avg:.9g}", r.direction, r.motion, opt(r.crossed, "{}"), opt(r.crossing_time),
                     f"{r.x_c_final:.9g}", f"{r.model_time:.6g}", str(attractor), str(len(r.poincare_v_r)),
                     r.error.replace(",", ";")])


def load_results(path) -> dict:
    """A sweep's .npz back as a dict of arrays (+ 'meta' decoded, 'poincare' as a list of arrays)."""
    import json

    with np.load(path, allow_pickle=False) as d:
        out = {k: d[k] for k in d.files}
    out["meta"] = json.loads(str(out["meta"]))
    off, cnt = out["poincare_offset"], out["poincare_count"]
    out["poincare"] = [out["poincare_v_r"][o:o + c] for o, c in zip(off, cnt)]
    return out
