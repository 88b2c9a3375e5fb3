"""`serial_coil`: a template for real hardware, a current amplifier / waveform generator on a
serial line (pyserial), with a force calibration and the measured current reported as the
applied excitation. `./capsule amplifier-sim` is a simulated amplifier on a pseudo-terminal
that speaks the same protocol (capsule_coil/amplifier_sim.py).

Line protocol (ASCII, one request per line ending in "\\n", exactly one reply line each; numbers
in decimal, SI: A, Hz, rad, s):

    ID?                      -> ID <model> <version>           identify (checked on configure)
    EN 1 | EN 0              -> OK EN 1 | OK EN 0               output enable (activate / deactivate)
    SET <t> <I> <f> <phase>  -> M <t> <I_meas> <f> <phase>      setpoint at host time t: current
                                                                amplitude I, frequency f and the
                                                                waveform's phase at t; reply: the
                                                                measured current amplitude at t
    MEAS? <t>                -> M <t> <I_meas> <f> <phase>      measure only (heartbeat)
    anything wrong           -> ERR <text>

The host owns the phase: every SET carries the driver's continuous phase, so the generator
never restarts it (a frequency change keeps the force continuous). t is the driver's clock;
the amplifier uses it to timestamp (the simulated one integrates its current lag on it). The
setpoint is linear between consecutive SETs, as the driver's pieces are.

Calibration: force amplitude A [N] = newton_per_amp [N/A] * current amplitude [A], from the
YAML file `coil.serial_coil.calibration` (keys `newton_per_amp`, optional `max_current` [A], the
amplifier's rating: configure fails if the peak limit would need more), else from
`coil.serial_coil.newton_per_amp`.

What is reported: the measured current through the calibration, for every tick that went
through the output stage; a measurement within `coil.serial_coil.current_tolerance` of the setpoint counts
as the setpoint. While the setpoint stays where the current has settled, ticks send nothing
(the amplifier holds its setpoint) and `MEAS?` polls every `coil.serial_coil.poll_period` of driver time;
a poll that finds the current off the setpoint makes the next tick set and measure again. So
the line carries a request per tick only while A or f moves (a 40 ms ramp: 40 requests).
(A poll that finds the current off sends the setpoint again at once; what was reported for the
ticks before it is not revised.) The conformance suite allows
that tolerance (`amplitude_tolerance`) on its amplitude checks.

A lost device is a fault, never a hang: each reply is awaited at most `coil.serial_coil.reply_timeout`
(wall time); a reply that is garbled, stale (another t) or missing is retried; after
`coil.serial_coil.retries` failures in a row, or at once if the port errors (device unplugged, amplifier
process gone), the driver calls `fault(...)` naming the port, stops talking to it and ramps its
reported amplitude to zero within `coil.fault_ramp_time` (the amplifier's own watchdog drops
its output when the host goes quiet).
"""
from __future__ import annotations

import math
import termios
import time
from pathlib import Path
from typing import Any

from ..contract import CoilDriverBase, CoilLimits, DriverState, Piece, advance_phase


class DeviceLost(Exception):
    """No valid reply after the retries, or the port failed."""


