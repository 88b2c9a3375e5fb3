"""Replay timing: how closely `./capsule play` reproduces a recording's relative timing.

A synthetic producer's run (capsule_bag.synthetic, 1.5 s, decimated, --realtime) is recorded;
the bag is played back and recorded again; the two files' log times (common offset and the
median removed) are compared message by message. Both recordings stamp at the recorder's
receive time, so the figure holds the player's lateness and two recorders' receive jitter.
The test suite checks what replay must keep exactly (the same messages, per topic the same
bytes in the same order, tests/test_bag_ros.py); the timing is measured here, not asserted
there (a wall-clock figure of a 2-core machine).

    .venv/bin/python bench/replay_timing.py [--runs 3] [--no-realtime]

Prints, per run, p50 / p99 / max of |deviation| in ms and the share within 1 ms.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CLI = str(REPO / "tools" / "capsule_cli.py")


def _start(args: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], env=env, cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _record(out: Path, topics: list[str], extra: list[str], env: dict) -> subprocess.Popen:
    rec = _start([CLI, "record", "-o", str(out), *extra, *topics], env)
    for line in rec.stdout:   # READY once it is subscribed to every topic
        if line.startswith("READY "):
            return rec
    raise SystemExit(f"recorder did not start: rc {rec.wait()}")


def _stop(rec: subprocess.Popen) -> None:
    os.killpg(rec.pid, signal.SIGINT)
    rec.communicate(timeout=60)
    if rec.returncode != 0:
        raise SystemExit(f"recorder exited {rec.returncode}")


def _log_times(bag: Path) -> dict[str, np.ndarray]:
    """Log times per topic, in order: message k of a topic is paired with message k of the
    same topic in the other bag (two bags may interleave topics differently)."""
    from capsule_bag.reader import BagReader
    out: dict[str, list[int]] = {}
    for m in BagReader(bag).messages_by_time():
        out.setdefault(m.topic, []).append(m.log_time)
    return {t: np.array(v, dtype=np.int64) for t, v in out.items()}


def run_once(tmp: Path, realtime: list[str], env: dict) -> np.ndarray:
    from capsule_bag import synthetic
    topics = list(synthetic.TOPICS)
    for name, cmd in (("orig", ["-m", "capsule_bag.synthetic", "--duration", "1.5", "--decimate", "50"]),
                      ("again", [CLI, "play", str(tmp / "orig"), "--wait-for-subscribers", "30"])):
        rec = _record(tmp / name, topics, realtime, env)
        try:
            proc = _start([*cmd, *realtime], env)
            if proc.wait(timeout=120) != 0:
                raise SystemExit(f"{cmd[1]} failed: {proc.stdout.read()}")
        finally:
            _stop(rec)
    ta, tb = _log_times(tmp / "orig"), _log_times(tmp / "again")
    if {t: len(v) for t, v in ta.items()} != {t: len(v) for t, v in tb.items()}:
        raise SystemExit(f"replay lost messages: {[(t, len(v)) for t, v in ta.items()]} recorded, "
                         f"{[(t, len(v)) for t, v in tb.items()]} re-recorded")
    a0, b0 = min(v[0] for v in ta.values()), min(v[0] for v in tb.values())
    d = np.concatenate([(tb[t] - b0) - (ta[t] - a0) for t in ta])
    return np.abs(d - np.median(d)) / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--no-realtime", action="store_true", help="without SCHED_FIFO (--realtime)")
    a = ap.parse_args()
    from capsule_bringup.domains import allocate_domain_id
    domain, _lock = allocate_domain_id()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    realtime = [] if a.no_realtime else ["--realtime"]
    for i in range(a.runs):
        with tempfile.TemporaryDirectory() as tmp:
            d = run_once(Path(tmp), realtime, env)
        print(f"run {i + 1}: {len(d)} messages, |deviation| p50 {np.percentile(d, 50):.3f} ms, "
              f"p99 {np.percentile(d, 99):.3f} ms, max {d.max():.3f} ms, "
              f"within 1 ms {100 * np.mean(d < 1.0):.1f} %", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
