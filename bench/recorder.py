"""How fast `./capsule record` writes with zero loss: per-sample CapsuleState vs batched
CapsuleStateBatch, same machine, same run.

A producer process publishes pre-serialized messages paced at a given rate (RELIABLE,
KEEP_ALL), waits until all are acknowledged; the recorder (a separate process, as in a real
run) is then stopped and its bag checked: every sequence number present, no gap. A rate is
sustained if, in addition, the recorder took the messages as fast as they came (its first-to-
last take span no longer than the producer's publishing span): beyond that a queue builds up
in the middleware, and taking from a long queue gets slower and slower. Rates go up a ladder
until one is not sustained; prints the highest sustained messages/s, samples/s and MB/s for
per-sample and for batched state, and the batched/per-sample ratio. About 90 s.

    python bench/recorder.py [--seconds 2] [--batch 100]

Keep discovery on loopback (the venv's Python sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST);
pick a ROS_DOMAIN_ID of your own.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CLI = REPO / "tools" / "capsule_cli.py"


def produce(kind: str, n: int, batch: int, rate: float = 0.0) -> None:
    """Publish n pre-serialized messages as fast as possible (sequence fields patched)."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from capsule_msgs.msg import CapsuleState, CapsuleStateBatch

    sys.path.insert(0, str(REPO / "capsule_bag"))
    from capsule_graph.handshake import wait_for_subscribers

    rclpy.init()
    node = rclpy.create_node("bench_producer")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE)
    if kind == "state":
        msg = CapsuleState()
        msg.header.frame_id = "intestine"      # seq lands after the header, 8-aligned
        topic, cls = "/bench/state", CapsuleState
    else:
        msg = CapsuleStateBatch()
        msg.header.frame_id = "intestine"
        for f in ("t", "x_m", "v_m", "x_c", "v_c", "x_r", "v_r", "f_e", "f_i", "f_b", "f_f",
                  "amplitude", "frequency", "phase"):
            setattr(msg, f, [0.001 * i for i in range(batch)])
        msg.mode = [0] * batch
        msg.fold_contact = [False] * batch
        topic, cls = "/bench/state_batch", CapsuleStateBatch
    template = bytearray(serialize_message(msg))
    off = 4 + 8 + 4 + len(msg.header.frame_id) + 1
    off += (-(off - 4)) % 8
    pub = node.create_publisher(cls, topic, qos)
    if wait_for_subscribers([pub], 1, 30):
        print("no subscriber", flush=True)
        sys.exit(3)
    from rclpy._rclpy_pybind11 import RCLError
    retries = 0
    t0 = time.perf_counter()
    for i in range(n):
        if rate:
            delay = t0 + i / rate - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        if kind == "state":
            struct.pack_into("<Q", template, off, i)
        else:
            struct.pack_into("<QQ", template, off, i, i * batch)
        data = bytes(template)
        while True:
            try:
                pub.publish(data)
                break
            except RCLError:      # KEEP_ALL history full for max_blocking_time: back-pressure
                retries += 1
    t1 = time.perf_counter()
    ok = pub.wait_for_all_acked(Duration(seconds=120))
    print(f"PRODUCED {n} in {t1 - t0:.3f} s acked={ok} bytes={len(template)} "
          f"blocked-retries={retries}", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def run_case(kind: str, rate: float, seconds: float, batch: int, tmp: Path) -> dict:
    """One rung: the producer paced at `rate` msg/s for `seconds`; did the recorder keep up?"""
    sys.path.insert(0, str(REPO / "capsule_bag"))
    from capsule_bag.info import bag_info
    from capsule_bag.reader import BagReader

    topic = {"state": "/bench/state:capsule_msgs/msg/CapsuleState",
             "batch": "/bench/state_batch:capsule_msgs/msg/CapsuleStateBatch"}[kind]
    n = max(2, int(rate * seconds))
    out = tmp / f"{kind}_{int(rate)}"
    rec = subprocess.Popen([sys.executable, str(CLI), "record", "-o", str(out), *RECORD_ARGS, topic],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    try:
        line = rec.stdout.readline()
        if not line.startswith("READY"):
            raise RuntimeError(f"recorder not ready: {line!r} {rec.stderr.read()}")
        prod = subprocess.run([sys.executable, __file__, "--produce", kind, "--n", str(n),
                               "--batch", str(batch), "--rate", str(rate)],
                              capture_output=True, text=True, timeout=300)
        if prod.returncode != 0:
            raise RuntimeError(f"producer failed: {prod.stdout}{prod.stderr}")
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        _, err = rec.communicate(timeout=60)
    m = re.search(r"taken in ([0-9.]+) s", err)
    took = float(m.group(1)) if m else 0.0
    pm = re.search(r"PRODUCED \d+ in ([0-9.]+) s", prod.stdout)
    published = float(pm.group(1))
    size = sum(len(x.data) for x in BagReader(out).messages())
    s = next(iter(bag_info(out).seq.values()))
    last = s["last"].get("seq", s["last"].get("batch_seq"))
    complete = s["count"] == n and not s["gaps"] and last == n - 1
    return {"kind": kind, "rate": rate, "sent": n, "recorded": s["count"], "complete": complete,
            # kept up: it took the messages as fast as they came (no growing backlog)
            "kept_up": complete and took <= published * 1.05 + 0.05,
            "producer_ok": published <= seconds * 1.05 + 0.05,
            "msg_s": (n - 1) / max(took, published), "mb_s": size / max(took, published) / 1e6,
            "samples": batch if kind == "batch" else 1, "msg_bytes": size // max(1, n)}


def ladder(kind: str, rates: list[float], seconds: float, batch: int, tmp: Path) -> dict | None:
    """Highest rung the recorder sustains with zero loss (stops at the first it does not)."""
    best = None
    for rate in rates:
        r = run_case(kind, rate, seconds, batch, tmp)
        verdict = ("kept up, zero loss" if r["kept_up"] else
                   "zero loss, fell behind" if r["complete"] else "LOSS")
        if not r["producer_ok"]:
            verdict += " (producer could not publish that fast)"
        print(f"  {kind:>5} @ {rate:7.0f} msg/s: {r['recorded']}/{r['sent']}, {verdict}",
              flush=True)
        if not r["kept_up"] or not r["producer_ok"]:
            break
        best = r
    return best


RECORD_ARGS: list[str] = []


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=2.0, help="length of each rung")
    p.add_argument("--batch", type=int, default=100, help="samples per batch message")
    p.add_argument("--state-rates", type=float, nargs="+",
                   default=[2000, 5000, 8000, 12000, 16000, 20000])
    p.add_argument("--batch-rates", type=float, nargs="+",
                   default=[200, 500, 1000, 2000, 4000, 8000, 12000])
    p.add_argument("--produce", choices=["state", "batch"], help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, help=argparse.SUPPRESS)
    p.add_argument("--rate", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--record-arg", action="append", default=[], metavar="ARG",
                   help="pass ARG to the recorder, e.g. --record-arg=--reorder-window=0 (arrival order)")
    a = p.parse_args()
    RECORD_ARGS[:] = a.record_arg
    if a.produce:
        produce(a.produce, a.n, a.batch, a.rate)
        return 0
    load = os.getloadavg()[0]
    print(f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
          f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')} "
          f"cores={os.cpu_count()} loadavg={load:.1f}")
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as d:
        st = ladder("state", a.state_rates, a.seconds, 1, Path(d))
        bt = ladder("batch", a.batch_rates, a.seconds, a.batch, Path(d))
    if st is None or bt is None:
        print("no rung sustained")
        return 1
    for r in (st, bt):
        print(f"{r['kind']:>6}: sustained {r['msg_s']:8.0f} msg/s = "
              f"{r['msg_s'] * r['samples']:9.0f} samples/s, {r['mb_s']:6.2f} MB/s "
              f"({r['msg_bytes']} B/msg), zero loss")
    print(f"ratio batched/per-sample: {bt['msg_s'] * bt['samples'] / st['msg_s']:.1f}x "
          f"samples/s, {bt['mb_s'] / st['mb_s']:.1f}x MB/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
