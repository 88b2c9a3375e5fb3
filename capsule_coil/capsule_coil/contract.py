"""The coil driver contract: what anything that drives the inner magnet must do, and the safety
logic (limits, boost budget, watchdog, lifecycle) that every implementation shares.

A coil driver turns excitation commands (amplitude A [N], frequency f [Hz], optional ramp time)
into the excitation actually applied, F_e = A sin(phase) with phase' = 2 pi f. The driver, not
its client, owns:

- a lifecycle, like a ros2 managed node (demos/lifecycle_py) or a ros2_control hardware
  component: ``unconfigured -> configure -> inactive -> activate -> active``, ``deactivate``
  back to inactive, ``cleanup`` back to unconfigured, and ``fault``, left only by
  ``reset_fault`` (to inactive) and then ``activate``;
- hard limits it enforces whatever it is told (`CoilLimits`): a continuous amplitude limit, a
  peak amplitude allowed only while a boost budget lasts (a thermal rating: `boost_time`
  seconds above the continuous limit, refilled over `boost_window`), a frequency band and a
  maximum slew of A and f;
- a command watchdog: no valid command for `watchdog_timeout` while active -> fault, the
  amplitude ramps to zero within `fault_ramp_time` and stays there until re-activated. It
  arms at the first accepted command after activation (until then the amplitude is zero, so
  a client may connect late without tripping it);
- command validation: NaN, inf, negative or over-limit values are refused with a reason,
  counted, and never applied;
- a phase-synchronised start: a command with ``start_phase`` in [0, 2 pi) holds the amplitude
  where it is until the driver's own phase reaches start_phase (to a tick), then ramps, so a
  client's kick starts at a known phase of the drive whatever its command latency; with
  ``burst_time`` > 0 the driver itself ends it that long after the ramp began (back to A = 0),
  so the kick's length does not depend on latency either. A repeat of the same command does
  not re-arm the wait or the burst.

Time is the driver's own clock, advanced only by `update(t)` (seconds: model time in the
simulator, a monotonic clock on hardware); commands and transitions take effect at the
driver's current time, the end of the last update. `update(t)` advances the driver to t and returns
the excitation applied over the elapsed interval as linear `Piece`s of A and f, each with the
driver's phase at its start (`phase0`): the driver is the one owner of the phase
(`advance_phase`), and whoever integrates the force (the model's `advance`) starts each piece
from it. The output
stage (`CoilDriverBase._output`) is the one place an implementation differs: ideal in
`SimulatedCoil`, a first-order current lag in `RLCoil`, the amplifier in a hardware driver.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum
from typing import Any, Mapping, NamedTuple, Protocol, runtime_checkable

from capsule_params import ParameterError, Spec, check

TWO_PI = 2.0 * math.pi


class DriverState(IntEnum):
    """Lifecycle states; values equal capsule_msgs/CoilDriverStatus.STATE_*."""

    UNCONFIGURED = 0
    INACTIVE = 1
    ACTIVE = 2
    FAULT = 3

    @property
    def label(self) -> str:
        return self.name.lower()


class Transition(IntEnum):
    """Transitions; values equal capsule_msgs/srv/DriverTransition constants."""

    CONFIGURE = 0
    ACTIVATE = 1
    DEACTIVATE = 2
    CLEANUP = 3
    RESET_FAULT = 4


class Piece(NamedTuple):
    """Excitation applied over [t0, t1]: A and f linear in between (the model's `advance`
    takes exactly this). Consecutive pieces tile time; f may jump between pieces only while A
    is zero."""

    t0: float
    t1: float
    amplitude0: float
    frequency0: float
    amplitude1: float
    frequency1: float
    phase0: float = 0.0  # the driver's drive phase at t0 [rad, 0..2 pi): the model starts the piece from it


@dataclass(frozen=True)
class Command:
    """One excitation command, the type the controller, the drivers, the closed-loop harness and
    the map generation pass around (capsule_msgs/ExcitationCommand less its header and seq)."""

    amplitude: float            # [N]
    frequency: float            # [Hz]
    ramp_time: float = 0.0      # [s] 0: at the slew limits
    start_phase: float = -1.0   # [rad] the driver starts the ramp at this drive phase; < 0: at once
    burst_time: float = 0.0     # [s] > 0: the driver goes back to A = 0 this long after the ramp began


class CommandResult(NamedTuple):
    accepted: bool
    reason: str  # empty when accepted


def send(driver: "CoilDriver", cmd: Command) -> CommandResult:
    """Offer `cmd` to a driver (any CoilDriver: its `command` takes the fields in this order)."""
    return driver.command(cmd.amplitude, cmd.frequency, cmd.ramp_time, cmd.start_phase, cmd.burst_time)


class TransitionResult(NamedTuple):
    success: bool
    message: str
    state: DriverState


@dataclass(frozen=True)
class DriverStatus:
    """What a driver reports; the fields of capsule_msgs/CoilDriverStatus."""

    state: DriverState
    driver: str
    applied_amplitude: float
    applied_frequency: float
    target_amplitude: float
    target_frequency: float
    command_age: float  # [s] since the last accepted command; -1 if none since activation
    continuous_amplitude_limit: float
    peak_amplitude_limit: float
    boost_budget: float
    frequency_min: float
    frequency_max: float
    commands_accepted: int
    commands_refused: int
    last_refusal: str
    fault_reason: str


# name -> Spec. The sim node and the driver node declare these as ROS parameters `coil.<name>`.
LIMIT_PARAMETERS: dict[str, Spec] = {
    "continuous_amplitude": Spec(0.2, 0.0, 10.0, "N", "amplitude allowed indefinitely"),
    "peak_amplitude": Spec(0.25, 0.0, 10.0, "N", "amplitude allowed while the boost budget lasts"),
    "boost_time": Spec(2.0, 0.0, 600.0, "s", "time above the continuous limit a full budget allows"),
    "boost_window": Spec(10.0, 0.001, 3600.0, "s", "thermal window: an empty budget refills in window - boost_time"),
    "frequency_min": Spec(10.0, 0.001, 2000.0, "Hz", "lowest frequency the driver applies"),
    "frequency_max": Spec(80.0, 0.001, 2000.0, "Hz", "highest frequency the driver applies"),
    "amplitude_slew": Spec(5.0, 1e-6, 1e6, "N/s", "maximum rate of change of the applied amplitude"),
    "frequency_slew": Spec(200.0, 1e-6, 1e6, "Hz/s", "maximum rate of change of the applied frequency"),
    "watchdog_timeout": Spec(0.5, 0.0, 60.0, "s", "fault when no valid command for this long (0: off)"),
    "fault_ramp_time": Spec(0.1, 0.0, 10.0, "s", "on fault the amplitude reaches zero within this time"),
    "tick": Spec(1e-3, 1e-5, 0.1, "s", "resolution of limits, ramps and watchdog"),
    "max_ramp_time": Spec(60.0, 0.0, 3600.0, "s", "longest ramp_time a command may ask for"),
    # Not enforced by the driver but declared by it: how closely its calibrated output follows
    # the command in steady state, the conformance suite's `tracking` check holds it to this.
    # 1 % is an assumption (a calibrated current amplifier's datasheet class), not the paper's.
    "calibration_tolerance": Spec(0.01, 0.0, 1.0, "", "declared steady-state error of the applied "
                                  "amplitude and frequency, relative to the command (tracking check)"),
}


@dataclass(frozen=True)
class CoilLimits:
    """Hard limits of a coil driver (SI). Defaults: the paper's crossing amplitudes (0.18-0.22 N)
    fit under the peak, the flat-substrate ones under the continuous limit."""

    # defaults, ranges and units: LIMIT_PARAMETERS above (written once)
    continuous_amplitude: float = LIMIT_PARAMETERS["continuous_amplitude"].default
    peak_amplitude: float = LIMIT_PARAMETERS["peak_amplitude"].default
    boost_time: float = LIMIT_PARAMETERS["boost_time"].default
    boost_window: float = LIMIT_PARAMETERS["boost_window"].default
    frequency_min: float = LIMIT_PARAMETERS["frequency_min"].default
    frequency_max: float = LIMIT_PARAMETERS["frequency_max"].default
    amplitude_slew: float = LIMIT_PARAMETERS["amplitude_slew"].default
    frequency_slew: float = LIMIT_PARAMETERS["frequency_slew"].default
    watchdog_timeout: float = LIMIT_PARAMETERS["watchdog_timeout"].default
    fault_ramp_time: float = LIMIT_PARAMETERS["fault_ramp_time"].default
    tick: float = LIMIT_PARAMETERS["tick"].default
    max_ramp_time: float = LIMIT_PARAMETERS["max_ramp_time"].default
    calibration_tolerance: float = LIMIT_PARAMETERS["calibration_tolerance"].default

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, check(LIMIT_PARAMETERS[f.name], f"coil.{f.name}", getattr(self, f.name)))
        if self.peak_amplitude < self.continuous_amplitude:
            raise ParameterError("coil.peak_amplitude", self.peak_amplitude,
                                      f"[coil.continuous_amplitude = {self.continuous_amplitude:g}, 10] N")
        if self.frequency_max <= self.frequency_min:
            raise ParameterError("coil.frequency_max", self.frequency_max,
                                      f"(coil.frequency_min = {self.frequency_min:g}, 2000] Hz")
        if self.boost_time >= self.boost_window and self.boost_time > 0:
            raise ParameterError("coil.boost_time", self.boost_time,
                                      f"[0, coil.boost_window = {self.boost_window:g}) s")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "CoilLimits":
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ParameterError(f"coil.{unknown[0]}", data[unknown[0]], f"one of {', '.join(sorted(names))}")
        return cls(**dict(data))


class Envelope(NamedTuple):
    """The amplitudes and the band a driver accepts (SI): what a client may ask for."""

    continuous_amplitude: float   # [N] allowed indefinitely
    peak_amplitude: float         # [N] allowed while the boost budget lasts
    frequency_min: float          # [Hz]
    frequency_max: float          # [Hz]


def envelope(source: Any) -> Envelope:
    """The envelope of a `CoilLimits`, or of a status that reports it (`DriverStatus`, a
    capsule_msgs/CoilDriverStatus, anything with the ``*_amplitude_limit`` fields)."""
    if isinstance(source, CoilLimits):
        return Envelope(source.continuous_amplitude, source.peak_amplitude, source.frequency_min,
                        source.frequency_max)
    return Envelope(float(source.continuous_amplitude_limit), float(source.peak_amplitude_limit),
                    float(source.frequency_min), float(source.frequency_max))


def admissible(source: Any, amplitude: float, frequency: float) -> str:
    """"" if a driver with this envelope (see `envelope`) accepts A and f as far as its limits
    go (A above continuous is then boost, granted while the budget lasts); else the reason.
    The driver's own command check is this function; a client asks it instead of copying it."""
    e = envelope(source)
    if amplitude > e.peak_amplitude:
        return f"amplitude = {amplitude:g} N above the peak limit {e.peak_amplitude:g} N"
    if not e.frequency_min <= frequency <= e.frequency_max:
        return f"frequency = {frequency:g} Hz outside the band [{e.frequency_min:g}, {e.frequency_max:g}] Hz"
    return ""


