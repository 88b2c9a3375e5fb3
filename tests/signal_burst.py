"""Runs a node's executable (argv[1:], as `ros2 run` starts it) with one fault injected: once
armed by SIGUSR2, the next threading.Event.set sends this process a SIGTERM while it holds the
Event's lock. That is where one SIGTERM of a burst lands when it comes while the previous one
is being handled: a child with PR_SET_PDEATHSIG gets a burst when its supervisor is SIGKILLed
(the kernel sends the signal again each time it hands the orphan from a dying thread of the
parent to the next). Used by tests/test_signal_burst.py."""
import os
import runpy
import signal
import sys
import threading

armed: list[int] = []


def _arm(signum, frame) -> None:
    armed.append(signum)
    print("signal_burst: armed", flush=True)


def _set(self) -> None:   # threading.Event.set, with the injection inside its lock
    with self._cond:
        self._flag = True
        if armed:
            armed.clear()
            print("signal_burst: a second SIGTERM, inside Event.set", flush=True)
            os.kill(os.getpid(), signal.SIGTERM)   # delivered before kill() returns
        self._cond.notify_all()


signal.signal(signal.SIGUSR2, _arm)
threading.Event.set = _set
sys.argv = sys.argv[1:]
runpy.run_path(sys.argv[0], run_name="__main__")
