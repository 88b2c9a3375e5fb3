"""The fold-crossing controller as a pure state machine: measured capsule position and
velocity and the coil driver's status in, excitation commands and a status out. No ROS.

What it may use: x_c, v_c (localisation) with their time stamps, and the driver's status
(limits, boost budget, applied A and f). It never sees a fold flag or fold parameters; a fold
is inferred from progress stalling or reversing, and its position is where that happened.

Phases (capsule_msgs/ControllerStatus.PHASE_*):
- IDLE: no state yet, or the driver is not active.
- CRUISE: the map's best robust flat-substrate excitation within the continuous limit.
  After `warmup_time`, and only once the capsule has advanced at least `min_progress` (from its
  lowest point) since
  this cruise began (so backward drift from rest, or a capsule that never moved, is not
  taken for a fold), progress over the last `stall_window` below `stall_speed` * window
  (stall or reversal) -> ENGAGED; the fold is believed at the furthest x_c of that window.
- ENGAGED -> CROSSING at once: an attempt is a kick from the crossing map. A stalled capsule
  at a fold is in a periodic orbit locked to the drive, and whether a kick crosses depends on
  the drive phase at which it starts (a big 12 Hz stroke goes forward or back). So an attempt
  is made repeatable: 'prep' asks for A = 0 at the kick frequency (the driver lowers A at its
  slew limit and takes the new f while A is zero), 'dwell' lets the capsule and magnet settle
  for `settle_time`, 'kick' asks the driver for a burst: start at drive phase `kick_phase`
  (the driver synchronises to its own phase, so command latency does not matter) and back to
  zero `kick_time` later (boost above the continuous limit only while the driver's budget
  covers it and `boost_reserve`). Later attempts step the phase through kick_phase +-
  kick_phase_spread / 2 (golden-ratio steps). A failed attempt returns to cruise until the
  capsule stalls again ('reset'); after `attempts_per_candidate` failures the next map entry is
  tried, which is how a fold of an unknown, harder case is handled. A capsule thrown back
  behind an earlier fold stalls there first: that fold is engaged again (and no longer
  counted as crossed).
- CROSSED: x_c passed the fold position (the stall point) by `clear_distance`, which must
  cover the whole fold contact seen from the stall point: the capsule's body has to move past
  the obstacle, so the default 30 mm >= L + 2R + 2 w_max (15 + 11 + 3.3 mm); for the Table-2
  folds contact runs from g_b ~ 8 mm to the far end ~ 32 mm. Then cruise again, shown for
  `crossed_hold_time`, then CRUISE (the next fold is met the same way).
- ABORTED: engaged for `give_up_time` without crossing: back off (the map's most robust
  backward excitation) for `back_off_time`, then amplitude zero; the message says why.
- STALE: the state stream stopped (decided by the node on a wall clock): no commands at all,
  so the driver's watchdog takes the coil to zero; on new state the controller cruises again.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any, Mapping

from capsule_coil.contract import Command, envelope, frequency_taken_at_once, is_active

from .crossing_map import CrossingEntry, CrossingMap, lower_bound
from .params import validate

GOLDEN = 0.6180339887498949


class Phase(IntEnum):
    """Values equal capsule_msgs/ControllerStatus.PHASE_*."""

    IDLE = 0
    CRUISE = 1
    ENGAGED = 2
    CROSSING = 3
    CROSSED = 4
    ABORTED = 5
    STALE = 6

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass(frozen=True)
class DriverInfo:
    """The part of capsule_msgs/CoilDriverStatus the controller uses."""

    active: bool
    continuous_amplitude_limit: float
    peak_amplitude_limit: float
    boost_budget: float
    frequency_min: float
    frequency_max: float
    applied_amplitude: float
    applied_frequency: float
    state_label: str = "active"
    fault_reason: str = ""

    @classmethod
    def from_status(cls, status: Any) -> "DriverInfo":
        """From a capsule_coil.contract.DriverStatus or a capsule_msgs/CoilDriverStatus message."""
        label = getattr(status, "state_label", "") or getattr(getattr(status, "state", None), "label", "")
        return cls(is_active(status), float(status.continuous_amplitude_limit),
                   float(status.peak_amplitude_limit), float(status.boost_budget),
                   float(status.frequency_min), float(status.frequency_max),
                   float(status.applied_amplitude), float(status.applied_frequency),
                   str(label), str(getattr(status, "fault_reason", "")))


@dataclass
class Status:
    """The fields of capsule_msgs/ControllerStatus."""

    phase: Phase
    x_c: float
    v_avg: float
    fold_position: float
    folds_crossed: int
    commanded_amplitude: float
    commanded_frequency: float
    time_in_phase: float
    boost_time_used: float
    message: str
    stamp: float = 0.0
    crossing_probability: float = math.nan         # the current kick entry's, from a probability map
    crossing_probability_lower: float = math.nan   # lower end of its Wilson 95 % interval

    @property
    def phase_label(self) -> str:
        return self.phase.label


class History:
    """The (t, x_c) history, times non-decreasing: a deque, plus what `progress` needs kept up
    as samples come and go, so that it costs O(1) per sample instead of a pass over the
    history (a 1 s history at 1 kHz: the pass was most of the controller's CPU).

    progress(window) = (x1 - x0, max x) over the entries with t >= t1 - window - 1e-9 (t1, x1
    the newest; x0 the first such entry), None while the history spans less than the window:
    exactly the values of the direct pass (the same entries; max picks one of them)."""

    def __init__(self) -> None:
        self._d: deque[tuple[float, float]] = deque()
        self._abs0 = 0                 # absolute index of _d[0]
        self._mx: deque[tuple[int, float]] = deque()   # (index, x), x decreasing: window maxima
        self._window: float | None = None
        self._start = 0                # absolute index of the window's first entry

    def __len__(self) -> int:
        return len(self._d)

    def __bool__(self) -> bool:
        return bool(self._d)

    def __iter__(self):
        return iter(self._d)

    def __getitem__(self, i: int) -> tuple[float, float]:
        return self._d[i]

    def append(self, item: tuple[float, float]) -> None:
        i, x = self._abs0 + len(self._d), item[1]
        self._d.append(item)
        mx = self._mx
        while mx and mx[-1][1] <= x:
            mx.pop()
        mx.append((i, x))

    def popleft(self) -> tuple[float, float]:
        self._abs0 += 1
        return self._d.popleft()

    def clear(self) -> None:
        self._abs0 += len(self._d)
        self._d.clear()
        self._mx.clear()
        self._window = None

    def progress(self, window: float) -> tuple[float, float] | None:
        d = self._d
        if not d or d[-1][0] - d[0][0] < window - 1e-9:
            return None
        t1, x1 = d[-1]
        lo = t1 - window - 1e-9
        mx = self._mx
        if window != self._window or self._start < self._abs0:
            # first call, another window, or the window's start trimmed away: from the front
            self._window, self._start = window, self._abs0
            mx.clear()
            for k, (_, x) in enumerate(d):
                while mx and mx[-1][1] <= x:
                    mx.pop()
                mx.append((self._abs0 + k, x))
        start, a0 = self._start, self._abs0
        while d[start - a0][0] < lo:
            start += 1
        self._start = start
        while mx[0][0] < start:
            mx.popleft()
        return (x1 - d[start - a0][1], mx[0][1])


@dataclass
class ControllerConfig:
    """Validated controller settings (see params.PARAMETERS for meanings and ranges)."""

    values: dict[str, Any]

    @staticmethod
    def from_mapping(values: Mapping[str, Any] | None = None) -> "ControllerConfig":
        return ControllerConfig(validate(values or {}))

    def __getattr__(self, name: str) -> Any:
        try:
            return self.__dict__["values"][name]
        except KeyError:
            raise AttributeError(name) from None


@dataclass
class CrossingEvent:
    """One fold met: where, when engaged, when cleared (the controller's belief that it crossed;
    None: not), attempts, boost used."""

    fold_position: float
    t_engaged: float
    t_cleared: float | None = None
    attempts: int = 0
    boost_time: float = 0.0
    entries: list[tuple[float, float]] = field(default_factory=list)


class FoldCrossingController:
    def __init__(self, config: ControllerConfig, cmap: CrossingMap) -> None:
        self.cfg = config
        self.map = cmap
        self.driver: DriverInfo | None = None
        self.phase = Phase.IDLE
        self.message = "waiting for state and an active coil driver"
        self.t = math.nan
        self.x_c = math.nan
        self.v_c = math.nan
        self.t_phase = math.nan
        self.folds_crossed = 0
        self.boost_time_used = 0.0
        self.events: list[CrossingEvent] = []
        self._entered: deque[Status] = deque(maxlen=8)   # see _enter
        self._hist = History()   # (t, x_c) over max(stall, v_avg) window
        self._cmd: Command | None = None
        self._target: Command | None = None
        self._fold = math.nan
        self._sub = ""            # crossing sub-step: prep | dwell | kick | reset
        self._t_sub = math.nan
        self._attempt = 0         # attempts at this fold
        self._cand_i = 0
        self._cand_fail = 0
        self._entry: CrossingEntry | None = None
        self._dwell = 0.0
        self._kick_phase = -1.0
        self._t_engaged = math.nan
        self._t_cruise = math.nan
        self._x_cruise_min = math.nan   # lowest x_c since this cruise began
        self._advance = math.nan        # largest forward advance from that lowest point
        self._rest_until = math.nan     # cruise interrupted by a rest at A = 0 until then
        self._keep_advance = False      # that rest follows a crossing: keep the cruise's advance
        self._t_stall_ref = math.nan
        self._cruise: Command | None = None
        self._backoff: Command | None = None

    # --- limits --------------------------------------------------------------------------
    def limits(self) -> tuple[float, float, float, float]:
        """(continuous A, peak A, f_min, f_max): the controller's own, narrowed by the driver's."""
        c = self.cfg
        a, p, lo, hi = c.amplitude_limit, c.peak_amplitude_limit, c.frequency_min, c.frequency_max
        if self.driver is not None:   # what the driver says it accepts (capsule_coil's rule)
            e = envelope(self.driver)
            a, p = min(a, e.continuous_amplitude), min(p, e.peak_amplitude)
            lo, hi = max(lo, e.frequency_min), min(hi, e.frequency_max)
        return a, max(a, p), lo, hi

    def _choose_cruise(self) -> None:
        a, _, lo, hi = self.limits()
        c = self.cfg
        if c.cruise_amplitude > 0:
            self._cruise = Command(min(c.cruise_amplitude, a), min(max(c.cruise_frequency, lo), hi), c.ramp_time)
        else:
            clo, chi = max(lo, c.cruise_frequency_min), min(hi, c.cruise_frequency_max)
            pt = self.map.cruise(a, clo, chi)
            if pt is None:
                raise ValueError(f"crossing map has no forward flat-substrate point within "
                                 f"A <= {a:g} N, f in [{clo:g}, {chi:g}] Hz")
            # started at the drive phase the map found best from rest (the driver synchronises)
            psi = self.map.cruise_start_phase(pt) if c.cruise_phase_sync else -1.0
            self._cruise = Command(pt.amplitude, pt.frequency, c.ramp_time, psi)
        bo = self.map.back_off(a, lo, hi)
        self._backoff = Command(bo.amplitude, bo.frequency, c.ramp_time) if bo else Command(0.0, self._cruise.frequency)

    @property
    def cruise_command(self) -> Command:
        if self._cruise is None:
            self._choose_cruise()
        assert self._cruise is not None
        return self._cruise

    # --- inputs --------------------------------------------------------------------------
    def on_driver_status(self, info: DriverInfo) -> None:
        old = self.limits()
        self.driver = info
        if self.limits() != old:
            self._cruise = None  # re-choose within the new limits
        if not info.active and self.phase not in (Phase.IDLE, Phase.STALE, Phase.ABORTED):
            self._enter(Phase.IDLE, f"coil driver {info.state_label}"
                        + (f": {info.fault_reason}" if info.fault_reason else ""))

    def on_stale(self, reason: str) -> None:
        """The node saw no state for stale_timeout: stop commanding and say so."""
        if self.phase != Phase.STALE:
            self._enter(Phase.STALE, reason)
        self._cmd = None

    def on_state(self, t: float, x_c: float, v_c: float) -> Command | None:
        """Advance the state machine with one measurement; returns the command to apply now
        (None: command nothing)."""
        if not (math.isfinite(t) and math.isfinite(x_c) and math.isfinite(v_c)):
            return self._cmd
        if math.isfinite(self.t) and t < self.t:   # time went back: a simulator reset
            self._hist.clear()
            if self.phase not in (Phase.IDLE, Phase.STALE):
                self._enter(Phase.IDLE, "time went backwards (reset): starting over")
        dt = t - self.t if math.isfinite(self.t) and t >= self.t else 0.0
        # boost used: the driver's applied amplitude above its continuous limit (a burst is
        # shorter than the time its command is held)
        if self.driver is not None and self.driver.active and \
                self.driver.applied_amplitude > self.driver.continuous_amplitude_limit + 1e-12:
            self.boost_time_used += dt
            if self.events:
                self.events[-1].boost_time += dt
        self.t, self.x_c, self.v_c = t, x_c, v_c
        if math.isfinite(self._x_cruise_min):
            self._x_cruise_min = min(self._x_cruise_min, x_c)
            self._advance = max(self._advance, x_c - self._x_cruise_min)
        self._hist.append((t, x_c))
        keep = max(self.cfg.stall_window, self.cfg.v_avg_window) + 0.05
        while self._hist and self._hist[0][0] < t - keep:
            self._hist.popleft()
        if self.phase == Phase.STALE:
            self._hist.clear()
            self._hist.append((t, x_c))
            self._enter(Phase.IDLE, "state stream back")
        self._step()
        return self._cmd

    # --- outputs -------------------------------------------------------------------------
    @property
    def command(self) -> Command | None:
        return self._cmd

    def status(self) -> Status:
        cmd = self._cmd
        return Status(self.phase, self.x_c, self.v_avg(), self._fold if self.phase in (
            Phase.ENGAGED, Phase.CROSSING, Phase.CROSSED, Phase.ABORTED) else math.nan,
            self.folds_crossed, cmd.amplitude if cmd else 0.0, cmd.frequency if cmd else 0.0,
            (self.t - self.t_phase) if math.isfinite(self.t_phase) else 0.0,
            self.boost_time_used, self.message, self.t,
            *self._entry_probability())

    def _entry_probability(self) -> tuple[float, float]:
        """(p, lower bound) of the kick entry in use while crossing (NaN: none, or a deterministic map)."""
        e = self._entry
        if e is None or self.phase not in (Phase.CROSSING, Phase.CROSSED):
            return math.nan, math.nan
        return e.probability, e.probability_low

    def v_avg(self) -> float:
        return self._rate(self.cfg.v_avg_window)

    # --- internals -----------------------------------------------------------------------
    def _rate(self, window: float) -> float:
        """Average velocity over the last `window` s of history (nan if too short)."""
        if len(self._hist) < 2:
            return math.nan
        t1, x1 = self._hist[-1]
        for t0, x0 in self._hist:  # noqa: B007 (the last (t0, x0) before the window is the answer)
            if t0 >= t1 - window - 1e-9:
                break
        return (x1 - x0) / (t1 - t0) if t1 > t0 else math.nan

    def _progress(self, window: float) -> tuple[float, float] | None:
        """(progress over the last window, furthest x_c in it); None if history is short."""
        return self._hist.progress(window)

    def _enter(self, phase: Phase, message: str) -> None:
        self.phase, self.message, self.t_phase = phase, message, self.t
        # ENGAGED turns into CROSSING within the same sample: kept, so that the node can
        # publish every phase entered (the engagement, engaged_at, is on the record)
        self._entered.append(self.status())

    def take_entered(self) -> list[Status]:
        """The statuses of the phases entered since the last call, in order (oldest first;
        at most the last 8)."""
        out = list(self._entered)
        self._entered.clear()
        return out

    def _set(self, cmd: Command | None) -> None:
        """Ask for `cmd`. A change of frequency goes through zero amplitude: the driver slews f
        under force but takes a new f at once while A is zero (capsule_coil.contract.
        frequency_taken_at_once), and sweeping through the frequencies in between at full
        amplitude can throw the capsule backwards (the flat-substrate speed changes sign many
        times below 35 Hz)."""
        self._target = cmd
        d = self.driver
        if cmd is not None and d is not None and cmd.amplitude > 0 and \
                abs(d.applied_frequency - cmd.frequency) > 0.5 and not frequency_taken_at_once(d.applied_amplitude):
            cmd = Command(0.0, cmd.frequency, cmd.ramp_time)
        elif cmd is not None and d is not None and abs(d.applied_frequency - cmd.frequency) > 0.5 \
                and self._cmd is not None and self._cmd.amplitude == 0.0 and cmd.amplitude > 0:
            cmd = Command(0.0, cmd.frequency, cmd.ramp_time)   # still waiting for the new f
        self._cmd = cmd

    def _stalled(self, since: float) -> float | None:
        """Furthest x_c of the window if progress stalled (and the window lies after `since`)."""
        w = self.cfg.stall_window
        if self.t - since < w:
            return None
        pr = self._progress(w)
        if pr is None:
            return None
        dx, xmax = pr
        return xmax if dx < self.cfg.stall_speed * w else None

    def _step(self) -> None:
        c = self.cfg
        if self.phase == Phase.STALE:
            self._cmd = None
            return
        if self.phase == Phase.IDLE:
            if self.driver is None or not self.driver.active:
                self._set(None)
                return
            self._start_cruise("cruising at the best robust flat-substrate excitation")
            return
        if self.phase in (Phase.CRUISE, Phase.CROSSED):
            if self._cruise_guarded():
                return
            if self.phase == Phase.CROSSED and self.t - self.t_phase >= c.crossed_hold_time:
                ev = self.events[-1]
                self._enter(Phase.CRUISE, f"cruising after fold {self.folds_crossed} (engaged_at "
                            f"{ev.t_engaged:.3f} s, cleared_at {ev.t_cleared:.3f} s)")
            advanced = self._advance >= c.min_progress - 1e-12
            xs = None if c.fixed_cruise or not advanced else self._stalled(self._t_cruise + c.warmup_time)
            if xs is not None:
                self._engage(xs)
            return
        if self.phase in (Phase.ENGAGED, Phase.CROSSING):
            self._crossing_step()
            return
        if self.phase == Phase.ABORTED:
            if self.t - self.t_phase < c.back_off_time:
                self._set(self._backoff)
            else:
                self._set(Command(0.0, self.cruise_command.frequency, c.ramp_time))

    def _cruise_guarded(self) -> bool:
        """Cruise, unless the capsule runs backwards under it: a failed kick (the fold throws
        the capsule back) can leave it on a backward attractor of the cruise excitation, while
        from rest the cruise goes forward. So on more than `reverse_distance` lost over a stall
        window, rest at A = 0 for `settle_time` and start the cruise again from rest. True while
        resting. Not in fixed_cruise (the baseline is the bare cruise excitation)."""
        c = self.cfg
        if c.fixed_cruise or c.reverse_distance <= 0:
            self._set(self.cruise_command)
            return False
        if math.isfinite(self._rest_until):
            if self.t < self._rest_until:
                self._set(Command(0.0, self.cruise_command.frequency, c.ramp_time))
                return True
            self._rest_until = math.nan
            if self._keep_advance:
                # the rest after a crossing: the cruise goes on from the crossing (its advance
                # kept), only the warmup restarts (see _rest_before_cruise)
                self._t_cruise = self.t
            else:
                self._mark_cruise_start()
            self._keep_advance = False
            self._t_stall_ref = self.t
        if self.t - self._t_cruise >= c.stall_window:
            pr = self._progress(c.stall_window)
            if pr is not None and pr[0] < -c.reverse_distance:
                self._rest_until = self.t + c.settle_time
                self.message = (f"running backwards under cruise ({pr[0] * 1e3:.1f} mm in "
                                f"{c.stall_window:g} s) at x_c = {self.x_c * 1e3:.2f} mm: rest, then cruise from rest")
                self._set(Command(0.0, self.cruise_command.frequency, c.ramp_time))
                return True
        self._set(self.cruise_command)
        return False

    def _rest_before_cruise(self, keep_advance: bool = False) -> None:
        """After a kick the capsule and magnet are far from rest, where the cruise can run a
        long backward transient (the map's cruise is forward from rest): rest at A = 0 for
        settle_time, then cruise (see _cruise_guarded). Not in fixed_cruise.

        keep_advance (after a crossing): the cruise that follows keeps the advance counted
        since the crossing. A kick can carry the capsule over the next fold too and leave it
        against the one after (the trial found it: 2 of the first 8 segments of 10 folds);
        cruising from rest there, it moved 1.2 mm and was held, so with its advance reset it
        never reached min_progress, never engaged and cruised against the fold for good."""
        c = self.cfg
        if c.fixed_cruise or c.reverse_distance <= 0 or c.settle_time <= 0:
            self._set(self.cruise_command)
            return
        self._keep_advance = keep_advance
        self._rest_until = self.t + c.settle_time
        self._set(Command(0.0, self.cruise_command.frequency, c.ramp_time))

    def _mark_cruise_start(self) -> None:
        self._t_cruise = self.t
        self._x_cruise_min, self._advance = self.x_c, 0.0

    def _start_cruise(self, message: str) -> None:
        self._mark_cruise_start()
        self._enter(Phase.CRUISE, message)
        self._set(self.cruise_command)

    def _engage(self, x_stall: float, why: str = "") -> None:
        self._fold = x_stall
        self._t_engaged = self.t
        self._attempt = 0
        self._cand_i = 0
        self._cand_fail = 0
        self.events.append(CrossingEvent(x_stall, self.t))
        self._enter(Phase.ENGAGED, f"{why}engaged_at {self.t:.3f} s: progress stalled at x_c = "
                    f"{x_stall * 1e3:.2f} mm: fold ahead")
        self._begin_attempt()

    def _candidates(self) -> tuple[list[CrossingEntry], list[CrossingEntry]]:
        """(entries within the peak limit, within the continuous limit), best first. Boost is a
        thermal budget: an entry above the continuous limit goes first only if it buys a
        higher lower bound of crossing probability (a probability map), success or first-kick
        rate than the best one within the limit."""
        a, p, lo, hi = self.limits()
        boosted = sorted(self.map.candidates(p, lo, hi), key=lambda e: (
            -lower_bound(e), -e.success, -e.first_kick, e.amplitude > a + 1e-12, e.mean_time, e.amplitude))
        return boosted, self.map.candidates(a, lo, hi)

    def kick_order(self) -> list[CrossingEntry]:
        """The crossing entries in the order attempts take them (boost budget permitting)."""
        boosted, plain = self._candidates()
        return boosted or plain

    def _boost_ok(self, amplitude: float) -> bool:
        a, _, _, _ = self.limits()
        if amplitude <= a + 1e-12:
            return True
        d = self.driver
        budget = d.boost_budget if d is not None else 0.0
        return budget >= self.cfg.kick_time + self.cfg.boost_reserve

    def _begin_attempt(self) -> None:
        boosted, plain = self._candidates()
        order = boosted or plain
        if not order:
            self._abort("the crossing map has no entry within the driver's limits")
            return
        entry = order[min(self._cand_i, len(order) - 1)]
        if not self._boost_ok(entry.amplitude):
            usable = [e for e in plain]
            if not usable:
                self._abort("boost budget exhausted and no crossing entry within the continuous limit")
                return
            entry = usable[min(self._cand_i, len(usable) - 1)]
        self._entry = entry
        self._attempt += 1
        ev = self.events[-1]
        ev.attempts = self._attempt
        ev.entries.append(entry.key)
        # golden-ratio steps through the kick period: the phase at which the kick starts
        self._dwell = self.cfg.settle_time
        # the drive phase of the kick: the map's best, then golden-ratio steps across the spread
        k = self._attempt - 1
        step = ((k * GOLDEN + 0.5) % 1.0 - 0.5) * self.cfg.kick_phase_spread
        base = entry.start_phase if entry.start_phase >= 0 else self.cfg.kick_phase
        self._kick_phase = (base + step) % (2 * math.pi) if self.cfg.kick_phase >= 0 else -1.0
        self._sub, self._t_sub = "prep", self.t
        self._enter(Phase.CROSSING, f"attempt {self._attempt}: kick A = {entry.amplitude:.3f} N at "
                    f"f = {entry.frequency:.1f} Hz " + (
                        f"(P = {entry.probability:.2f}, 95 % {entry.probability_low:.2f}-{entry.probability_high:.2f}, "
                        f"N = {entry.samples})" if entry.samples else f"(map success {entry.success:.0%})"))
        self._set(Command(0.0, entry.frequency, self.cfg.ramp_time))

    def _abort(self, why: str) -> None:
        ev = self.events[-1] if self.events else None
        self._enter(Phase.ABORTED, f"gave up on the fold at x_c = {self._fold * 1e3:.2f} mm: {why}; "
                    f"backing off" + (f" after {ev.attempts} attempts" if ev else ""))
        self._set(self._backoff)

    def _crossing_step(self) -> None:
        c = self.cfg
        e = self._entry
        assert e is not None
        if self.x_c >= self._fold + c.clear_distance:
            self.folds_crossed += 1
            self.events[-1].t_cleared = self.t
            self._mark_cruise_start()
            # cleared_at, not crossed_at: the controller cannot see the fold's far end (README
            # "Crossing events"); clear_distance makes this its later, safe estimate of it
            self._enter(Phase.CROSSED, f"fold {self.folds_crossed} cleared_at {self.t:.3f} s: x_c "
                        f"{c.clear_distance * 1e3:g} mm past the stall point {self._fold * 1e3:.2f} mm, "
                        f"{self.t - self._t_engaged:.3f} s after engaged_at {self._t_engaged:.3f} s "
                        f"({self._attempt} attempt{'s' if self._attempt > 1 else ''})")
            self._rest_before_cruise(keep_advance=True)
            return
        if self.t - self._t_engaged >= c.give_up_time:
            self._abort(f"not crossed within give_up_time = {c.give_up_time:g} s")
            return
        since = self.t - self._t_sub
        if self._sub == "prep":
            d = self.driver
            at_zero = d is not None and d.applied_amplitude <= 1e-9 and abs(d.applied_frequency - e.frequency) < 1e-6
            if at_zero or since >= c.prep_timeout:
                self._sub, self._t_sub = "dwell", self.t
            since = self.t - self._t_sub
        if self._sub == "dwell":
            if since >= self._dwell - 1e-9:
                if not self._boost_ok(e.amplitude):   # budget went since the attempt began
                    self._begin_attempt()
                    return
                self._sub, self._t_sub = "kick", self.t
                # a burst: the driver starts it at the kick phase and ends it after kick_time
                self._set(Command(e.amplitude, e.frequency, c.ramp_time, self._kick_phase, c.kick_time))
            return
        if self._sub == "kick":
            # up to a period waiting for the phase, the burst, and its ramp down
            if since >= c.kick_time + (1.0 / e.frequency if self._kick_phase >= 0 else 0.0) + c.kick_tail:
                self._sub, self._t_sub = "reset", self.t
                self._t_stall_ref = self.t
                self._mark_cruise_start()
                self._rest_before_cruise()
                self.message = f"attempt {self._attempt} did not cross: cruising until stalled again"
            return
        if self._sub == "reset":
            if self._cruise_guarded():
                self._t_sub = self.t
                return
            stalled = self._stalled(self._t_stall_ref + c.warmup_time)
            # the next kick only at the fold: a capsule thrown back cruises back to it first
            near = self.x_c >= self._fold - c.near_distance
            if stalled is not None and stalled < self._fold - c.near_distance:
                # thrown back behind an earlier fold (cruise does not stall on the flat): that
                # fold is met again, and is no longer crossed
                again = [e for e in self.events[:-1] if e.t_cleared is not None
                         and abs(e.fold_position - stalled) <= c.near_distance]
                if again:
                    self.folds_crossed = max(0, self.folds_crossed - 1)
                self.events[-1].attempts = self._attempt
                self._engage(stalled, f"thrown back {(self._fold - stalled) * 1e3:.1f} mm behind the fold "
                                      f"at {self._fold * 1e3:.2f} mm: ")
                return
            if near and (stalled is not None or since >= c.reset_timeout):
                if stalled is not None:   # the fold does not move: keep the furthest stall point
                    self._fold = max(self._fold, stalled)
                self._cand_fail += 1
                if self._cand_fail >= c.attempts_per_candidate:
                    self._cand_fail = 0
                    self._cand_i += 1
                self._begin_attempt()