def frequency_taken_at_once(amplitude: float, setpoint_amplitude: float = 0.0) -> bool:
    """The driver's frequency rule: while a force is applied f slews at most at
    `frequency_slew`; with the amplitude (applied and setpoint) zero there is nothing to keep
    continuous and a new f is taken at once. A client that wants a new f without sweeping
    through the ones between asks for A = 0 first and waits until this holds."""
    return amplitude == 0.0 and setpoint_amplitude == 0.0


def is_active(status: Any) -> bool:
    """True if a status (`DriverStatus` or a CoilDriverStatus message) says the driver is active."""
    return int(getattr(status, "state", DriverState.UNCONFIGURED)) == DriverState.ACTIVE


@runtime_checkable
class CoilDriver(Protocol):
    """The contract. The simulator, the ROS glue (coil_ros.py) and a hardware node talk to a
    driver only through these members. `CoilDriverBase` implements all of them; a new driver
    normally subclasses it and overrides the output stage and the resource hooks."""

    name: str
    limits: CoilLimits

    @property
    def state(self) -> DriverState: ...

    def transition(self, transition: Transition) -> TransitionResult:
        """Request a lifecycle transition, effective at the driver's current time. SUCCESS moves to the new state; FAILURE
        leaves the state unchanged and says why in the message. Never raises."""

    def command(self, amplitude: float, frequency: float, ramp_time: float,
                start_phase: float = -1.0, burst_time: float = 0.0) -> CommandResult:
        """Offer a command, effective at the driver's current time. Accepted only while active and within limits; the
        driver then moves its applied A and f toward it (linearly over ramp_time, never faster
        than the slew limits; ramp_time 0: at the slew limits). start_phase in [0, 2 pi): the
        amplitude starts to move only when the driver's phase reaches it (< 0: at once).
        burst_time > 0: burst_time after the ramp began the amplitude goes back to zero. A
        refused command changes nothing but the refusal counter and reason. Never raises."""

    def update(self, t: float) -> list[Piece]:
        """Advance the driver's clock to t (>= its current time) and return the excitation
        applied over the elapsed interval. Watchdog, boost budget and ramps are evaluated
        here. Never raises for a valid t."""

    def status(self) -> DriverStatus:
        """The driver's status at its current time."""


