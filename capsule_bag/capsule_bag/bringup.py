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
                         timeout: float = 10.0, stop=None, settle: float = 0.2) -> list[str]:
    """Wait until every publisher has at least `count` subscriptions, at most `timeout` s
    (or until the `stop` threading.Event is set). Returns the topics still short of that
    (empty: all matched). Once matched, waits `settle` s more: the publisher's side of
    discovery may finish before the subscriber's, and a subscriber drops samples from a
    writer it does not know yet.

    Every producer of the suite (simulator, controller, driver node, player) calls this with
    its publishers before its first message when told that a run is recorded
    (`--required-subscribers N`), so that the recorder's file starts at sequence number 0."""
    pubs = list(publishers)
    end = time.monotonic() + timeout
    while True:
        short = [p.topic_name for p in pubs if p.get_subscription_count() < count]
        if not short:
            if settle > 0:
                time.sleep(settle)
            return short
        if time.monotonic() >= end or (stop is not None and stop.is_set()):
            return short
        time.sleep(0.005)


RECORDER_NODE = "capsule_recorder"    # the recorder's default node name (`record --node-name`)


def wait_for_recorder(node, publishers: Iterable, recorder: str = RECORDER_NODE,
                      timeout: float = 30.0, stop=None, settle: float = 0.2) -> list[str]:
    """Wait until the node named `recorder` subscribes to every one of `publishers` and is
    matched to it, at most `timeout` s (or until `stop`, a threading.Event, is set). Returns
    the topics still short (empty: the recorder gets everything from the first message).

    A subscription count alone cannot say that the recorder is among the subscribers (the
    controller and the simulator subscribe to each other's topics too): here the recorder
    must be in the graph's list of the topic's subscriptions, and the publisher matched to
    at least as many subscriptions as that list holds. Used by every producer of the suite
    when a run is recorded (controller `--wait-for-recorder`, simulator `wait_for_recorder`,
    player `--wait-for-recorder`); a driver node does the same with its publishers."""
    pubs = list(publishers)
    end = time.monotonic() + timeout

    def short_of() -> list[str]:
        out = []
        for p in pubs:
            infos = node.get_subscriptions_info_by_topic(p.topic_name)
            if not any(i.node_name == recorder for i in infos) or \
                    p.get_subscription_count() < len(infos):
                out.append(p.topic_name)
        return out

    while True:
        short = short_of()
        if not short:
            if settle > 0:
                time.sleep(settle)
            return short
        if time.monotonic() >= end or (stop is not None and stop.is_set()):
            return short
        time.sleep(0.01)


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
