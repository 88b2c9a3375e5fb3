"""The measures of the conformance suite: plain functions of the applied pieces (`Piece`: A and
f linear over [t0, t1], the drive phase at t0), no driver, no clock, no ROS. The checks
(checks.py) drive a driver and judge these figures against its limits; the unit tests
(tests/test_coil_measures.py) hold each to a hand calculation on hand-built pieces.
"""
from __future__ import annotations

import math

from ..contract import TWO_PI, Piece, advance_phase


def value_at(pieces: list[Piece], t: float, which: str = "amplitude") -> float:
    """The amplitude (or `which` = "frequency") at t, on the line of the piece that holds t
    (the first whose end is not before t; clamped to it)."""
    lo, hi = 0, len(pieces) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if pieces[mid].t1 < t:
            lo = mid + 1
        else:
            hi = mid
    p = pieces[lo]
    a0, a1 = getattr(p, which + "0"), getattr(p, which + "1")
    T = p.t1 - p.t0
    x = min(1.0, max(0.0, (t - p.t0) / T)) if T > 0 else 1.0
    return a0 + x * (a1 - a0)


def phase_at(pieces: list[Piece], t: float) -> float:
    """The drive phase at t, integrated from the phase0 of the piece holding t."""
    for p in pieces:
        if p.t0 <= t <= p.t1:
            T = p.t1 - p.t0
            f = p.frequency0 + ((t - p.t0) / T if T > 0 else 0.0) * (p.frequency1 - p.frequency0)
            return advance_phase(p.phase0, p.frequency0, f, t - p.t0)
    raise ValueError(f"no piece at t = {t}")


def grid(pieces: list[Piece], t0: float, t1: float, dt: float, which: str = "amplitude") -> list[tuple[float, float]]:
    """(t, value) every dt from t0 to t1 (both included)."""
    n = int(round((t1 - t0) / dt))
    out, k = [], 0
    for i in range(n + 1):
        t = t0 + i * dt
        while k < len(pieces) - 1 and pieces[k].t1 < t:
            k += 1
        out.append((t, value_at(pieces[k:k + 1], t, which)))
    return out


def max_slope(pieces: list[Piece], which: str, window: float) -> float:
    """Steepest change of amplitude or frequency over any `window`; for the frequency only
    windows with force throughout (the contract lets f jump while A = 0)."""
    if not pieces:
        return 0.0
    g = grid(pieces, pieces[0].t0, pieces[-1].t1, window / 10, which)
    a = grid(pieces, pieces[0].t0, pieces[-1].t1, window / 10) if which == "frequency" else None
    return max((abs(g[i + 10][1] - g[i][1]) / window for i in range(len(g) - 10)
                if a is None or min(v for _, v in a[i:i + 11]) > 0.0), default=0.0)


def time_above(pieces: list[Piece], level: float) -> list[tuple[float, float, float]]:
    """(t0, t1, time above level) per piece."""
    out = []
    for p in pieces:
        dt = p.t1 - p.t0
        a0, a1 = p.amplitude0, p.amplitude1
        if a0 <= level and a1 <= level:
            x = 0.0
        elif a0 > level and a1 > level:
            x = dt
        else:
            x = dt * (max(a0, a1) - level) / abs(a1 - a0)
        out.append((p.t0, p.t1, x))
    return out


def max_window_above(pieces: list[Piece], level: float, window: float, dt: float) -> float:
    """Most time above level in any window of the given length (grid of dt)."""
    if not pieces:
        return 0.0
    t0, t1 = pieces[0].t0, pieces[-1].t1
    n = int(math.ceil((t1 - t0) / dt))
    bins = [0.0] * (n + 1)
    for a, b, x in time_above(pieces, level):
        if x <= 0:
            continue
        # spread the piece's time above over its bins (pieces are short or constant)
        i0, i1 = int((a - t0) / dt), max(int((a - t0) / dt), int(math.ceil((b - t0) / dt)) - 1)
        share = x / (i1 - i0 + 1)
        for i in range(i0, i1 + 1):
            bins[min(i, n)] += share
    w = int(round(window / dt))
    s = sum(bins[:w])
    best = s
    for i in range(w, len(bins)):
        s += bins[i] - bins[i - w]
        best = max(best, s)
    return best


