"""BagWriter cost per message with and without log-time reordering (the recorder's heap), no
ROS: the same messages (two topics, 144 B, 40 kHz of log time) written both ways in one run;
prints us/message and the ratio. The DDS side is bench/recorder.py (--record-arg=--reorder-window=0
for arrival order).

    .venv/bin/python bench/writer_order.py [--n 200000]
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path


def run(n: int, reorder: bool, tmp: Path) -> float:
    from capsule_bag.writer import BagWriter

    data = bytes(144)
    w = BagWriter(tmp / f"b{int(reorder)}", reorder=reorder)
    for t in ("/a", "/b"):
        w.add_topic(t, "capsule_msgs/msg/CapsuleState")
    t0 = time.perf_counter()
    lt = 1_000_000_000
    for i in range(n):
        # the two topics interleaved out of order by up to 10 ms, as a take loop leaves them
        w.write("/a" if i % 2 else "/b", lt + i * 25_000 + (10_000_000 if i % 400 < 200 else 0), data)
        if reorder and i % 500 == 499:
            w.release(lt + i * 25_000 - 50_000_000)
    w.close()
    assert reorder is False or w.out_of_order == 0
    return (time.perf_counter() - t0) / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=200_000)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-writer-"))
    try:
        off = min(run(a.n, False, tmp / "x1"), run(a.n, False, tmp / "x2"))
        on = min(run(a.n, True, tmp / "y1"), run(a.n, True, tmp / "y2"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"arrival order: {off * 1e6:.2f} us/msg ({1 / off:.0f} msg/s); log-time order: "
          f"{on * 1e6:.2f} us/msg ({1 / on:.0f} msg/s); ratio ordered/arrival {on / off:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
