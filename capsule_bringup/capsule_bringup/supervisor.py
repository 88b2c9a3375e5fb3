"""A bring-up as a supervisor: child processes in start order, noticed the moment any of them
ends, stopped in order (producers first, the recorder last, so the bag closes whole).

- Each child runs in a session (process group) of its own, so a signal reaches whatever it
  spawned, and gets PR_SET_PDEATHSIG: if the supervisor dies, even by SIGKILL, the kernel sends
  the child SIGTERM (a node's clean stop), so no child outlives its bring-up.
- A thread per child reads its output (kept in memory, optionally echoed) and a thread per child
  waits for its exit; `wait_event` returns the first child that ended (or a signal, or the
  deadline), with when and how (`describe_exit`).
- SIGINT and SIGTERM to the supervisor do not kill it: `install_signals` turns them into an
  event the bring-up's loop sees, so it stops the children in order and reports.

A child found frozen (`mark_frozen`, from liveness.py) ends the run too; it is killed first
(SIGKILL: a stopped process takes no other signal), so that nobody waits on it. Children with
`role="recorder"` are stopped last; all others in reverse start order before them.
Children with `role="observer"` (the live view) may end without ending the run: `ended` does not
return them, `observers_ended` does, so the bring-up can say so and go on.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Sequence

from capsule_graph.log import parse_summary

PR_SET_PDEATHSIG = 1


def _pdeathsig_sigterm() -> None:
    """preexec_fn: the kernel sends this child SIGTERM when its parent dies."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    except Exception:  # noqa: BLE001 - not Linux: the process group stop still applies
        pass