def advance_phase(phase: float, f0: float, f1: float, dt: float) -> float:
    """The drive phase dt after `phase` with f linear from f0 to f1: phase' = 2 pi f, wrapped to
    [0, 2 pi). The one place the phase is integrated: the drivers call it tick by tick and the
    pieces carry the result (`Piece.phase0`) to whoever integrates the force."""
    return (phase + TWO_PI * (f0 * dt + 0.5 * (f1 - f0) * dt)) % TWO_PI


def piece_from(p: Piece, t: float) -> Piece:
    """The part of piece p from t (t0 <= t <= t1) on: A and f cut on their lines, the phase at t."""
    if t <= p.t0:
        return p
    T, tau = p.t1 - p.t0, t - p.t0
    a = tau / T if T > 0 else 1.0
    A, f = p.amplitude0 + a * (p.amplitude1 - p.amplitude0), p.frequency0 + a * (p.frequency1 - p.frequency0)
    return Piece(t, p.t1, A, f, p.amplitude1, p.frequency1, advance_phase(p.phase0, p.frequency0, f, tau))


def _move_toward(x: float, target: float, step: float) -> float:
    if x < target:
        return min(target, x + step)
    return max(target, x - step)


def _time_above(a0: float, a1: float, level: float, dt: float) -> float:
    """Time a linear ramp from a0 to a1 over dt spends above level."""
    if a0 <= level and a1 <= level:
        return 0.0
    if a0 > level and a1 > level:
        return dt
    return dt * (max(a0, a1) - level) / abs(a1 - a0)