class SerialCoil(CoilDriverBase):
    """A coil behind a serial current amplifier; see the module docstring for the protocol."""

    name = "serial_coil"
    PARAMETERS = {
        "baud": (115200.0, 50.0, 4e6, "baud", "serial line speed"),
        "newton_per_amp": (0.1, 1e-6, 1e3, "N/A", "force amplitude per ampere of coil current "
                           "(when coil.serial_coil.calibration is empty)"),
        "reply_timeout": (0.1, 1e-3, 10.0, "s", "wall time to wait for one reply"),
        "retries": (5.0, 1.0, 100.0, "", "missing or garbled replies in a row before the device counts as lost"),
        "response_time": (0.02, 0.0, 10.0, "s", "how far the measured current may lag the setpoint"),
        "current_tolerance": (0.0025, 0.0, 10.0, "A", "a measurement this close to the setpoint counts as on it"),
        "poll_period": (0.02, 1e-3, 10.0, "s", "poll the amplifier at least this often (driver clock)"),
    }
    # Text settings: name -> (default, meaning). See registry.driver_settings.
    STRING_PARAMETERS = {
        "port": ("", "serial device of the amplifier, e.g. /dev/ttyUSB0 (the simulated amplifier prints its pty)"),
        "calibration": ("", "YAML file with newton_per_amp [N/A] and optional max_current [A]; "
                            "empty: coil.serial_coil.newton_per_amp"),
    }

    def __init__(self, limits: CoilLimits | None = None, port: str = "", calibration: str = "",
                 baud: float = 115200.0, newton_per_amp: float = 0.1, reply_timeout: float = 0.1,
                 retries: float = 5.0, response_time: float = 0.02, current_tolerance: float = 0.0025,
                 poll_period: float = 0.02) -> None:
        self.port, self.calibration = str(port), str(calibration)
        self.baud, self.newton_per_amp = int(baud), float(newton_per_amp)
        self.reply_timeout, self.retries = float(reply_timeout), int(retries)
        self.response_time = float(response_time)
        self.current_tolerance, self.poll_period = float(current_tolerance), float(poll_period)
        self.amplitude_tolerance = self.current_tolerance * self.newton_per_amp
        self.max_current = math.inf
        self._ser: Any = None
        self._last_io = -math.inf
        self._settled_on: tuple[float, float] | None = None   # (I, f) last set and measured on it
        # line statistics: requests sent (incl. retries), garbled/stale replies, missing replies
        self.requests = self.garbled = self.missing = 0
        super().__init__(limits)

    # --- lifecycle hooks -----------------------------------------------------------------
    def _on_configure(self) -> str:
        err = self._load_calibration()
        if err:
            return err
        need = self.limits.peak_amplitude / self.newton_per_amp
        if need > self.max_current:
            return (f"coil.peak_amplitude {self.limits.peak_amplitude:g} N needs {need:g} A, above the "
                    f"amplifier's max_current {self.max_current:g} A ({self.calibration})")
        if not self.port:
            return "coil.serial_coil.port is empty: set it to the amplifier's serial device"
        import serial  # pyserial; imported here so the other drivers do not need it
        try:
            # pyserial 3.5 raises 'Write timeout' when its timeout has expired by the time
            # os.write returns, even with every byte written: a host preempted for longer than
            # the timeout (a loaded machine) faulted a healthy device. A line is queued in the
            # kernel at once, so a write that takes the whole exchange's budget (retries x
            # reply_timeout, the bound of a lost device) is a stuck port, and only that.
            self._ser = serial.Serial(self.port, baudrate=self.baud, timeout=self.reply_timeout,
                                      write_timeout=self.retries * self.reply_timeout)
            self._ser.reset_input_buffer()
            self._exchange("ID?", lambda w: w[0] == "ID" and len(w) >= 2)
        except (DeviceLost, OSError, ValueError, serial.SerialException) as exc:
            self._close()
            return f"amplifier on {self.port}: {exc}"
        return ""

    def _load_calibration(self) -> str:
        if not self.calibration:
            return ""
        import yaml
        try:
            data = yaml.safe_load(Path(self.calibration).read_text())
        except (OSError, yaml.YAMLError) as exc:
            return f"coil.serial_coil.calibration {self.calibration}: {exc}"
        if not isinstance(data, dict) or "newton_per_amp" not in data:
            return f"coil.serial_coil.calibration {self.calibration}: needs a mapping with newton_per_amp [N/A]"
        unknown = sorted(set(data) - {"newton_per_amp", "max_current"})
        if unknown:
            return f"coil.serial_coil.calibration {self.calibration}: unknown key {unknown[0]!r} (newton_per_amp, max_current)"
        for key in ("newton_per_amp", "max_current"):
            v = data.get(key, math.inf if key == "max_current" else None)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 or math.isnan(v):
                return f"coil.serial_coil.calibration {self.calibration}: {key} = {v!r}: allowed (0, inf)"
        self.newton_per_amp, self.max_current = float(data["newton_per_amp"]), float(data.get("max_current", math.inf))
        self.amplitude_tolerance = self.current_tolerance * self.newton_per_amp
        return ""

    def _on_activate(self) -> str:
        self._settled_on = None
        try:
            self._exchange("EN 1", lambda w: w == ["OK", "EN", "1"])
        except DeviceLost as exc:
            return str(exc)
        return ""

    def _on_deactivate(self) -> None:
        # cannot fail the transition: a lost device is closed, and the next activate says so
        try:
            self._exchange("EN 0", lambda w: w == ["OK", "EN", "0"])
        except DeviceLost:
            self._close()

    def _on_cleanup(self) -> None:
        self._close()

    def _close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except OSError:
                pass
        self._ser = None

    # --- output stage --------------------------------------------------------------------
    def _output(self, sp: Piece) -> Piece:
        phase1 = advance_phase(self.phase, sp.frequency0, sp.frequency1, sp.t1 - sp.t0)
        held = Piece(sp.t0, sp.t1, self.A, sp.frequency0, self.A, sp.frequency1)
        if self._ser is None:
            self.fault(f"serial: {self.port or 'no port'} not open")
            return held
        amps = sp.amplitude1 / self.newton_per_amp
        if sp.amplitude0 == sp.amplitude1 == self.A and sp.frequency0 == sp.frequency1 and \
                self._settled_on == (amps, sp.frequency1):
            return held   # nothing changes and the current is on it: the amplifier holds (update() polls)
        try:
            i = self._set(sp.t1, amps, sp.frequency1, phase1)
        except DeviceLost as exc:
            self._lost(str(exc))
            return held
        settled = abs(i - amps) <= self.current_tolerance
        self._settled_on = (amps, sp.frequency1) if settled else None
        a1 = sp.amplitude1 if settled else i * self.newton_per_amp
        return Piece(sp.t0, sp.t1, self.A, sp.frequency0, a1, sp.frequency1)

    def update(self, t: float) -> list[Piece]:
        pieces = super().update(t)
        if self._ser is not None and self.state != DriverState.UNCONFIGURED and \
                self.t - self._last_io >= self.poll_period:
            try:
                w = self._exchange(f"MEAS? {self.t:.9f}", self._reply_at(self.t))
                self._last_io = self.t
                if self._settled_on is not None and abs(float(w[2]) - self._settled_on[0]) > self.current_tolerance:
                    # off its setpoint (e.g. the amplifier's own watchdog cut it after a stall of
                    # this process): set it again now, and measure again at the next tick
                    self._settled_on = None
                    self._set(self.t, self.A_sp / self.newton_per_amp, self.f, self.phase)
            except DeviceLost as exc:
                self._lost(str(exc))
        return pieces

    def fault(self, reason: str) -> None:
        """Contract fault; the amplifier is disabled at once (its current decays with its own
        lag) while the reported amplitude follows the contract's ramp to zero."""
        was = self.state
        self._settled_on = None
        super().fault(reason)
        if self._ser is not None and was != self.state:
            try:
                self._exchange("EN 0", lambda w: w == ["OK", "EN", "0"])
            except DeviceLost:
                self._close()

    def _lost(self, reason: str) -> None:
        self._close()   # stop talking to it: every further request would cost a timeout
        self.fault(reason)

    # --- the line ------------------------------------------------------------------------
    def _set(self, t: float, amps: float, f: float, phase: float) -> float:
        w = self._exchange(f"SET {t:.9f} {amps:.9f} {f:.9f} {phase:.9f}", self._reply_at(t, f, phase))
        self._last_io = t
        return float(w[2])

    @staticmethod
    def _reply_at(t: float, f: float | None = None, phase: float | None = None):
        """A check of an `M` reply: it answers the request for time t (not a stale one) and
        echoes the f and phase sent (a line cut inside the phase parses but does not match)."""
        def ok(w: list[str]) -> bool | None:
            if len(w) != 5 or w[0] != "M":
                return False
            try:
                tr, i, fr, ph = (float(x) for x in w[1:])
            except ValueError:
                return False
            if abs(tr - t) > 1e-6:
                return None    # a well-formed answer to an earlier request (it came late): not ours
            if not (math.isfinite(i) and i >= 0.0):
                return False
            return (f is None or abs(fr - f) <= 1e-6) and (phase is None or abs(ph - phase) <= 1e-6)
        return ok

    def _exchange(self, request: str, valid) -> list[str]:
        """Send request, return the words of its valid reply; DeviceLost after `retries`
        failures in a row or at once on a port error. Bounded: at most retries x reply_timeout."""
        import serial
        ser = self._ser
        if ser is None:
            raise DeviceLost(f"serial: {self.port} not open")
        line = (request + "\n").encode("ascii")
        try:
            ser.reset_input_buffer()   # late answers to earlier requests
            for _ in range(self.retries):
                ser.write(line)
                ser.flush()
                self.requests += 1
                deadline = time.monotonic() + self.reply_timeout
                while True:
                    # past the deadline, still one short read: a reply that arrived in time
                    # while this process was not running (preempted) is in the buffer, and
                    # counting it missing would blame the device for the host's load
                    ser.timeout = max(deadline - time.monotonic(), 1e-3)
                    raw = ser.read_until(b"\n")
                    if not raw.endswith(b"\n"):
                        self.missing += 1
                        break
                    words = raw.decode("ascii", "replace").split()
                    verdict = valid(words) if words else False
                    if verdict:
                        return words   # (a late answer to an earlier try of this request is one too)
                    if verdict is None:
                        continue       # stale: read on
                    self.garbled += 1
                    break   # garbled: ask again at once rather than wait out the timeout
        except (OSError, serial.SerialException, termios.error) as exc:   # termios: tcflush on a dead pty
            raise DeviceLost(f"serial: {self.port}: {exc}") from None
        raise DeviceLost(f"serial: no valid reply from {self.port} to {request.split()[0]} "
                         f"after {self.retries} tries of {self.reply_timeout:g} s")
