"""Where a demo's wall time goes before its first state: a timeline of the children's output
lines and of the bag's first message per topic, on one wall clock.

Runs `./capsule demo --verbose --json ARGS...` (the children's lines come on stderr, each
stamped here as it arrives), then reads the bag: its first and last log time, each topic's
first log time and the model-time span of the state. Prints one line per milestone with its
time since the demo started, and the figure the issue asks about: the bag's span minus the
model time.

    .venv/bin/python bench/demo_startup.py --fold case3 --duration 12.5
    .venv/bin/python bench/demo_startup.py --fold case3 --duration 12.5 --external-coil rl_coil
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "capsule_bag"))

# (child tag, text) of the lines worth a row: what each child was doing when
MILESTONES = [
    ("record", "READY"),
    ("coil", "ready:"),
    ("sim", "waiting for the recorder"),
    ("sim", "waiting for"),
    ("sim", "running ("),
    ("control", "controller ready"),
    ("control", "recorder capsule_recorder matched"),
    ("sim", "duration"),
    ("sim", "stopped at t"),
    ("control", "phase stale"),
]


def main(argv: list[str]) -> int:
    cmd = [str(ROOT / "capsule"), "demo", "--verbose", "--json", *argv]
    t0 = time.time()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    lines: list[tuple[float, str]] = []

    def read_err() -> None:
        assert p.stderr is not None
        for ln in p.stderr:
            lines.append((time.time(), ln.rstrip("\n")))

    th = threading.Thread(target=read_err, daemon=True)
    th.start()
    out = p.stdout.read() if p.stdout else ""
    rc = p.wait()
    th.join(5)
    res = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    rows: list[tuple[float, str]] = []
    seen = set()
    for tag, text in MILESTONES:
        for t, ln in lines:
            m = re.match(r"\[(\w+)\] (.*)", ln)
            if m and m.group(1) == tag and text in m.group(2) and (tag, text) not in seen:
                seen.add((tag, text))
                rows.append((t - t0, f"{tag}: {m.group(2)[:110]}"))
                break
    from capsule_bag.reader import BagReader

    bag = res.get("bag")
    if not bag:
        print(f"demo exit {rc}: no bag; last lines:\n" + "\n".join(ln for _, ln in lines[-20:]))
        return 1
    first: dict[str, int] = {}
    final: dict[str, int] = {}
    last = start = None
    for m in BagReader(bag).messages_by_time():
        first.setdefault(m.topic, m.log_time)
        final[m.topic] = m.log_time
        start = m.log_time if start is None else start
        last = m.log_time
    for topic, ns in first.items():
        rows.append((ns * 1e-9 - t0, f"bag: first {topic}"))
    for topic, ns in final.items():
        rows.append((ns * 1e-9 - t0, f"bag: last {topic}"))
    rows.append((start * 1e-9 - t0, "bag: first message (bag start)"))
    rows.append((last * 1e-9 - t0, "bag: last message (bag end)"))
    rows.append((time.time() - t0, "demo exited"))
    for t, what in sorted(rows):
        print(f"{t:8.3f} s  {what}")
    span = (last - start) * 1e-9
    model = res.get("model_time", float("nan"))
    state0 = first.get("/capsule/state_batch", first.get("/capsule/state"))
    print(f"bag span {span:.3f} s, model time {model:.3f} s: span - model time = {span - model:.3f} s; "
          f"bag start to the first state {(state0 - start) * 1e-9:.3f} s; demo exit {rc}, "
          f"crossed {res.get('crossed')}, lossless {res.get('lossless')}")
    return rc


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