class CoilDriverBase:
    """Lifecycle, validation, limits, boost budget and watchdog; subclasses give the output.

    Two stages per tick: the *setpoint* (A_sp, f_sp) moves toward the accepted command at the
    commanded ramp rate, capped by the slew limits, with A capped to the continuous limit once
    the boost budget is spent; the *output* stage (`_output`) maps the setpoint piece to what
    the coil carries. Outside `active` the output stage is bypassed: the amplitude ramps
    linearly from its applied value to exactly zero (at the slew limit after deactivate,
    within fault_ramp_time after a fault).

    Hooks for subclasses (each returns an error string, or "" for success):
    `_on_configure`, `_on_activate`, `_on_deactivate`, `_on_cleanup`; and `_output(piece)`.
    `response_time` is how long the output may lag the setpoint (the boost budget keeps
    that much in reserve).
    """

    name = "base"
    response_time = 0.0

    def __init__(self, limits: CoilLimits | None = None, t0: float = 0.0) -> None:
        self.limits = limits or CoilLimits()
        self._state = DriverState.UNCONFIGURED
        self.t = float(t0)
        self.phase = 0.0  # integrates 2 pi f over the applied pieces: a waveform generator's phase
        self.accepted = 0
        self.refused = 0
        self.last_refusal = ""
        self.fault_reason = ""
        self.boost_budget = self.limits.boost_time
        self._boost_blocked = False
        self._reset_motion()

    # --- state ---------------------------------------------------------------------------
    @property
    def state(self) -> DriverState:
        return self._state

    def _reset_motion(self) -> None:
        lim = self.limits
        self.A = 0.0                      # applied (output) amplitude
        self.f = lim.frequency_min        # applied frequency
        self.A_sp = 0.0                   # setpoint amplitude
        self.cmd_A = 0.0                  # accepted command
        self.cmd_f = self.f
        self.rate_A = lim.amplitude_slew  # current ramp rates (|dA/dt|, |df/dt|)
        self.rate_f = lim.frequency_slew
        self.t_command: float | None = None  # last accepted command; the watchdog arms at the first
        self.sync_phase = -1.0            # amplitude held until the phase reaches this (< 0: not waiting)
        self._sync_cmd: tuple[float, ...] | None = None  # the command that armed it
        self.burst_time = 0.0             # > 0: the running command is a burst of this length
        self.burst_start: float | None = None   # when its ramp began

    # --- transitions ---------------------------------------------------------------------
    def transition(self, transition: Transition | int) -> TransitionResult:
        try:
            tr = Transition(int(transition))
        except ValueError:
            return TransitionResult(False, f"unknown transition {transition!r}", self._state)
        S = DriverState
        allowed = {Transition.CONFIGURE: S.UNCONFIGURED, Transition.ACTIVATE: S.INACTIVE,
                   Transition.DEACTIVATE: S.ACTIVE, Transition.CLEANUP: S.INACTIVE,
                   Transition.RESET_FAULT: S.FAULT}
        if self._state != allowed[tr]:
            return TransitionResult(False, f"cannot {tr.name.lower()} from {self._state.label} "
                                           f"(only from {allowed[tr].label})", self._state)
        if tr in (Transition.ACTIVATE, Transition.CLEANUP, Transition.RESET_FAULT) and self.A > 0.0:
            return TransitionResult(False, f"amplitude still ramping down ({self.A:.4g} N): "
                                           "try again when it is zero", self._state)
        if tr == Transition.CONFIGURE:
            err = self._on_configure()
            if err:
                return TransitionResult(False, f"configure failed: {err}", self._state)
            self._state = S.INACTIVE
        elif tr == Transition.ACTIVATE:
            err = self._on_activate()
            if err:
                return TransitionResult(False, f"activate failed: {err}", self._state)
            self._reset_motion()  # start from zero, never from a stale command
            self._state = S.ACTIVE
        elif tr == Transition.DEACTIVATE:
            self._on_deactivate()
            self._stop(self.limits.amplitude_slew)
            self._state = S.INACTIVE
        elif tr == Transition.CLEANUP:
            self._on_cleanup()
            self._state = S.UNCONFIGURED
        elif tr == Transition.RESET_FAULT:
            self.fault_reason = ""
            self._state = S.INACTIVE
        return TransitionResult(True, f"{tr.name.lower()}: now {self._state.label}", self._state)

    def fault(self, reason: str) -> None:
        """Enter fault (from any state but unconfigured): amplitude to zero within fault_ramp_time."""
        if self._state in (DriverState.UNCONFIGURED, DriverState.FAULT):
            return
        self.fault_reason = reason
        self._state = DriverState.FAULT
        ramp = self.limits.fault_ramp_time
        self._stop(math.inf if ramp <= 0.0 else self.A / ramp)

    def _stop(self, rate: float) -> None:
        self.A_sp = self.A
        self.cmd_A = 0.0
        self.sync_phase, self._sync_cmd = -1.0, None
        self.burst_time, self.burst_start = 0.0, None
        self.rate_A = max(rate, 1e-12)
        self.t_command = None

    # --- commands ------------------------------------------------------------------------
    def command(self, amplitude: float, frequency: float, ramp_time: float,
                start_phase: float = -1.0, burst_time: float = 0.0) -> CommandResult:
        reason = self._check(amplitude, frequency, ramp_time, start_phase, burst_time)
        if reason:
            self.refused += 1
            self.last_refusal = reason
            return CommandResult(False, reason)
        A, f, ramp, psi, burst = (float(amplitude), float(frequency), float(ramp_time), float(start_phase),
                                  float(burst_time))
        lim = self.limits
        key = (A, f, ramp, psi, burst)
        if psi < 0.0 and burst == 0.0:
            self.sync_phase, self._sync_cmd = -1.0, None
            self.burst_time, self.burst_start = 0.0, None
        elif self._sync_cmd != key:   # a repeat of the armed command does not re-arm
            self._sync_cmd = key
            self.sync_phase = psi if psi >= 0.0 else -1.0
            self.burst_time, self.burst_start = burst, (None if psi >= 0.0 else self.t)
        else:   # a repeat: the driver keeps what it does (waiting, bursting, or done)
            self.t_command = self.t
            self.accepted += 1
            return CommandResult(True, "")
        self.cmd_A, self.cmd_f = A, f
        if ramp > 0.0:
            self.rate_A = min(lim.amplitude_slew, max(abs(A - self.A_sp) / ramp, 1e-12))
            self.rate_f = min(lim.frequency_slew, max(abs(f - self.f) / ramp, 1e-12))
        else:
            self.rate_A, self.rate_f = lim.amplitude_slew, lim.frequency_slew
        self.t_command = self.t
        self.accepted += 1
        return CommandResult(True, "")

    def _check(self, A: Any, f: Any, ramp: Any, psi: Any = -1.0, burst: Any = 0.0) -> str:
        lim = self.limits
        for name, v in (("amplitude", A), ("frequency", f), ("ramp_time", ramp), ("start_phase", psi),
                        ("burst_time", burst)):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                return f"{name} = {v!r} is not a number"
            if not math.isfinite(v):
                return f"{name} = {v} is not finite"
            if v < 0.0 and name != "start_phase":
                return f"{name} = {v:g} is negative"
        if psi >= TWO_PI:
            return f"start_phase = {psi:g} rad not below 2 pi (< 0: start at once)"
        reason = admissible(lim, A, f)
        if reason:
            return reason
        if ramp > lim.max_ramp_time:
            return f"ramp_time = {ramp:g} s above the limit {lim.max_ramp_time:g} s"
        if self._state != DriverState.ACTIVE:
            extra = f" ({self.fault_reason}): reset_fault, then activate" if self._state == DriverState.FAULT \
                else ": activate it first"
            return f"driver {self._state.label}{extra}"
        return ""

    # --- time ----------------------------------------------------------------------------
    def update(self, t: float) -> list[Piece]:
        t = float(t)
        pieces: list[Piece] = []
        tick = self.limits.tick
        while self.t < t:
            end = self._steady_until(t)
            if end is not None:
                pieces.append(self._hold(end))
                continue
            # Ticks fall on multiples of `tick` whatever the callers' intervals, so the applied
            # excitation does not depend on how a run was cut into update() calls.
            k = math.floor(self.t / tick + 1e-9) + 1
            t1 = k * tick
            if t1 - self.t < 1e-9 * tick:
                t1 = (k + 1) * tick
            if t1 > t or t - t1 < 1e-9 * tick:
                t1 = t
            pieces.append(self._tick(t1))
        return _merge(pieces)

    def _steady_until(self, t: float) -> float | None:
        """If nothing can change before t but the watchdog, the end of that stretch (a tick
        boundary, as the tick-by-tick path would reach it); None otherwise. Lets a chunk at
        constant excitation cost one step instead of one per tick."""
        lim = self.limits
        if self._state != DriverState.ACTIVE:
            return t if (self.A == 0.0 and self.A_sp == 0.0) else None
        if not (self.A == self.A_sp == self.cmd_A and self.f == self.cmd_f) or self.sync_phase >= 0.0 \
                or self.burst_time > 0.0:
            return None
        if self.A > lim.continuous_amplitude or (frequency_taken_at_once(self.A, self.A_sp) and self.f != self.cmd_f):
            return None
        if lim.watchdog_timeout > 0.0 and self.t_command is not None:
            due = lim.watchdog_timeout - 1e-12
            k = math.ceil((self.t_command + due) / lim.tick)
            while k * lim.tick - self.t_command < due:
                k += 1
            while (k - 1) * lim.tick - self.t_command >= due:
                k -= 1
            trip = k * lim.tick
            if trip <= self.t + 1e-9 * lim.tick:
                return None  # trips now: take the tick path
            return min(t, trip)
        return t

    def _hold(self, t1: float) -> Piece:
        lim = self.limits
        t0, dt = self.t, t1 - self.t
        if lim.boost_time > 0.0:
            refill = lim.boost_time / (lim.boost_window - lim.boost_time)
            self.boost_budget = min(lim.boost_time, self.boost_budget + refill * dt)
            if self._boost_blocked and self.boost_budget >= lim.boost_time:
                self._boost_blocked = False
        phase0 = self.phase
        self.phase = advance_phase(self.phase, self.f, self.f, dt)
        self.t = t1
        return Piece(t0, t1, self.A, self.f, self.A, self.f, phase0)

    def _tick(self, t1: float) -> Piece:
        lim = self.limits
        t0, dt = self.t, t1 - self.t
        if (self._state == DriverState.ACTIVE and lim.watchdog_timeout > 0.0 and self.t_command is not None
                and t0 - self.t_command >= lim.watchdog_timeout - 1e-12):
            self.fault(f"watchdog: no valid command for {lim.watchdog_timeout:g} s")
        A0, f0 = self.A, self.f
        if self._state == DriverState.ACTIVE:
            if frequency_taken_at_once(A0, self.A_sp):
                f0 = self.f = self.cmd_f
            target = self.cmd_A
            if self.sync_phase >= 0.0:
                # the phase reaches start_phase within this tick: start now (at most a tick early)
                if (self.sync_phase - self.phase) % TWO_PI <= TWO_PI * f0 * dt or self.A_sp == target:
                    self.sync_phase = -1.0
                    self.burst_start = t0
                else:
                    target = self.A_sp    # hold
            if self.burst_time > 0.0 and self.burst_start is not None and \
                    t0 - self.burst_start >= self.burst_time - 1e-12:
                self.cmd_A = target = 0.0   # the burst is over
                self.burst_time = 0.0
            if target > lim.continuous_amplitude:
                need = dt + (max(self.A_sp, target) - lim.continuous_amplitude) / lim.amplitude_slew \
                    + self.response_time
                if self.boost_budget < need:
                    self._boost_blocked = True
                if self._boost_blocked:
                    target = lim.continuous_amplitude
            sp0 = self.A_sp
            self.A_sp = _move_toward(sp0, target, self.rate_A * dt)
            f1 = _move_toward(f0, self.cmd_f, self.rate_f * dt)
            piece = self._output(Piece(t0, t1, sp0, f0, self.A_sp, f1))
        else:
            self.A_sp = _move_toward(self.A_sp, 0.0, self.rate_A * dt)
            piece = Piece(t0, t1, A0, f0, self.A_sp, f0)
        self.A, self.f, self.t = piece.amplitude1, piece.frequency1, t1
        above = _time_above(piece.amplitude0, piece.amplitude1, lim.continuous_amplitude, dt)
        if lim.boost_time > 0.0:
            refill = lim.boost_time / (lim.boost_window - lim.boost_time)
            self.boost_budget = min(lim.boost_time, max(0.0, self.boost_budget - above + refill * (dt - above)))
            if self._boost_blocked and self.boost_budget >= lim.boost_time:
                self._boost_blocked = False
        else:
            self._boost_blocked = True
        phase0 = self.phase
        self.phase = advance_phase(self.phase, f0, piece.frequency1, dt)
        return Piece(t0, t1, piece.amplitude0, f0, piece.amplitude1, piece.frequency1, phase0)

    # --- hooks ---------------------------------------------------------------------------
    def _on_configure(self) -> str:
        """Acquire resources (open the amplifier, load calibration). "" = SUCCESS -> inactive;
        an error string = FAILURE -> stays unconfigured."""
        return ""

    def _on_activate(self) -> str:
        """Enable the output stage at zero amplitude. "" = SUCCESS -> active; error -> inactive."""
        return ""

    def _on_deactivate(self) -> None:
        """Called when leaving active; the amplitude then ramps to zero (bypassing _output)."""

    def _on_cleanup(self) -> None:
        """Release what _on_configure acquired."""

    def _output(self, setpoint: Piece) -> Piece:
        """What the coil carries over the tick, given the setpoint piece (active only)."""
        return setpoint

    # --- status --------------------------------------------------------------------------
    def status(self) -> DriverStatus:
        lim = self.limits
        active = self._state == DriverState.ACTIVE
        target_A = self.cmd_A if active else 0.0
        if active and self._boost_blocked:
            target_A = min(target_A, lim.continuous_amplitude)
        return DriverStatus(
            state=self._state, driver=self.name, applied_amplitude=self.A, applied_frequency=self.f,
            target_amplitude=target_A, target_frequency=self.cmd_f,
            command_age=-1.0 if self.t_command is None else self.t - self.t_command,
            continuous_amplitude_limit=lim.continuous_amplitude, peak_amplitude_limit=lim.peak_amplitude,
            boost_budget=self.boost_budget, frequency_min=lim.frequency_min, frequency_max=lim.frequency_max,
            commands_accepted=self.accepted, commands_refused=self.refused,
            last_refusal=self.last_refusal, fault_reason=self.fault_reason)


def _merge(pieces: list[Piece]) -> list[Piece]:
    """Join consecutive pieces that continue the same straight line in A and f, so the
    integrator is called once per change of slope rather than once per tick."""
    out: list[Piece] = []
    for p in pieces:
        if out:
            q = out[-1]
            if q.amplitude1 == p.amplitude0 and q.frequency1 == p.frequency0 and \
                    _same_slope(q.amplitude0, q.amplitude1, q.t1 - q.t0, p.amplitude0, p.amplitude1, p.t1 - p.t0) and \
                    _same_slope(q.frequency0, q.frequency1, q.t1 - q.t0, p.frequency0, p.frequency1, p.t1 - p.t0):
                out[-1] = Piece(q.t0, p.t1, q.amplitude0, q.frequency0, p.amplitude1, p.frequency1, q.phase0)
                continue
        out.append(p)
    return out


def _same_slope(a0: float, a1: float, dta: float, b0: float, b1: float, dtb: float) -> bool:
    if a0 == a1 and b0 == b1:
        return True
    if dta <= 0 or dtb <= 0:
        return False
    sa, sb = (a1 - a0) / dta, (b1 - b0) / dtb
    return abs(sa - sb) <= 1e-9 * max(abs(sa), abs(sb))
