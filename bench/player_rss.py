"""Player memory: peak RSS of `./capsule play` while it replays a bag of at least 1 GB, against
the same bag's size and (baseline, --before COMMIT) the player of an earlier commit.

The bag: /capsule/state_batch messages of 1000 samples each whose values are random (zstd
cannot shrink them, so the file is as big on disk as its messages), log times spread over
`--span` seconds. Each player runs with no subscriber at `--rate` (the memory bound does not
depend on the rate; it only shortens the run). Prints one line per player and the ratios.

    .venv/bin/python bench/player_rss.py                       # 1 GB, current player
    .venv/bin/python bench/player_rss.py --before 14ab21c      # and the whole-bag player
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI = REPO / "tools" / "capsule_cli.py"


def make_bag(path: Path, size: float, span: float) -> tuple[int, int]:
    import numpy as np
    from capsule_msgs.msg import CapsuleStateBatch
    from rclpy.serialization import serialize_message

    from capsule_bag.writer import BagWriter

    rng = np.random.default_rng(11)
    n = 1000
    fields = [f for f in CapsuleStateBatch.get_fields_and_field_types()
              if CapsuleStateBatch.get_fields_and_field_types()[f].startswith("sequence<double")]
    msg = CapsuleStateBatch()
    msg.dt = 1e-4
    per = len(serialize_message(msg)) + 8 * n * len(fields)
    count = int(size / per) + 1
    t0 = 1_700_000_000_000_000_000
    with BagWriter(path) as w:
        w.add_topic("/capsule/state_batch", "capsule_msgs/msg/CapsuleStateBatch")
        for i in range(count):
            for f in fields:
                setattr(msg, f, rng.random(n))
            msg.batch_seq, msg.first_seq = i, i * n
            lt = t0 + int(span * 1e9 * i / count)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(lt - t0, 1_000_000_000)
            w.write("/capsule/state_batch", lt, serialize_message(msg))
    return count, sum(f.stat().st_size for f in path.glob("*.mcap"))


def peak_rss(argv: list[str], env: dict | None = None) -> tuple[int, int, float, str]:
    """Run argv; (peak RSS [bytes] sampled every 20 ms and VmHWM, exit code, wall s, stderr tail)."""
    t = time.perf_counter()
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                         env=env, cwd=str(REPO))
    peak = hwm = 0
    while p.poll() is None:
        try:
            for line in Path(f"/proc/{p.pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    peak = max(peak, int(line.split()[1]) * 1024)
                elif line.startswith("VmHWM:"):
                    hwm = max(hwm, int(line.split()[1]) * 1024)
        except OSError:
            pass
        time.sleep(0.02)
    err = p.stderr.read() if p.stderr else ""
    return max(peak, hwm), p.returncode, time.perf_counter() - t, err.strip().splitlines()[-1:]


def before_tree(commit: str, tmp: Path) -> Path:
    """capsule_bag as it is now, but with player.py of `commit`, importable from tmp."""
    pkg = tmp / "before" / "capsule_bag"
    shutil.copytree(REPO / "capsule_bag" / "capsule_bag", pkg)
    old = subprocess.run(["git", "-C", str(REPO), "show", f"{commit}:capsule_bag/capsule_bag/player.py"],
                         capture_output=True, text=True, check=True).stdout
    (pkg / "player.py").write_text(old)
    return tmp / "before"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=float, default=1.05e9, help="bag size to reach [bytes]")
    ap.add_argument("--span", type=float, default=100.0, help="log time the bag spans [s]")
    ap.add_argument("--rate", type=float, default=10.0, help="playback rate")
    ap.add_argument("--queue", type=int, nargs="+", default=[1000], help="read-ahead queue sizes")
    ap.add_argument("--before", metavar="COMMIT", help="also run the player of COMMIT (baseline)")
    ap.add_argument("--bag", help="use this bag (made if missing) instead of a temporary one")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-player-"))
    try:
        bag = Path(a.bag) if a.bag else tmp / "big"
        if not bag.exists():
            t = time.perf_counter()
            count, size = make_bag(bag, a.size, a.span)
            print(f"bag {bag}: {count} messages, {size / 1e9:.3f} GB on disk "
                  f"(written in {time.perf_counter() - t:.0f} s)", flush=True)
        size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
        print(f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} cores={os.cpu_count()} "
              f"loadavg={os.getloadavg()[0]:.1f}; play --rate {a.rate:g} --wait-for-subscribers 0",
              flush=True)
        base = [sys.executable, str(CLI), "play", str(bag), "--rate", f"{a.rate:g}",
                "--wait-for-subscribers", "0"]
        results = {}
        for qn in a.queue:
            rss, rc, wall, tail = peak_rss([*base, "--read-ahead-queue-size", str(qn)])
            results[f"streaming, read-ahead {qn}"] = rss
            print(f"  streaming player, read-ahead {qn:>6}: peak RSS {rss / 1e6:7.1f} MB "
                  f"({rss / size:.3f} x the bag), exit {rc}, {wall:.0f} s  {tail}", flush=True)
        if a.before:
            env = dict(os.environ, PYTHONPATH=str(before_tree(a.before, tmp)) + os.pathsep
                       + os.environ.get("PYTHONPATH", ""))
            rss, rc, wall, tail = peak_rss(base, env)
            results["before"] = rss
            print(f"  player of {a.before} (whole bag in memory): peak RSS {rss / 1e6:7.1f} MB "
                  f"({rss / size:.3f} x the bag), exit {rc}, {wall:.0f} s  {tail}", flush=True)
            for k, v in results.items():
                if k != "before":
                    print(f"ratio {k} / before: {v / rss:.3f}")
    finally:
        if not a.bag:
            shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