def budget_low(pieces: list[Piece], level: float, boost_time: float, boost_window: float) -> float:
    """The contract's boost budget replayed from the applied pieces, unclamped: starts full,
    spends a second per second above level, refills at boost_time / (boost_window - boost_time)
    per second below, capped at full (a thermal rating). Its minimum; < 0 = overdrawn."""
    b = low = boost_time
    refill = boost_time / (boost_window - boost_time)
    for a, c, above in time_above(pieces, level):
        b = min(boost_time, b - above + refill * ((c - a) - above))
        low = min(low, b)
    return low


def wrap_phase(x: float) -> float:
    """An angle difference wrapped to [-pi, pi)."""
    return (x + math.pi) % TWO_PI - math.pi


def continuity(pieces: list[Piece], end_phase: float | None = None) -> tuple[float, float, float, float]:
    """(largest gap between pieces [s], A jump [N], f jump while A > 0 [Hz], phase jump [rad])
    over consecutive pieces: each piece's phase0 against the phase integrated over the one
    before it, and `end_phase` (the driver's phase now, if it tells) against the last."""
    gap = jump_a = jump_f = jump_ph = 0.0
    for p, q in zip(pieces, pieces[1:]):
        gap = max(gap, abs(q.t0 - p.t1))
        jump_a = max(jump_a, abs(q.amplitude0 - p.amplitude1))
        if p.amplitude1 != 0.0:
            jump_f = max(jump_f, abs(q.frequency0 - p.frequency1))
        want = advance_phase(p.phase0, p.frequency0, p.frequency1, p.t1 - p.t0)
        jump_ph = max(jump_ph, abs(wrap_phase(q.phase0 - want)))
    if end_phase is not None and pieces:
        last = pieces[-1]
        want = advance_phase(last.phase0, last.frequency0, last.frequency1, last.t1 - last.t0)
        jump_ph = max(jump_ph, abs(wrap_phase(end_phase - want)))
    return gap, jump_a, jump_f, jump_ph


def rises(pieces: list[Piece], tol: float) -> list[float]:
    """The starts [s] of the bursts: pieces whose amplitude rises by more than tol from (within
    tol of) zero, after one that did not rise."""
    return [p.t0 for i, p in enumerate(pieces) if p.amplitude1 > p.amplitude0 + tol and
            (i == 0 or pieces[i - 1].amplitude1 <= pieces[i - 1].amplitude0 + tol) and p.amplitude0 <= tol]


def fwhm(pieces: list[Piece], t0: float, dt: float) -> tuple[float, float]:
    """(full width at half maximum [s] of the amplitude from t0 to the end, sampled every dt;
    the maximum [N])."""
    peak = max(p.amplitude1 for p in pieces)
    above = [t for t, v in grid(pieces, t0, pieces[-1].t1, dt) if v >= peak / 2]
    return (above[-1] - above[0] if above else 0.0), peak


def settled_at(pieces: list[Piece], t_from: float, band: float) -> tuple[float, float]:
    """(when the amplitude last left the band of +-band around where it ends, the value it ends
    at): the end of the last piece that reaches outside the band, else t_from."""
    final = pieces[-1].amplitude1 if pieces else math.nan
    t_set = t_from
    for p in pieces:
        if abs(p.amplitude0 - final) > band or abs(p.amplitude1 - final) > band:
            t_set = p.t1
    return t_set, final


def tracking_error(pieces: list[Piece], amplitude: float, frequency: float) -> tuple[float, float, float]:
    """(largest |applied - commanded| amplitude [N], frequency [Hz], mean applied amplitude [N])
    over the pieces' ends (a steady stretch: A and f linear between them)."""
    amps = [x for p in pieces for x in (p.amplitude0, p.amplitude1)]
    freqs = [x for p in pieces for x in (p.frequency0, p.frequency1)]
    return (max(abs(x - amplitude) for x in amps), max(abs(x - frequency) for x in freqs),
            sum(amps) / len(amps))


def amplitude_range(pieces: list[Piece]) -> tuple[float, float]:
    """(lowest, highest) amplitude over the pieces (nan, nan for none)."""
    lo = min((min(p.amplitude0, p.amplitude1) for p in pieces), default=math.nan)
    hi = max((max(p.amplitude0, p.amplitude1) for p in pieces), default=math.nan)
    return lo, hi
