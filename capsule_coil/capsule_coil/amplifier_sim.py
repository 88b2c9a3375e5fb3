"""A simulated current amplifier on a pseudo-terminal: the far end of the `serial_coil` line
protocol (capsule_coil/drivers/serial.py), for tests and for trying the driver without hardware.

    ./capsule amplifier-sim [--seed 1] [--tau 0.002] [--noise 0.0005] [--lag 0.0002]
                            [--jitter 0.0003] [--garble 0.005] [--drop 0.005]
    PORT /dev/pts/7            <- first line: give it to the driver as coil.serial_coil.port

What it models (all seeded, so a run is repeatable):
- the coil current amplitude follows the setpoint with a first-order lag `tau` [s], on the
  host's clock (each `SET` carries the host time t; the setpoint is linear between SETs), so
  the measured current lags the setpoint exactly as an RL coil behind a current loop would;
- each reported measurement carries Gaussian noise of `noise` [A] (the state does not);
- each reply is sent after `lag` + uniform(0, `jitter`) seconds of wall time;
- a reply is garbled (characters replaced or the line cut) with probability `garble`, or
  never sent with probability `drop`;
- its own watchdog: no request for `watchdog` s of wall time -> setpoint 0 (the host is gone);
- a host time earlier than the last one restarts its clock (a new host session).

Exit: 0 on SIGINT/SIGTERM; 2 on a bad option.
"""
from __future__ import annotations

import argparse
import math
import os
import random
import select
import signal
import sys
import time
import tty

from capsule_graph import exits

from .conformance.cli import OneLineParser

MODEL = "capsule-amp-sim 1"


class Amplifier:
    """The amplifier's state and its answer to one request line (no I/O: testable alone)."""

    def __init__(self, tau: float, noise: float, rng: random.Random) -> None:
        self.tau, self.noise, self.rng = tau, noise, rng
        self.enabled = False
        self.t = 0.0          # host time of the last SET/MEAS
        self.sp = 0.0         # setpoint amplitude [A] at self.t
        self.current = 0.0    # coil current amplitude [A] at self.t
        self.f = 0.0
        self.phase = 0.0

    def _advance(self, t: float, sp1: float) -> None:
        """Current at t for a setpoint linear from self.sp (at self.t) to sp1 (at t):
        tau y' = s - y exactly (as drivers/rl.py)."""
        dt = t - self.t
        if dt <= 0.0:
            pass   # the same time again (a retried request): nothing has moved
        elif self.tau <= 0.0:
            self.current = sp1
        else:
            k = (sp1 - self.sp) / dt
            e = math.exp(-dt / self.tau)
            self.current = max(0.0, sp1 - k * self.tau + (self.current - self.sp + k * self.tau) * e)
        self.t, self.sp = t, sp1

    def _measure(self) -> str:
        i = max(0.0, self.current + (self.rng.gauss(0.0, self.noise) if self.noise > 0 and self.current > 0 else 0.0))
        return f"M {self.t:.9f} {i:.9f} {self.f:.9f} {self.phase:.9f}"

    def cut(self) -> None:
        """Watchdog: the host is gone; the setpoint drops to zero."""
        self.sp = 0.0

    def answer(self, line: str) -> str:
        words = line.split()
        try:
            if words == ["ID?"]:
                return f"ID {MODEL}"
            if len(words) == 2 and words[0] == "EN" and words[1] in ("0", "1"):
                self.enabled = words[1] == "1"
                if not self.enabled:
                    self.sp = 0.0
                return f"OK EN {words[1]}"
            if len(words) == 5 and words[0] == "SET":
                t, amps, hz, phase = (float(w) for w in words[1:])
                if not all(math.isfinite(v) for v in (t, amps, hz, phase)) or amps < 0 or hz < 0:
                    return f"ERR bad value in {line.strip()!r}"
                if t < self.t:
                    self.t = t   # an earlier host time: a new host session restarts the clock
                self._advance(t, amps if self.enabled else 0.0)
                self.f, self.phase = hz, phase
                return self._measure()
            if len(words) == 2 and words[0] == "MEAS?":
                t = float(words[1])
                if not math.isfinite(t):
                    return f"ERR bad time {words[1]!r}"
                self.t = min(self.t, t)
                self._advance(t, self.sp)
                return self._measure()
        except ValueError:
            pass
        return f"ERR unknown request {line.strip()!r}"


def _garble(reply: str, rng: random.Random) -> str:
    if rng.random() < 0.5:
        return reply[: rng.randrange(1, max(2, len(reply)))]   # the line cut short
    chars = list(reply)
    for _ in range(rng.randint(1, 3)):
        chars[rng.randrange(len(chars))] = rng.choice("#?~x\x00")
    return "".join(chars)


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = OneLineParser(prog="capsule amplifier-sim", description=__doc__.split("\n\n")[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--tau", type=float, default=0.002, help="current lag time constant [s] (host clock)")
    p.add_argument("--noise", type=float, default=0.0005, help="measurement noise, std [A]")
    p.add_argument("--lag", type=float, default=0.0002, help="reply delay [s] (wall)")
    p.add_argument("--jitter", type=float, default=0.0003, help="extra uniform reply delay [s] (wall)")
    p.add_argument("--garble", type=float, default=0.005, help="probability of a garbled reply")
    p.add_argument("--drop", type=float, default=0.005, help="probability of no reply")
    p.add_argument("--watchdog", type=float, default=0.5, help="setpoint to 0 after this long without a request [s] (wall)")
    args = p.parse_args(argv)
    for name in ("tau", "noise", "lag", "jitter", "watchdog"):
        v = getattr(args, name)
        if not math.isfinite(v) or v < 0:
            p.error(f"--{name} = {v}: allowed [0, inf)")
    for name in ("garble", "drop"):
        v = getattr(args, name)
        if not 0.0 <= v <= 1.0:
            p.error(f"--{name} = {v}: allowed [0, 1]")
    return args


def serve(args: argparse.Namespace) -> int:
    rng = random.Random(args.seed)
    amp = Amplifier(args.tau, args.noise, random.Random(args.seed + 1))
    master, slave = os.openpty()
    tty.setraw(slave)
    # Keep our own slave fd open: otherwise, between a driver's close and its next open, reads
    # on the master fail with EIO.
    print(f"PORT {os.ttyname(slave)}", flush=True)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    buf = b""
    last = time.monotonic()
    while not stop:
        try:
            ready, _, _ = select.select([master], [], [], 0.05)
        except InterruptedError:
            continue
        if not ready:
            # silence is judged only when nothing waits to be read: a simulator that was not
            # running (starved of CPU) while a request arrived must not take its own absence for
            # the host's (a real amplifier is never starved)
            if args.watchdog > 0 and time.monotonic() - last > args.watchdog:
                amp.cut()
            continue
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        buf += data
        while b"\n" in buf:
            raw, buf = buf.split(b"\n", 1)
            last = time.monotonic()
            reply = amp.answer(raw.decode("ascii", "replace"))
            u = rng.random()
            if u < args.drop:
                continue
            if u < args.drop + args.garble:
                reply = _garble(reply, rng)
            delay = args.lag + rng.uniform(0.0, args.jitter)
            if delay > 0:
                time.sleep(delay)
            os.write(master, (reply + "\n").encode("ascii", "replace"))
    os.close(master)
    os.close(slave)
    return exits.OK


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "amplifier-sim":
        argv = argv[1:]
    try:
        args = parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return serve(args)


if __name__ == "__main__":
    sys.exit(main())