def _say(line: str) -> None:
    """One line on stderr in one write: print() writes the line and its newline apart, and the
    lines of two threads (a child's echo, the supervisor's steps) ran into one another."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def describe_exit(rc: int | None) -> str:
    if rc is None:
        return "still running"
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exited with code {rc}"


class Child:
    """One supervised process: its output lines, its exit code and the monotonic time of its exit."""

    def __init__(self, sup: "Supervisor", name: str, argv: Sequence[str], role: str,
                 env: dict[str, str], cwd: str | None, echo: bool) -> None:
        self.sup, self.name, self.role, self.argv = sup, name, role, list(argv)
        self.lines: list[str] = []
        self.cond = threading.Condition()
        self.echo = echo
        self.t_start = time.monotonic()
        self.t_exit: float | None = None
        self.stopping = False  # set when the supervisor asked it to stop
        self.unasked = False   # it ended without being asked to
        self.t_summary: float | None = None   # when it printed its closing `SUMMARY {json}` line
        self.p = subprocess.Popen(self.argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  start_new_session=True, env=env, cwd=cwd, bufsize=1,
                                  preexec_fn=_pdeathsig_sigterm)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        threading.Thread(target=self._reap, daemon=True).start()

    @property
    def pid(self) -> int:
        return self.p.pid

    @property
    def returncode(self) -> int | None:
        return self.p.returncode if self.t_exit is not None else None

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            line = line.rstrip("\n")
            with self.cond:
                self.lines.append(line)
                self.cond.notify_all()
            if self.t_summary is None and parse_summary(line) is not None:
                self.t_summary = time.monotonic()
                self.sup._notify()
            if self.echo:
                _say(f"[{self.name}] {line}")
        with self.cond:
            self.cond.notify_all()

    def _reap(self) -> None:
        self.p.wait()
        self.unasked = not self.stopping   # ended on its own (stop() may be called on it later)
        self.t_exit = time.monotonic()
        with self.cond:
            self.cond.notify_all()
        self.sup._notify()

    def wait_for(self, text: str, timeout: float, since: int = 0) -> str | None:
        """The first output line (from line index `since` on) containing `text`; None if the
        child exits, the supervisor is interrupted, another child ends, or `timeout` passes first."""
        end = time.monotonic() + timeout
        i = since
        with self.cond:
            while True:
                while i < len(self.lines):
                    if text in self.lines[i]:
                        return self.lines[i]
                    i += 1
                if self.t_exit is not None or time.monotonic() >= end or self.sup.ended() is not None \
                        or self.sup.interrupted is not None or self.sup.frozen:
                    return None
                self.cond.wait(0.1)

    def tail(self, n: int = 15) -> str:
        self._reader.join(1.0)
        return "\n".join(self.lines[-n:])

    def exit_text(self) -> str:
        when = f" {self.t_exit - self.sup.t0:.1f} s after the start" if self.t_exit is not None else ""
        return f"{self.name} (pid {self.pid}) {describe_exit(self.returncode)}{when}"

    @property
    def done(self) -> bool:
        """It has exited, or said its closing SUMMARY line: it publishes nothing more, what is
        left is its process's exit (about 1 s for a node process here, most of it after
        Python's atexit: not worth waiting for before the next step of a stop)."""
        return self.t_exit is not None or self.t_summary is not None

    def send(self, sig: signal.Signals) -> None:
        """`sig` to its process group (nothing if it has exited)."""
        self.stopping = True
        if self.p.poll() is not None:
            return
        try:
            os.killpg(self.p.pid, sig)
        except ProcessLookupError:
            return
        self.sup.log(f"{self.name}: {sig.name}")

    def stop(self, sigint_timeout: float = 10.0, kill: bool = False) -> int:
        """SIGINT to its process group, then SIGTERM, then SIGKILL (`kill`: SIGKILL at once, for
        a frozen child, which would take no other signal); returns the exit code."""
        self.stopping = True
        steps = (signal.SIGKILL,) if kill else (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
        t0 = time.monotonic()
        for k, sig in enumerate(steps):
            if self.p.poll() is not None:
                break
            self.send(sig)
            try:
                self.p.wait(sigint_timeout if k == 0 and not kill else 3.0)
            except subprocess.TimeoutExpired:
                continue
        return self.reap(t0)

    def reap(self, t0: float | None = None, timeout: float = 5.0) -> int:
        """Its exit code, once it has exited (SIGKILL after `timeout`: it was told to stop and
        said it was done, but did not exit); whatever it left in its group goes with it."""
        try:
            rc = self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            self.send(signal.SIGKILL)
            rc = self.p.wait()
        if t0 is not None:
            self.sup.log(f"{self.name}: {describe_exit(rc)}, {time.monotonic() - t0:.2f} s after its stop began")
        try:  # anything the child left in its group goes with it
            os.killpg(self.p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        return rc


class Supervisor:
    def __init__(self, env: dict[str, str] | None = None, cwd: str | None = None, echo: bool = False) -> None:
        self.env = dict(os.environ if env is None else env, PYTHONUNBUFFERED="1")
        self.cwd, self.echo = cwd, echo
        self.children: list[Child] = []
        self.t0 = time.monotonic()
        self.interrupted: int | None = None  # the signal number that asked the run to end
        self.frozen: list[tuple[str, str]] = []   # (child name, why): alive by pid, not by what it does
        # (child name, why): a lapse after the run's stop had begun (an interruption, a child's end,
        # the duration): not the run's cause, which came first (see mark_frozen)
        self.lapsed: list[tuple[str, str]] = []
        self.stop_began = False
        self._cond = threading.Condition()
        self._expected: set[str] = set()

    def log(self, text: str) -> None:
        """A step of the supervisor's own (a freeze found, a stop signal sent, a child's exit),
        echoed with the children's output and stamped with the time since the bring-up began
        (bench/freeze_exit.py reads them)."""
        if self.echo:
            _say(f"[supervisor] {time.monotonic() - self.t0:.3f} s: {text}")

    def start(self, name: str, argv: Sequence[str], role: str = "producer") -> Child:
        c = Child(self, name, argv, role, self.env, self.cwd, self.echo)
        self.children.append(c)
        return c

    def expect_exit(self, name: str) -> None:
        """That child ending is the normal end of the run, not a failure (e.g. a simulator
        that runs a fixed duration)."""
        self._expected.add(name)

    def _notify(self) -> None:
        with self._cond:
            self._cond.notify_all()

    def install_signals(self) -> None:
        def on_signal(signum, _frame) -> None:
            if self.interrupted is None:
                self.interrupted = signum
            self._notify()
            for c in self.children:
                with c.cond:
                    c.cond.notify_all()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)

    def ended(self) -> Child | None:
        """The first child (by exit time) that ended without being asked to."""
        done = [c for c in self.children if c.t_exit is not None and not c.stopping and c.role != "observer"]
        return min(done, key=lambda c: c.t_exit) if done else None  # type: ignore[arg-type,return-value]

    def mark_frozen(self, name: str, why: str) -> None:
        """A running child stopped showing it is alive (its liveliness lapsed: SIGSTOP, a stuck
        loop): the run ends as failed, that child first. Ignored for a child that has ended or
        is being stopped (its liveliness may lapse on the way out)."""
        c = next((c for c in self.children if c.name == name), None)
        if c is None or c.stopping or c.t_exit is not None:
            return
        if self.interrupted is not None or self.stop_began:
            # the stop came first and is the run's cause (a SIGTERMed demo is "interrupted by
            # SIGTERM", exit 143): the lapse is said and judged after it, and the part is stopped
            # in the stop's order, not killed out of it; a part really frozen then fails its
            # stop (SIGKILL, a bag that needs recovering), which the judgement says too
            with self._cond:
                self.lapsed.append((name, why))
            self.log(f"{name}: liveliness lapsed after the stop began ({why})")
            return
        with self._cond:
            self.frozen.append((name, why))
            self._cond.notify_all()
        self.log(f"{name}: frozen ({why})")
        for ch in self.children:
            with ch.cond:
                ch.cond.notify_all()

    def observers_ended(self) -> list[Child]:
        """Observers that ended without being asked to, by exit time."""
        return sorted((c for c in self.children if c.role == "observer" and c.t_exit is not None and c.unasked),
                      key=lambda c: c.t_exit)  # type: ignore[arg-type,return-value]

    def wait_event(self, timeout: float) -> Child | None:
        """Block until a child ends on its own, the supervisor is signalled, or `timeout`
        (seconds) passes. Returns the child that ended (None otherwise)."""
        end = time.monotonic() + timeout
        with self._cond:
            while True:
                c = self.ended()
                if c is not None or self.interrupted is not None or self.frozen:
                    return c
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))

    def unexpected(self, c: Child | None) -> bool:
        return c is not None and (c.name not in self._expected or c.returncode != 0)

    def stop_all(self) -> dict[str, int]:
        """Stop every child still running: producers in reverse start order, then recorders.
        Returns each child's exit code.

        After a freeze (the run has failed; issue 23: the demo exits within 5 s of the stop),
        the frozen part is SIGKILLed first, the other producers get SIGINT all at once and each
        is done when it exits or says its SUMMARY, SIGTERM after FREEZE_GRACE (their drains wait
        for the killed part's acknowledgements, which never come, until a second signal:
        capsule_graph.handshake.wait_acked), then the recorder gets SIGTERM (stop now: take what
        has arrived and close the bag; its final fetch of parameters would wait on the killed
        part), and every process is reaped at the end."""
        self.stop_began = True
        frozen = {n for n, _ in self.frozen}
        if not frozen:
            order = [c for c in reversed(self.children) if c.role != "recorder"] + \
                    [c for c in self.children if c.role == "recorder"]
            return {c.name: c.stop(sigint_timeout=10.0) for c in order}
        t0 = time.monotonic()
        running = [c for c in self.children if c.p.poll() is None]
        for c in self.children:
            if c.name in frozen:
                c.send(signal.SIGKILL)
        producers = [c for c in self.children if c.name not in frozen and c.role != "recorder"]
        for sig, wait in ((signal.SIGINT, self.FREEZE_GRACE), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            for c in producers:
                if not c.done:
                    c.send(sig)
            self._wait_until(lambda: all(c.done for c in producers), wait)
        recorders = [c for c in self.children if c.role == "recorder" and c.name not in frozen]
        for sig, wait in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            for c in recorders:
                if c.t_exit is None:
                    c.send(sig)
            self._wait_until(lambda: all(c.t_exit is not None for c in recorders), wait)
        return {c.name: c.reap(t0 if c in running else None) for c in self.children}

    FREEZE_GRACE = 0.5   # [s] from SIGINT to SIGTERM for the live producers after a freeze

    def _wait_until(self, cond, timeout: float) -> None:
        end = time.monotonic() + timeout
        with self._cond:
            while not cond() and time.monotonic() < end:
                self._cond.wait(min(0.05, max(0.0, end - time.monotonic())))

    def pgids(self) -> list[int]:
        return [c.pid for c in self.children]
