"""Bring-up helpers: start the recorder first, start producers only once it listens.

Discovery must have matched a subscriber before a publisher's first message, or that message
never reaches it. The recorder prints `READY ...` once it has a subscription on every
requested topic; a producer then waits until each of its publishers counts the recorder
among its subscriptions (`wait_for_subscribers`), and before exiting, until everything it
published is acknowledged (`Publisher.wait_for_all_acked`).
"""
from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Iterable

from .msgdefs import REPO_ROOT


def wait_for_subscribers(publishers: Iterable, count: int = 1,
                         timeout: float = 10.0) -> list[str]:
    """Wait until every publisher has at least `count` subscriptions, at most `timeout` s.
    Returns the topics still short of that (empty: all matched)."""
    pubs = list(publishers)
    end = time.monotonic() + timeout
    while True:
        short = [p.topic_name for p in pubs if p.get_subscription_count() < count]
        if not short or time.monotonic() >= end:
            return short
        time.sleep(0.005)


def start_recorder(topics: list[str], output: str | Path, *extra: str,
                   timeout: float = 30.0, **popen) -> subprocess.Popen:
    """Start `./capsule record` (TOPIC:TYPE entries subscribe before publishers exist) and
    return once it printed READY. The caller stops it with SIGINT (file closed cleanly)."""
    argv = [sys.executable, str(REPO_ROOT / "tools" / "capsule_cli.py"), "record",
            "-o", str(output), *extra, *topics]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, **popen)
    end = time.monotonic() + timeout
    assert proc.stdout is not None
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.startswith("READY"):
            return proc
        if not line and proc.poll() is not None:
            break
    proc.kill()
    proc.wait()
    raise RuntimeError(f"recorder did not become ready within {timeout} s: {argv}")
