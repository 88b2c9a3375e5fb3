"""ROS domain ids held by lock files: one place for the rule that keeps runs on one machine apart.

A run (a pytest session, a demo) takes a ROS_DOMAIN_ID in 1..100 that no other live run holds:
an exclusive `flock` on $TMPDIR/capsule-ros-domains/<id>.lock, kept for the run's lifetime
(the kernel releases it when the process dies, however it dies). tests/conftest.py and
`./capsule demo` and `replay-controller --over-ros` (through `run_domain`) call `allocate_domain_id`.
"""
from __future__ import annotations

import fcntl
import os
import sys
import tempfile
from pathlib import Path
from typing import IO

DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / "capsule-ros-domains"
DOMAIN_RANGE = range(1, 101)


def allocate_domain_id(exclude: set[int] | None = None) -> tuple[int, IO[str]]:
    """A domain id no other live run holds, and the open lock file that holds it (keep it
    open: closing it releases the domain). RuntimeError if every id is taken."""
    DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
    n = len(DOMAIN_RANGE)
    first = os.getpid() % n  # spread concurrent runs, then probe upward
    for k in range(n):
        domain = DOMAIN_RANGE[(first + k) % n]
        if exclude and domain in exclude:
            continue
        lock = open(DOMAIN_LOCK_DIR / f"{domain}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        return domain, lock
    raise RuntimeError(f"every ROS domain id in {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1} is held "
                       f"by another run (locks in {DOMAIN_LOCK_DIR})")


def run_domain(given: int | None, who: str) -> tuple[int | None, IO[str] | None]:
    """The ROS domain of one run: `given` (the user's --domain-id; no lock), else one no other
    live run holds, with its lock (keep it open while the run lasts). (None, None) when every id
    is held, after saying so on stderr as `who: ...`."""
    if given is not None:
        return given, None
    try:
        return allocate_domain_id()
    except RuntimeError as exc:
        print(f"{who}: {exc}", file=sys.stderr)
        return None, None
