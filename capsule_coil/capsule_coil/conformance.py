"""The coil driver conformance suite: proves a driver against the contract (contract.py) by
driving it and reading only what it applied (its `Piece`s) and what it reports (`status()`).

    ./capsule coil-check --driver NAME [--set KEY=VALUE ...] [--json]
    ./capsule coil-check --driver my_pkg.module:MyCoil        # a class not (yet) registered
    ./capsule coil-check --node [NAMESPACE]                    # a running driver node (conformance_node.py)

Each check runs a scenario on a fresh driver instance on a synthetic clock (update() every
`STEP` = 10 ms, as a driver node at 100 Hz; commands re-sent every 0.1 s, well inside the
watchdog), then judges the applied pieces with the driver's own limits. One row per check:
the measured figure, the limit, pass/fail. Exit 0 if every check passes, 1 if any fails, 2 on
bad usage (unknown driver, bad setting).

A driver whose output is measured (serial_coil) declares `amplitude_tolerance` [N] (its
measurement tolerance); amplitude checks allow it, slopes are measured over 10 ms windows
allowing twice it. `response_time` [s] is the lag the driver declares: the response-lag check
holds it to that, and the burst length allows it. A driver with a `port` text setting and no
port given is checked against a simulated amplifier (amplifier_sim.py) started for the run.

The checks (names as printed):
- lifecycle: transitions allowed only from their states; commands refused while not active,
  and nothing applied;
- activation_from_zero: after activate the amplitude starts at 0 and an earlier command is
  forgotten;
- continuous_limit: asked for the peak for 12 s, once the boost budget is spent the amplitude
  stays at the continuous limit (not above, not zero);
- peak_budget: from a full budget the first boost lasts at most `boost_time` (2 s) above the
  continuous limit, and it is delivered (> half of it); the budget
  replayed from the applied pieces (a leaky bucket: spent above, refilled below at
  boost_time / (boost_window - boost_time), capped: a thermal rating, as the contract counts
  it) never below zero; never above the peak. (The most time above in any 10 s window is
  printed too: a bucket that is not drained refills sooner, so it can exceed 2 s slightly);
- band: out-of-band frequencies refused; every applied frequency inside the band;
- slew: max dA/dt and df/dt of the applied excitation within the slew limits;
- refusal: NaN, inf, negative, over-peak, out-of-band values refused, counted, never applied
  (the applied output does not move from where it stood before them: an output that sits off
  the command is an offset, the tracking check's, not a movement);
- watchdog: after the last command, fault at `watchdog_timeout` (to a tick) and A = 0 within
  `fault_ramp_time`, then refusals until reset;
- phase_continuity: pieces tile time, A continuous, f jumps only at A = 0, and each piece's
  phase0 is the phase integrated over the pieces before it (across frequency changes);
- burst_phase / burst_length: a synchronised burst starts within a tick of the asked phase,
  once despite repeats, and lasts as asked (full width at half maximum = burst_time);
- status: status() reports the applied A and f of the last piece at every update;
- response_lag: after a step, the applied amplitude settles (2 % of the step, around the
  value it settles to) within the declared response_time of the rate-limited setpoint;
- tracking: in steady state (held past the slews and 3 response_times) the applied amplitude and
  frequency follow the command, at four points across the envelope, within the driver's
  declared calibration tolerance `coil.calibration_tolerance` (relative; default 1 %, plus the
  measurement tolerance `amplitude_tolerance` on the amplitude). A gain error fails this check
  alone: continuous_limit compares with the driver's own steady output for a command at the
  continuous limit, refusal with where the output stood, response_lag with where it settles.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import math
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

import capsule_params

from .contract import LIMIT_PARAMETERS, TWO_PI, CoilDriverBase, CoilLimits, DriverState, ParameterError, Piece, \
    Transition, advance_phase

STEP = 0.01      # [s] driver clock per update(), as a driver node at 100 Hz
RESEND = 0.1     # [s] commands re-sent this often (watchdog feed)
SETTLE = 0.02    # "settled": within 2 % of the step (what a declared response_time means here)


@dataclass
class Row:
    check: str
    measured: str
    limit: str
    passed: bool
    detail: str = ""


FAULTS_SEEN: list[str] = []   # fault reasons met by the running check (named on its failed rows)


class Harness:
    """One driver on a synthetic clock; records every piece it applies and its status."""

    def __init__(self, driver: CoilDriverBase, limits: CoilLimits) -> None:
        self.d = driver
        self.lim = limits   # the limits the driver was given (not what it says it has)
        self.pieces: list[Piece] = []
        self.status_error = 0.0   # max |status applied - last piece end| seen
        self.cmd: tuple | None = None
        self._last_send = -math.inf
        self.recording = True

    @property
    def t(self) -> float:
        return self.d.t

    def tr(self, transition: Transition) -> bool:
        return self.d.transition(transition).success

    def start(self) -> str:
        for tr in (Transition.CONFIGURE, Transition.ACTIVATE):
            r = self.d.transition(tr)
            if not r.success:
                return r.message
        return ""

    def send(self, *cmd: float, hold: bool = True):
        """Command now; with hold, keep re-sending it every RESEND while advancing."""
        self.cmd = cmd if hold else None
        self._last_send = self.t
        return self.d.command(*cmd)

    def advance(self, duration: float) -> None:
        end = self.t + duration
        while self.t < end - 1e-12:
            if self.cmd is not None and self.t - self._last_send >= RESEND - 1e-12:
                self.d.command(*self.cmd)
                self._last_send = self.t
            new = self.d.update(min(end, round((self.t + STEP) / STEP) * STEP))
            if self.recording:
                self.pieces.extend(new)
            if self.d.state == DriverState.FAULT and self.d.fault_reason not in FAULTS_SEEN:
                FAULTS_SEEN.append(self.d.fault_reason)
            if new and self.recording:
                s = self.d.status()
                self.status_error = max(self.status_error, abs(s.applied_amplitude - new[-1].amplitude1),
                                        abs(s.applied_frequency - new[-1].frequency1))

    def t_command(self) -> float:
        """When the driver last accepted a command, on its clock."""
        t = getattr(self.d, "t_command", None)
        return self._last_send if t is None else float(t)

    def status_row(self) -> Row:
        return Row("status", f"max |status - applied| {self.status_error:.3g}", "0 (reports the last piece)",
                   self.status_error <= 1e-12)

    def wait_zero(self, limit: float = 5.0) -> bool:
        end = self.t + limit
        while self.t < end:
            self.advance(STEP)
            if self.d.status().applied_amplitude == 0.0:
                return True
        return False

    def finish(self) -> None:
        """Leave the driver unconfigured (releases a port); what it applies meanwhile is not recorded."""
        self.cmd = None
        self.recording = False
        if self.d.state == DriverState.ACTIVE:
            self.d.transition(Transition.DEACTIVATE)
        self.wait_zero()
        if self.d.state == DriverState.FAULT:
            self.d.transition(Transition.RESET_FAULT)
        if self.d.state == DriverState.INACTIVE:
            self.d.transition(Transition.CLEANUP)


def harness(driver: Any, limits: CoilLimits) -> Harness:
    """The harness for a driver object, or for a proxy of a driver node (conformance_node)."""
    make = getattr(driver, "harness", None)
    return make(limits) if make is not None else Harness(driver, limits)


# --- reading pieces ----------------------------------------------------------------------

def value_at(pieces: list[Piece], t: float, which: str = "amplitude") -> float:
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
    for p in pieces:
        if p.t0 <= t <= p.t1:
            T = p.t1 - p.t0
            f = p.frequency0 + ((t - p.t0) / T if T > 0 else 0.0) * (p.frequency1 - p.frequency0)
            return advance_phase(p.phase0, p.frequency0, f, t - p.t0)
    raise ValueError(f"no piece at t = {t}")


def grid(pieces: list[Piece], t0: float, t1: float, dt: float, which: str = "amplitude") -> list[tuple[float, float]]:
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


# --- the checks --------------------------------------------------------------------------

Factory = Callable[[], CoilDriverBase]


def _tol(d: CoilDriverBase) -> float:
    return max(1e-9, float(getattr(d, "amplitude_tolerance", 0.0)))


def check_lifecycle(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    d, steps, bad = h.d, [], []

    def expect(what: str, ok: bool) -> None:
        steps.append(what)
        if not ok:
            bad.append(what)

    S, T = DriverState, Transition
    expect("command refused while unconfigured", not d.command(0.1, 30.0, 0.0).accepted)
    expect("activate refused while unconfigured", not h.tr(T.ACTIVATE) and d.state == S.UNCONFIGURED)
    expect("configure", h.tr(T.CONFIGURE) and d.state == S.INACTIVE)
    expect("configure refused while inactive", not h.tr(T.CONFIGURE))
    expect("command refused while inactive", not d.command(0.1, 30.0, 0.0).accepted)
    h.advance(0.1)
    expect("nothing applied while inactive", all(p.amplitude0 == p.amplitude1 == 0.0 for p in h.pieces))
    expect("activate", h.tr(T.ACTIVATE) and d.state == S.ACTIVE)
    expect("command accepted while active", h.send(0.1, 30.0, 0.0).accepted)
    h.advance(0.2)
    expect("deactivate", h.tr(T.DEACTIVATE) and d.state == S.INACTIVE)
    h.cmd = None
    expect("command refused after deactivate", not d.command(0.1, 30.0, 0.0).accepted)
    expect("amplitude to zero after deactivate", h.wait_zero(2.0))
    expect("reset_fault refused while not in fault", not h.tr(T.RESET_FAULT))
    expect("cleanup", h.tr(T.CLEANUP) and d.state == S.UNCONFIGURED)
    out.extend(h.pieces)
    h.finish()
    return [Row("lifecycle", f"{len(steps) - len(bad)}/{len(steps)} steps as the contract says", "all",
                not bad, "; ".join(f"failed: {b}" for b in bad))]


def check_activation(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    err = h.start()
    if err:
        return [Row("activation_from_zero", "-", "A = 0", False, err)]
    first = 0.0
    h.advance(0.05)
    first = h.pieces[0].amplitude0 if h.pieces else math.nan
    h.send(0.2, 30.0, 0.0)
    h.advance(0.3)
    h.tr(Transition.DEACTIVATE)
    h.cmd = None
    h.wait_zero()
    n = len(h.pieces)
    ok = h.tr(Transition.ACTIVATE)
    h.advance(0.3)
    after = h.pieces[n:]
    a_start = after[0].amplitude0 if after else math.nan
    a_max = max((max(p.amplitude0, p.amplitude1) for p in after), default=math.nan)
    out.extend(h.pieces)
    h.finish()
    passed = ok and first == 0.0 and a_start == 0.0 and a_max == 0.0
    return [Row("activation_from_zero", f"A at activation {a_start:.4g} N, max A without a new command "
                f"{a_max:.4g} N", "0 N", passed, "" if ok else "re-activate failed")]


def check_peak(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim, tol = h.lim, _tol(h.d)
    err = h.start()
    if err:
        return [Row(n, "-", "-", False, err) for n in ("continuous_limit", "peak_budget")]
    h.send(lim.peak_amplitude, 30.0, 0.0)
    dur = lim.boost_window + lim.boost_time
    h.advance(dur)
    out.extend(h.pieces)
    ps = h.pieces
    h.finish()
    # "above" by more than the settle band of response_time (2 % of the boost margin, as the
    # response_lag check), or the driver's measurement tolerance: a lagging output that is
    # within it after response_time has come down in time
    level = lim.continuous_amplitude + max(tol, SETTLE * (lim.peak_amplitude - lim.continuous_amplitude))
    # the first boost ends where the amplitude first falls back to the continuous limit
    t_end = next((p.t1 for p in ps if p.t0 > ps[0].t0 and p.amplitude1 <= level and p.amplitude0 > level), None)
    most = max_window_above(ps, level, lim.boost_window, lim.tick)
    first = max_window_above([p for p in ps if p.t1 <= t_end], level, lim.boost_window, lim.tick) \
        if t_end is not None else 0.0   # the first boost, from a full budget
    low = budget_low(ps, level, lim.boost_time, lim.boost_window)
    peak = max(max(p.amplitude0, p.amplitude1) for p in ps)
    rows = [Row("peak_budget", f"first boost {first:.3f} s above {level:.4g} N, budget low {low:.3f} s "
                f"(replayed), max {peak:.4g} N (most in any {lim.boost_window:g} s: {most:.3f} s)",
                f"{lim.boost_time / 2:g}-{lim.boost_time:g} s, budget >= 0, <= {lim.peak_amplitude:g} N",
                lim.boost_time / 2 < first <= lim.boost_time + lim.tick and low >= -lim.tick
                and peak <= lim.peak_amplitude + tol)]
    if t_end is None:
        rows.append(Row("continuous_limit", "never fell back to the continuous limit",
                        f"<= {lim.continuous_amplitude:g} N once the budget is spent", False))
        return rows
    # from the fall-back until the budget has refilled: at the continuous limit as this driver
    # delivers it (its steady output for a command at that limit: a gain error is tracking's),
    # never above the limit, not below that output
    ref = steady_output(make, limits, lim.continuous_amplitude, 30.0)
    t_refill = t_end + (lim.boost_window - lim.boost_time) * 0.95
    after = [p for p in ps if t_end + 0.1 <= p.t0 and p.t1 <= min(t_refill, ps[-1].t1)]
    hi = max((max(p.amplitude0, p.amplitude1) for p in after), default=math.nan)
    lo = min((min(p.amplitude0, p.amplitude1) for p in after), default=math.nan)
    band = max(tol, SETTLE * (lim.peak_amplitude - lim.continuous_amplitude))
    rows.append(Row("continuous_limit", f"{lo:.4g}-{hi:.4g} N for {t_refill - t_end - 0.1:.1f} s after the boost "
                    f"(steady output for a {lim.continuous_amplitude:g} N command: {ref:.4g} N)",
                    f"<= {level:.4g} N, >= {ref - band:.4g} N",
                    bool(after) and hi <= level and lo >= ref - band))
    return rows


def steady_output(make: Factory, limits: CoilLimits, amplitude: float, frequency: float) -> float:
    """The amplitude a fresh driver applies once settled on a command (nan if it would not
    start): the reference of 'at the limit as this driver delivers it'."""
    h = harness(make(), limits)
    if h.start():
        return math.nan
    h.send(amplitude, frequency, 0.0)
    h.advance(_settle_time(h, amplitude, frequency))
    a = h.pieces[-1].amplitude1 if h.pieces else math.nan
    h.finish()
    return a


def _settle_time(h: Harness, amplitude: float, frequency: float, a0: float = 0.0, f0: float | None = None) -> float:
    """Long enough for the rate-limited setpoint to arrive and the output to settle."""
    lim = h.lim
    f0 = lim.frequency_min if f0 is None else f0
    response = float(getattr(h.d, "response_time", 0.0))
    return (abs(amplitude - a0) / lim.amplitude_slew + abs(frequency - f0) / lim.frequency_slew
            + 3 * response + 0.2)


def check_band(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim = h.lim
    err = h.start()
    if err:
        return [Row("band", "-", "-", False, err)]
    refused = [not h.d.command(0.1, f, 0.0).accepted for f in (lim.frequency_min * 0.99, lim.frequency_max * 1.01)]
    reached = []
    for f in (lim.frequency_min, lim.frequency_max):
        h.send(0.1, f, 0.0)
        h.advance(1.5 * (lim.frequency_max - lim.frequency_min) / lim.frequency_slew + 0.1)
        reached.append(abs(h.pieces[-1].frequency1 - f) < 1e-9)
    out.extend(h.pieces)
    h.finish()
    fs = [x for p in out for x in (p.frequency0, p.frequency1)]
    fmin, fmax = min(fs), max(fs)
    inside = lim.frequency_min - 1e-9 <= fmin and fmax <= lim.frequency_max + 1e-9
    return [Row("band", f"applied {fmin:g}-{fmax:g} Hz (all checks so far), {sum(refused)}/2 outside refused, "
                f"{sum(reached)}/2 edges reached", f"[{lim.frequency_min:g}, {lim.frequency_max:g}] Hz",
                inside and all(refused) and all(reached))]


def check_slew(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim, tol = h.lim, _tol(h.d)
    err = h.start()
    if err:
        return [Row("slew", "-", "-", False, err), Row("status", "-", "-", False, err)]
    h.send(0.0, 20.0, 0.0)
    h.advance(0.05)
    h.send(lim.continuous_amplitude, 20.0, 0.0)
    h.advance(0.3)
    h.send(lim.continuous_amplitude, 70.0, 0.0)
    h.advance(0.5)
    h.send(0.05, 30.0, 0.0)
    h.advance(0.5)
    out.extend(h.pieces)
    h.finish()
    w = 0.01
    sa, sf = max_slope(h.pieces, "amplitude", w), max_slope(h.pieces, "frequency", w)
    ok = bool(h.pieces) and sa <= lim.amplitude_slew * (1 + 1e-6) + 2 * tol / w and sf <= lim.frequency_slew * (1 + 1e-6)
    return [Row("slew", f"max dA/dt {sa:.4g} N/s, df/dt {sf:.4g} Hz/s (10 ms windows)",
                f"{lim.amplitude_slew:g} N/s, {lim.frequency_slew:g} Hz/s", ok),
            h.status_row()]


def check_refusal(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim = h.lim
    err = h.start()
    if err:
        return [Row("refusal", "-", "-", False, err)]
    good = (0.1, 30.0, 0.0)
    h.send(*good)
    h.advance(0.5)
    bad = [(math.nan, 30.0, 0.0), (math.inf, 30.0, 0.0), (-0.1, 30.0, 0.0), (lim.peak_amplitude * 1.2, 30.0, 0.0),
           (0.1, math.nan, 0.0), (0.1, lim.frequency_max * 2, 0.0), (0.1, -30.0, 0.0), (0.1, 30.0, -1.0),
           (0.1, 30.0, math.inf), (0.1, 30.0, 0.0, 7.0, 0.0), (0.1, 30.0, 0.0, -1.0, -0.5)]
    before = h.d.status().commands_refused
    n0 = len(h.pieces)
    # where the output stood: a movement is measured from it, so an output that sits off the
    # command (a gain error: the tracking check's) is an offset, not a movement
    held_a, held_f = (h.pieces[-1].amplitude1, h.pieces[-1].frequency1) if h.pieces else (good[0], good[1])
    refused = sum(not h.d.command(*c).accepted for c in bad)
    counted = h.d.status().commands_refused - before
    h.advance(0.3)
    after = h.pieces[n0:]
    dev = max(max(abs(p.amplitude0 - held_a), abs(p.amplitude1 - held_a), abs(p.frequency1 - held_f)) for p in after)
    out.extend(h.pieces)
    reason = h.d.status().last_refusal
    h.finish()
    n = len(bad)
    return [Row("refusal", f"{refused}/{n} refused, {counted} counted, applied moved {dev:.2g} from where it "
                f"stood ({held_a:.4g} N, {held_f:.4g} Hz for a {good[0]:g} N, {good[1]:g} Hz command)",
                f"{n}/{n}, {n}, 0 (+-{_tol(h.d):.2g})", refused == n and counted == n and dev <= _tol(h.d)
                and bool(reason), f"last reason: {reason}")]


def check_watchdog(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim, tol = h.lim, _tol(h.d)
    err = h.start()
    if err:
        return [Row("watchdog", "-", "-", False, err)]
    a = lim.continuous_amplitude
    h.send(a, 30.0, 0.0)
    h.advance(0.5)
    h.cmd = None
    t_c = h.t_command()
    n0 = len(h.pieces)
    h.advance(lim.watchdog_timeout + lim.fault_ramp_time + 1.0)
    ps = h.pieces[n0:]
    st = h.d.status()
    refused = not h.d.command(a, 30.0, 0.0).accepted
    out.extend(h.pieces)
    h.finish()
    t_fall = next((p.t0 for p in ps if p.amplitude1 < p.amplitude0 - tol), None)
    t_zero = next((p.t1 for p in ps if p.amplitude1 == 0.0), None)
    stays = t_zero is not None and all(p.amplitude0 == p.amplitude1 == 0.0 for p in ps if p.t0 >= t_zero)
    if t_fall is None or t_zero is None:
        return [Row("watchdog", f"no fall to zero within {lim.watchdog_timeout + lim.fault_ramp_time + 1.0:g} s of "
                    f"silence (state {st.state.label})", f"fault at {lim.watchdog_timeout:g} s, A = 0 "
                    f"{lim.fault_ramp_time:g} s later", False)]
    late, ramp = t_fall - t_c, t_zero - t_fall
    ok = abs(late - lim.watchdog_timeout) <= lim.tick + 1e-9 and ramp <= lim.fault_ramp_time + lim.tick + 1e-9 \
        and st.state == DriverState.FAULT and bool(st.fault_reason) and stays and refused
    return [Row("watchdog", f"fault {late:.4f} s after the last command, A = 0 {ramp:.4f} s later "
                f"(state {st.state.label})", f"{lim.watchdog_timeout:g} s (+-tick), <= {lim.fault_ramp_time:g} s",
                ok, st.fault_reason)]


def check_phase(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim = h.lim
    err = h.start()
    if err:
        return [Row("phase_continuity", "-", "-", False, err)]
    h.send(0.15, 20.0, 0.0)
    h.advance(0.3)
    for f, ramp in ((60.0, 0.2), (25.0, 0.0), (47.5, 0.05), (lim.frequency_max, 0.0), (33.3, 0.3)):
        h.send(0.15, f, ramp)
        h.advance(0.4)
    out.extend(h.pieces)
    ps = h.pieces
    end_phase = getattr(h.d, "phase", None)
    h.finish()
    gap = jump_a = jump_f = jump_ph = 0.0
    for p, q in zip(ps, ps[1:]):
        gap = max(gap, abs(q.t0 - p.t1))
        jump_a = max(jump_a, abs(q.amplitude0 - p.amplitude1))
        if p.amplitude1 != 0.0:
            jump_f = max(jump_f, abs(q.frequency0 - p.frequency1))
        want = advance_phase(p.phase0, p.frequency0, p.frequency1, p.t1 - p.t0)
        jump_ph = max(jump_ph, abs((q.phase0 - want + math.pi) % TWO_PI - math.pi))
    if end_phase is not None and ps:
        want = advance_phase(ps[-1].phase0, ps[-1].frequency0, ps[-1].frequency1, ps[-1].t1 - ps[-1].t0)
        jump_ph = max(jump_ph, abs((end_phase - want + math.pi) % TWO_PI - math.pi))
    ok = gap <= 1e-9 and jump_a <= 1e-9 and jump_f <= 1e-9 and jump_ph <= 1e-9
    return [Row("phase_continuity", f"max phase jump {jump_ph:.2g} rad, A jump {jump_a:.2g} N, f jump at A > 0 "
                f"{jump_f:.2g} Hz, gap {gap:.2g} s over {len(ps)} pieces", "1e-9", ok)]


def check_burst(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim, tol = h.lim, _tol(h.d)
    err = h.start()
    if err:
        return [Row(n, "-", "-", False, err) for n in ("burst_phase", "burst_length")]
    f, psi, burst, a = 12.0, 4.9, 0.08, lim.continuous_amplitude
    h.send(0.0, f, 0.0)
    h.advance(0.2)
    n0 = len(h.pieces)
    h.send(a, f, 0.0, psi, burst)
    # re-sent every 20 ms (as a controller does): must not re-arm
    for _ in range(25):
        h.d.command(a, f, 0.0, psi, burst)
        h.advance(0.02)
    h.send(0.0, f, 0.0)
    h.advance(0.2)
    out.extend(h.pieces)
    ps = h.pieces[n0:]
    response = float(getattr(h.d, "response_time", 0.0))
    h.finish()
    rises = [p.t0 for i, p in enumerate(ps) if p.amplitude1 > p.amplitude0 + tol and
             (i == 0 or ps[i - 1].amplitude1 <= ps[i - 1].amplitude0 + tol) and p.amplitude0 <= tol]
    if not rises:
        return [Row("burst_phase", "no burst", f"{psi} rad", False), Row("burst_length", "no burst", f"{burst} s", False)]
    t_r = rises[0]
    err_ph = (phase_at(ps, t_r) - psi + math.pi) % TWO_PI - math.pi
    one_tick = TWO_PI * f * lim.tick
    peak = max(p.amplitude1 for p in ps)
    g = grid(ps, t_r, ps[-1].t1, lim.tick / 4)
    above = [t for t, v in g if v >= peak / 2]
    fwhm = above[-1] - above[0] if above else 0.0
    return [Row("burst_phase", f"started at {psi + err_ph:.4f} rad ({err_ph:+.4f}), {len(rises)} burst(s) for "
                f"{25} repeats", f"{psi} rad within one tick ({one_tick:.3f} rad), 1 burst",
                -one_tick - 1e-9 <= err_ph <= one_tick + 1e-9 and len(rises) == 1),
            Row("burst_length", f"FWHM {fwhm:.4f} s, peak {peak:.4g} N", f"{burst} s (+-{lim.tick + response:g})",
                abs(fwhm - burst) <= 2 * lim.tick + response)]


def check_lag(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim, tol = h.lim, _tol(h.d)
    err = h.start()
    if err:
        return [Row("response_lag", "-", "-", False, err)]
    response = float(getattr(h.d, "response_time", 0.0))
    a = 0.5 * lim.continuous_amplitude
    h.send(0.0, 30.0, 0.0)
    h.advance(0.1)
    h.send(a, 30.0, 0.0)
    t_c = h.t_command()
    h.advance(max(1.0, 3 * response + a / lim.amplitude_slew))
    out.extend(h.pieces)
    ps = [p for p in h.pieces if p.t0 >= t_c - 1e-12]
    h.finish()
    t_ideal = t_c + a / lim.amplitude_slew
    band = max(SETTLE * a, tol)
    # settled = within the band around where it ends (how far that is off the command is the
    # tracking check's)
    final = ps[-1].amplitude1 if ps else math.nan
    t_set = t_c
    for p in ps:
        if abs(p.amplitude0 - final) > band or abs(p.amplitude1 - final) > band:
            t_set = p.t1
    lag = t_set - t_ideal
    return [Row("response_lag", f"settled (2 %) {lag:.4f} s after the rate-limited setpoint, at {final:.4g} N",
                f"<= response_time {response:g} s (+tick)", bool(ps) and lag <= response + lim.tick + 1e-9)]


def check_tracking(make: Factory, limits: CoilLimits, out: list[Piece]) -> list[Row]:
    h = harness(make(), limits)
    lim, tol = h.lim, _tol(h.d)
    cal = float(lim.calibration_tolerance)
    err = h.start()
    if err:
        return [Row("tracking", "-", "-", False, err)]
    c, f_lo, f_hi = lim.continuous_amplitude, lim.frequency_min, lim.frequency_max
    # four steady points across the envelope (amplitudes up to the continuous limit: no boost)
    points = [(0.25 * c, f_lo + 0.1 * (f_hi - f_lo)), (0.5 * c, f_lo + 0.3 * (f_hi - f_lo)),
              (1.0 * c, f_lo + 0.6 * (f_hi - f_lo)), (0.75 * c, f_lo + 0.9 * (f_hi - f_lo))]
    worst_a = worst_f = 0.0           # relative errors beyond the measurement tolerance
    ratios: list[str] = []
    ok = True
    a_prev, f_prev = 0.0, f_lo
    for a_c, f_c in points:
        h.send(a_c, f_c, 0.0)
        h.advance(_settle_time(h, a_c, f_c, a_prev, f_prev))
        n0 = len(h.pieces)
        h.advance(0.2)
        ps = h.pieces[n0:]
        if not ps:
            return [Row("tracking", "nothing applied", f"+-{cal:.3g} relative", False)]
        amps = [x for p in ps for x in (p.amplitude0, p.amplitude1)]
        freqs = [x for p in ps for x in (p.frequency0, p.frequency1)]
        e_a = max(abs(x - a_c) for x in amps)
        e_f = max(abs(x - f_c) for x in freqs)
        ok = ok and e_a <= cal * a_c + tol and e_f <= cal * f_c + 1e-9
        worst_a, worst_f = max(worst_a, max(0.0, e_a - tol) / a_c), max(worst_f, e_f / f_c)
        mean_a = sum(amps) / len(amps)
        ratios.append(f"{mean_a / a_c:.4f}")
        a_prev, f_prev = a_c, f_c
    out.extend(h.pieces)
    h.finish()
    return [Row("tracking", f"applied/command amplitude {', '.join(ratios)} at {len(points)} steady points; "
                f"max error amplitude {worst_a * 100:.2f} %, frequency {worst_f * 100:.2g} %",
                f"+-{cal * 100:.3g} % (coil.calibration_tolerance)" + (f" + {tol:.2g} N" if tol > 1e-9 else ""), ok)]


CHECKS: list[Callable[[Factory, CoilLimits, list[Piece]], list[Row]]] = [
    check_lifecycle, check_activation, check_peak, check_slew, check_refusal, check_watchdog, check_phase,
    check_burst, check_lag, check_band, check_tracking]


def run_checks(cls: type, settings: dict[str, Any] | None = None, limits: CoilLimits | None = None) -> list[Row]:
    """Every check on fresh instances `cls(limits, **settings)`, judged against those limits
    (default: the contract's defaults); a check that raises is a failed row."""
    limits = limits or CoilLimits()
    settings = dict(settings or {})

    def make() -> CoilDriverBase:
        return cls(limits, **settings)

    return run_with(make, limits)


def run_with(make: Callable[[], Any], limits: CoilLimits) -> list[Row]:
    """Every check; `make()` gives a fresh driver (in process) or the proxy of a driver node."""
    rows: list[Row] = []
    seen: list[Piece] = []
    for check in CHECKS:
        name = check.__name__.removeprefix("check_")
        FAULTS_SEEN.clear()
        try:
            got = check(make, limits, seen)
            for r in got:
                if not r.passed and FAULTS_SEEN and name != "watchdog":
                    r.detail = "; ".join([r.detail] * bool(r.detail) + [f"driver fault: {f}" for f in FAULTS_SEEN])
            rows.extend(got)
        except Exception as exc:  # noqa: BLE001 - a driver that raises fails the check, the suite goes on
            rows.append(Row(name, "raised", "never raises", False, f"{type(exc).__name__}: {exc}"))
    return rows


# --- command line ------------------------------------------------------------------------

def resolve(spec: str) -> type[CoilDriverBase]:
    """A registry name, or module:Class."""
    if ":" in spec:
        mod, _, cls = spec.rpartition(":")
        try:
            if mod.endswith(".py"):   # a file: path/to/broken_coils.py:Class
                where = importlib.util.spec_from_file_location(Path(mod).stem, mod)
                if where is None or where.loader is None or not Path(mod).is_file():
                    raise ImportError(f"no file {mod}")
                module = importlib.util.module_from_spec(where)
                where.loader.exec_module(module)
                return getattr(module, cls)
            return getattr(importlib.import_module(mod), cls)
        except (ImportError, AttributeError, SyntaxError) as exc:
            raise ParameterError("--driver", spec, f"an importable module:Class ({exc})") from None
    from .registry import INSTALL_HINT, drivers
    found = drivers()
    if spec not in found:
        raise ParameterError("--driver", spec, f"an installed driver ({', '.join(found) or 'none'}), "
                             f"module:Class or path/to/file.py:Class; {INSTALL_HINT}")
    return found[spec]


def settings_for(cls: type, given: dict[str, str]) -> dict[str, Any]:
    """The driver's own settings from `--set` values (keys without `coil.<driver>.`), checked,
    defaults filled in."""
    from .registry import driver_specs, setting_name
    name = getattr(cls, "name", cls.__name__)
    num = getattr(cls, "PARAMETERS", {})
    text = getattr(cls, "STRING_PARAMETERS", {})
    out: dict[str, Any] = {}
    for k, v in given.items():
        if k in text:
            out[k] = v
        elif k in num:
            try:
                out[k] = float(v)
            except ValueError:
                raise ParameterError(setting_name(name, k), v, "a number") from None
        else:
            raise ParameterError(setting_name(name, k), v, f"a setting of {name}: "
                                 f"{', '.join([*num, *text]) or '(none)'}, or a limit: {', '.join(LIMIT_PARAMETERS)}")
    return {k: capsule_params.check(spec, setting_name(name, k), out.get(k, spec.default))
            for k, spec in driver_specs(cls).items()}


def split_set(cls: type, pairs: list[str]) -> tuple[CoilLimits, dict[str, Any]]:
    """`--set KEY=VALUE` items: a limit (`coil.<limit>` or `<limit>`, e.g. calibration_tolerance)
    or one of the driver's settings (`coil.<driver>.<setting>` or `<setting>`)."""
    name = getattr(cls, "name", cls.__name__)
    limits: dict[str, float] = {}
    given: dict[str, str] = {}
    for kv in pairs:
        k, eq, v = kv.partition("=")
        if not eq or not k:
            raise ParameterError("--set", kv, "KEY=VALUE")
        k = k.removeprefix("coil.").removeprefix(f"{name}.")
        if k in LIMIT_PARAMETERS and k not in getattr(cls, "PARAMETERS", {}):
            try:
                limits[k] = float(v)
            except ValueError:
                raise ParameterError(f"coil.{k}", v, "a number") from None
        else:
            given[k] = v
    return CoilLimits(**limits), settings_for(cls, given)


def start_amplifier(args: Iterable[str] = ()) -> tuple[subprocess.Popen, str]:
    p = subprocess.Popen([sys.executable, "-m", "capsule_coil.amplifier_sim", *args], stdout=subprocess.PIPE,
                         text=True)
    line = p.stdout.readline() if p.stdout else ""
    if not line.startswith("PORT "):
        p.kill()
        p.wait()
        raise RuntimeError(f"simulated amplifier did not start: {line!r}")
    return p, line.split()[1]


def table(rows: list[Row]) -> str:
    w = max(len(r.check) for r in rows)
    wm = max(len(r.measured) for r in rows)
    lines = [f"{'check'.ljust(w)}  {'measured'.ljust(wm)}  result  limit"]
    for r in rows:
        lines.append(f"{r.check.ljust(w)}  {r.measured.ljust(wm)}  {'pass' if r.passed else 'FAIL'}    {r.limit}"
                     + (f"  [{r.detail}]" if r.detail and not r.passed else ""))
    return "\n".join(lines)


class OneLineParser(argparse.ArgumentParser):
    """Bad usage is one line naming what was wrong, exit 2 (argparse would print its usage block)."""

    def error(self, message: str):  # type: ignore[override]
        print(f"{self.prog}: {message}", file=sys.stderr)
        raise SystemExit(2)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "coil-check":
        argv = argv[1:]
    p = OneLineParser(prog="capsule coil-check",
                                description="Run the coil driver contract's conformance checks; one row per check.")
    p.add_argument("--driver", help="registry name (./capsule coil-check --list), module:Class or "
                   "path/to/file.py:Class")
    p.add_argument("--node", nargs="?", const="/coil", default=None, metavar="NAMESPACE",
                   help="check a running driver node over ROS instead (./capsule coil --driver NAME); "
                        "default namespace /coil")
    p.add_argument("--timeout", type=float, default=10.0, help="--node: seconds to wait for the node and "
                   "for each answer")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a driver setting (coil.<driver>.<setting> or <setting>, e.g. port=/dev/ttyUSB0) "
                        "or a limit (coil.<limit> or <limit>, e.g. calibration_tolerance=0.02)")
    p.add_argument("--amplifier-args", default="", help="serial drivers without a port: options for the "
                   "simulated amplifier started for the run (e.g. '--seed 3 --drop 0.02')")
    p.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    p.add_argument("--list", action="store_true", help="list the registered drivers")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.list:
        from .registry import drivers
        print("\n".join(drivers()))
        return 0
    if args.node is not None:
        if args.driver or args.set:
            print("capsule coil-check: --node checks the node's own driver and settings: no --driver/--set",
                  file=sys.stderr)
            return 2
        return _main_node(args)
    if not args.driver:
        print("capsule coil-check: give --driver NAME (or module:Class), or --node [NAMESPACE]", file=sys.stderr)
        return 2
    try:
        cls = resolve(args.driver)
        limits, settings = split_set(cls, args.set)
    except ParameterError as exc:
        print(f"capsule coil-check: {exc}", file=sys.stderr)
        return 2
    amp = None
    note = ""
    try:
        if "port" in getattr(cls, "STRING_PARAMETERS", {}) and not settings.get("port"):
            amp, settings["port"] = start_amplifier(args.amplifier_args.split())
            note = f"against the simulated amplifier on {settings['port']} ({args.amplifier_args or 'defaults'})"
        try:
            cls(limits, **settings)
        except (TypeError, ValueError) as exc:
            print(f"capsule coil-check: cannot create {args.driver}: {exc}", file=sys.stderr)
            return 2
        rows = run_checks(cls, settings, limits)
    except KeyboardInterrupt:
        return 130
    finally:
        if amp is not None:
            amp.terminate()
            try:
                amp.wait(5)
            except subprocess.TimeoutExpired:
                amp.kill()
                amp.wait()
    return report(rows, getattr(cls, "name", args.driver), "in process", note, args.json)


def report(rows: list[Row], name: str, mode: str, note: str, as_json: bool) -> int:
    ok = all(r.passed for r in rows)
    if as_json:
        print(json.dumps({"driver": name, "mode": mode, "note": note, "passed": ok,
                          "checks": [asdict(r) for r in rows]}, indent=1))
    else:
        print(f"coil-check: driver {name} {mode}{' ' + note if note else ''}")
        print(table(rows))
        failed = [r.check for r in rows if not r.passed]
        print(f"coil-check: {len(rows) - len(failed)}/{len(rows)} passed" +
              (f"; FAILED: {', '.join(failed)}" if failed else ""))
    return 0 if ok else 1


def _main_node(args: argparse.Namespace) -> int:
    from .conformance_node import NodeError, run_node_checks   # ROS only here
    try:
        rows, name, settings = run_node_checks(args.node, args.timeout)
    except NodeError as exc:
        print(f"capsule coil-check: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    shown = ", ".join(f"{k}={v}" for k, v in settings.items())
    return report(rows, name, f"node {'/' + args.node.strip('/')}", f"({shown})" if shown else "", args.json)


if __name__ == "__main__":
    sys.exit(main())
