"""The conformance suite's checks: each runs one scenario on fresh drivers through the harness
and judges what they applied (measures.py) against the limits they were given; `run_with` runs
every check and turns a driver that raises into a failed row. (The list of checks and what
each proves: the package's docstring.)
"""
from __future__ import annotations

import math
from typing import Any, Callable

from ..contract import TWO_PI, CoilDriverBase, CoilLimits, DriverState, Piece, Transition
from .harness import FAULTS_SEEN, Harness, Row, harness
from .measures import amplitude_range, budget_low, continuity, fwhm, max_slope, max_window_above, phase_at, \
    rises, settled_at, tracking_error, wrap_phase

SETTLE = 0.02    # "settled": within 2 % of the step (what a declared response_time means here)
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
    lo, hi = amplitude_range(after)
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
    gap, jump_a, jump_f, jump_ph = continuity(ps, end_phase)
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
    starts = rises(ps, tol)
    if not starts:
        return [Row("burst_phase", "no burst", f"{psi} rad", False), Row("burst_length", "no burst", f"{burst} s", False)]
    t_r = starts[0]
    err_ph = wrap_phase(phase_at(ps, t_r) - psi)
    one_tick = TWO_PI * f * lim.tick
    width, peak = fwhm(ps, t_r, lim.tick / 4)
    return [Row("burst_phase", f"started at {psi + err_ph:.4f} rad ({err_ph:+.4f}), {len(starts)} burst(s) for "
                f"{25} repeats", f"{psi} rad within one tick ({one_tick:.3f} rad), 1 burst",
                -one_tick - 1e-9 <= err_ph <= one_tick + 1e-9 and len(starts) == 1),
            Row("burst_length", f"FWHM {width:.4f} s, peak {peak:.4g} N", f"{burst} s (+-{lim.tick + response:g})",
                abs(width - burst) <= 2 * lim.tick + response)]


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
    t_set, final = settled_at(ps, t_c, band)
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
        e_a, e_f, mean_a = tracking_error(ps, a_c, f_c)
        ok = ok and e_a <= cal * a_c + tol and e_f <= cal * f_c + 1e-9
        worst_a, worst_f = max(worst_a, max(0.0, e_a - tol) / a_c), max(worst_f, e_f / f_c)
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
