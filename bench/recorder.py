"""How fast `./capsule record` writes with zero loss: per-sample CapsuleState vs batched
CapsuleStateBatch, same machine, same run.

A producer process publishes N messages as fast as RELIABLE + KEEP_ALL lets it (so the
recorder's pace, by back-pressure, is what is measured), waits until all are acknowledged; the
recorder (a separate process, as in a real run) is then stopped and its bag checked: every
sequence number present, no gap. Throughput is the message count over the wall time the
recorder spent taking them (first take to last). Prints messages/s, samples/s, MB/s and the batched/per-sample ratio.

    python bench/recorder.py [--n-state 20000] [--n-batch 2000] [--batch 100]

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


def produce(kind: str, n: int, batch: int) -> None:
    """Publish n pre-serialized messages as fast as possible (sequence fields patched)."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from capsule_msgs.msg import CapsuleState, CapsuleStateBatch

    sys.path.insert(0, str(REPO / "capsule_bag"))
    from capsule_bag.bringup import wait_for_subscribers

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


def run_case(kind: str, n: int, batch: int, tmp: Path) -> dict:
    sys.path.insert(0, str(REPO / "capsule_bag"))
    from capsule_bag.info import bag_info
    from capsule_bag.reader import BagReader

    topic = {"state": "/bench/state:capsule_msgs/msg/CapsuleState",
             "batch": "/bench/state_batch:capsule_msgs/msg/CapsuleStateBatch"}[kind]
    out = tmp / kind
    rec = subprocess.Popen([sys.executable, str(CLI), "record", "-o", str(out), topic],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    try:
        line = rec.stdout.readline()
        if not line.startswith("READY"):
            raise RuntimeError(f"recorder not ready: {line!r} {rec.stderr.read()}")
        prod = subprocess.run([sys.executable, __file__, "--produce", kind, "--n", str(n),
                               "--batch", str(batch)], capture_output=True, text=True,
                              timeout=300)
        if prod.returncode != 0:
            raise RuntimeError(f"producer failed: {prod.stdout}{prod.stderr}")
    finally:
        os.killpg(rec.pid, signal.SIGINT)
        _, err = rec.communicate(timeout=60)
    m = re.search(r"taken in ([0-9.]+) s", err)
    if not m:
        raise RuntimeError(f"recorder summary missing: {err}")
    took = float(m.group(1))
    times, size = [], 0
    for m in BagReader(out).messages():
        times.append(m.log_time)
        size += len(m.data)
    seq = bag_info(out).seq
    s = next(iter(seq.values()))
    # Throughput = what the recorder took and wrote per second of its own wall time (the
    # receive stamps would flatter it: DDS queues ahead of a slow taker).
    span = took
    return {"kind": kind, "sent": n, "recorded": len(times), "gaps": len(s["gaps"]),
            "complete": len(times) == n and not s["gaps"] and s["last"].get(
                "seq", s["last"].get("batch_seq")) == n - 1,
            "msg_s": (len(times) - 1) / span, "mb_s": size / span / 1e6,
            "samples_s": (len(times) - 1) / span * (batch if kind == "batch" else 1),
            "msg_bytes": size // max(1, len(times)), "producer": prod.stdout.strip()}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n-state", type=int, default=20000)
    p.add_argument("--n-batch", type=int, default=2000)
    p.add_argument("--batch", type=int, default=100, help="samples per batch message")
    p.add_argument("--produce", choices=["state", "batch"], help=argparse.SUPPRESS)
    p.add_argument("--n", type=int, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.produce:
        produce(a.produce, a.n, a.batch)
        return 0
    print(f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} "
          f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as d:
        res = [run_case("state", a.n_state, 1, Path(d)),
               run_case("batch", a.n_batch, a.batch, Path(d))]
    for r in res:
        print(f"{r['kind']:>6}: {r['recorded']}/{r['sent']} messages "
              f"({'zero loss' if r['complete'] else 'LOSS/GAPS: %d gaps' % r['gaps']}), "
              f"{r['msg_s']:9.0f} msg/s, {r['samples_s']:10.0f} samples/s, "
              f"{r['mb_s']:6.2f} MB/s, {r['msg_bytes']} B/msg  [{r['producer']}]")
    st, bt = res
    print(f"ratio batched/per-sample: {bt['samples_s'] / st['samples_s']:.1f}x samples/s, "
          f"{bt['mb_s'] / st['mb_s']:.1f}x MB/s, {bt['msg_s'] / st['msg_s']:.2f}x msg/s")
    return 0 if all(r["complete"] for r in res) else 1


if __name__ == "__main__":
    sys.exit(main())
