"""Does a part that leaves the graph near the end of its liveliness lease make another part look
frozen? (The false "record froze ... lapsed (model time 2.000 s)" at the end of a demo.)

Two MANUAL_BY_TOPIC writers with the suite's lease (capsule_graph.qos.LIVELINESS) in one process,
`/leaving/alive` and `/staying/alive`, fresh each round; `/staying` asserts every
liveliness.ALIVE_PERIOD throughout, `/leaving` stops asserting and its writer is destroyed
LEASE + offset after its last assertion (offsets swept around 0: removed just before or just after
its lease runs out). A watcher in another process hears both:

  --watcher shared   one node in one participant subscribes to both (the demo's watcher until
                     this bench: the one rclpy context of capsule_bringup.liveness before it)
  --watcher watch    capsule_bringup.liveness.LivenessWatch as the demo runs it

Counted per round: `/staying` said not alive (false: it never stopped asserting), `/leaving`
said not alive before it left (its lease ran out first: true) or gone while alive.

    .venv/bin/python bench/liveliness_crosstalk.py --watcher shared --rounds 30
    .venv/bin/python bench/liveliness_crosstalk.py --watcher watch --rounds 30 --busy 2

Takes its ROS domain through the demo's lock (capsule_bringup.domains). Not a test: counts, no
verdict; tests/test_liveliness.py holds the demo's watcher to no false verdict.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import threading
import time

OFFSETS_MS = (-60, -40, -20, -15, -10, -5, -2, 0, 2, 5, 10, 20)


def writer(rounds: int) -> None:
    import rclpy
    from std_msgs.msg import Empty

    from capsule_graph.liveliness import ALIVE_PERIOD
    from capsule_graph.qos import LIVELINESS, LIVELINESS_LEASE
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("capsule_bench_writers")
    time.sleep(2.0)
    for k in range(rounds):
        off = OFFSETS_MS[k % len(OFFSETS_MS)] / 1e3
        leaving = node.create_publisher(Empty, "/leaving/alive", LIVELINESS)
        staying = node.create_publisher(Empty, "/staying/alive", LIVELINESS)
        stop = threading.Event()

        def beat(pub=staying, stop=stop) -> None:
            while not stop.wait(ALIVE_PERIOD):
                pub.assert_liveliness()
        t = threading.Thread(target=beat, daemon=True)
        t.start()
        for _ in range(10):
            leaving.assert_liveliness()
            time.sleep(ALIVE_PERIOD)
        leaving.assert_liveliness()
        last = time.monotonic()
        print(f"ROUND {k} offset {off * 1e3:+.0f} ms", flush=True)
        time.sleep(max(0.0, last + LIVELINESS_LEASE + off - time.monotonic()))
        node.destroy_publisher(leaving)
        time.sleep(1.5)
        stop.set()
        t.join()
        node.destroy_publisher(staying)
        time.sleep(0.3)
    print("DONE", flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()


def watcher(kind: str, domain: int) -> None:
    t0 = time.monotonic()

    def say(text: str) -> None:
        print(f"{time.monotonic() - t0:9.3f} {text}", flush=True)
    if kind == "watch":
        from capsule_bringup.liveness import LivenessWatch
        w = LivenessWatch(domain, {"leaving": "/leaving", "staying": "/staying"},
                          lambda name, why: say(f"LOST {name}"), say)
        try:
            threading.Event().wait()
        finally:
            w.close()
    import rclpy
    from rclpy.event_handler import SubscriptionEventCallbacks
    from std_msgs.msg import Empty

    from capsule_graph.qos import LIVELINESS
    rclpy.init(domain_id=domain, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("capsule_bench_watcher")
    for name in ("leaving", "staying"):
        def changed(info, name=name) -> None:
            say(f"{name}: liveliness changed: alive {info.alive_count} ({info.alive_count_change:+d}), "
                f"not alive {info.not_alive_count} ({info.not_alive_count_change:+d})")
        node.create_subscription(Empty, f"/{name}/alive", lambda _m: None, LIVELINESS,
                                 event_callbacks=SubscriptionEventCallbacks(liveliness=changed))
    rclpy.spin(node)


def tally(lines: list[str]) -> tuple[list[tuple[int, str]], dict[str, int]]:
    rounds: list[tuple[int, str]] = []
    counts = {"staying said not alive": 0, "leaving lapsed first": 0, "leaving gone alive": 0}
    cur: tuple[int, list[str]] | None = None

    def close(c) -> None:
        if c is None:
            return
        off, ev = c
        false = any(e.startswith("staying:") and re.search(r"not alive \d+ \(\+[1-9]", e) for e in ev)
        lapsed = any(e.startswith("leaving:") and re.search(r"not alive \d+ \(\+[1-9]", e) for e in ev)
        counts["staying said not alive"] += false
        counts["leaving lapsed first" if lapsed else "leaving gone alive"] += 1
        rounds.append((off, ("STAYING SAID NOT ALIVE; " if false else "")
                       + ("leaving lapsed first" if lapsed else "leaving gone alive")))
    for ln in lines:
        m = re.match(r"ROUND \d+ offset ([+-]?\d+) ms", ln)
        if m:
            close(cur)
            cur = (int(m.group(1)), [])
        elif cur is not None and "liveliness changed" in ln:
            cur[1].append(ln.split(None, 1)[1].strip())
    close(cur)
    return rounds, counts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--watcher", choices=("shared", "watch"), default="watch")
    ap.add_argument("--rounds", type=int, default=24)
    ap.add_argument("--busy", type=int, default=0, help="busy loops beside the run (killed by pid at the end)")
    ap.add_argument("--role", choices=("writer", "watcher"), help=argparse.SUPPRESS)
    ap.add_argument("--domain", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.role == "writer":
        writer(a.rounds)
        return 0
    if a.role == "watcher":
        watcher(a.watcher, a.domain)
        return 0
    from capsule_bringup.domains import allocate_domain_id
    domain, lock = allocate_domain_id()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    me = [sys.executable, os.path.abspath(__file__), "--watcher", a.watcher, "--rounds", str(a.rounds)]
    try:
        w = subprocess.Popen([*me, "--role", "watcher", "--domain", str(domain)], env=env,
                             stdout=subprocess.PIPE, text=True)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(w.stdout), daemon=True)
        reader.start()
        time.sleep(2.0)
        p = subprocess.Popen([*me, "--role", "writer"], env=env, stdout=subprocess.PIPE, text=True)
        for ln in p.stdout:
            lines.append(ln)
        p.wait()
        time.sleep(1.0)
        w.terminate()
        w.wait(10)
        reader.join(5)
    finally:
        for b in busy:
            b.kill()
            b.wait()
        lock.close()
    rounds, counts = tally(lines)   # in arrival order
    for off, what in rounds:
        print(f"offset {off:+4d} ms: {what}")
    print(f"watcher {a.watcher}, {len(rounds)} rounds, domain {domain}: "
          + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
