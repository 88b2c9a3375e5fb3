"""Stop signals handled off the signal's interruption: `on_signals(handler)` runs
`handler(signum)` on a thread of its own, in the order the signals came, once per signal.

Why: Python runs a signal handler in the main thread between two bytecodes of whatever that
thread was doing, including the handler itself. A handler that takes a lock (threading.Event.set
takes the Event's Lock, which is not reentrant) deadlocks if the signal lands while the main
thread holds that lock: inside the same handler, when a second signal comes while the first is
handled, or inside that Event's own wait(). A burst of signals is what a child with
PR_SET_PDEATHSIG gets when its supervisor is SIGKILLed: the kernel sends the signal again each
time it hands the orphan from a dying thread of the parent to the next (measured: a Python child
counting its SIGTERMs got up to 11 from one SIGKILL of a parent with 20 threads; a demo has
28-30 threads). A demo's controller was found so (py-spy), still alive 60 s after its demo was
SIGKILLed: its main thread in nested handlers, the innermost waiting for the lock of the Event
its caller was setting (tests/test_faults.py::test_sigkilled_demo_leaves_no_child).

The handler installed here only puts the signal number on a queue.SimpleQueue (whose put is
reentrant: it may interrupt itself); a daemon thread takes them off and calls `handler`, where
taking locks is safe.
"""
from __future__ import annotations

import queue
import signal
import sys
import threading
from typing import Callable, Iterable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def on_signals(handler: Callable[[int], None], signals: Iterable[int] = STOP_SIGNALS) -> None:
    """Call `handler(signum)` for each of `signals` that arrives, from a thread of its own."""
    pending: queue.SimpleQueue[int] = queue.SimpleQueue()

    def relay() -> None:
        while True:
            signum = pending.get()
            try:
                handler(signum)
            except Exception as exc:  # noqa: BLE001 - the next signal must still be handled
                print(f"signal {signum}: handler failed: {exc!r}", file=sys.stderr, flush=True)

    threading.Thread(target=relay, name="signals", daemon=True).start()
    for sig in signals:
        signal.signal(sig, lambda signum, _frame: pending.put(signum))
