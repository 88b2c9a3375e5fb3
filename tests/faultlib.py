"""What the fault tests (tests/test_faults*.py) share: the demo command, its JSON outcome, a
child's pid, a process's end, a bag read by rosbags, a free port, replay-controller."""
from __future__ import annotations

import json
import re
import time
from pathlib import Path



DEMO = ["./capsule", "demo", "--json", "--verbose"]


def last_json(proc) -> dict:
    for line in reversed(proc.lines):
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError("no JSON outcome line:\n" + proc.output(tail=40))


def child_pid(proc, name: str) -> int:
    m = proc.wait_for_line(r"children: .*", timeout=120)
    return int(re.search(rf"{name} pid (\d+)", m.group(0)).group(1))


def pid_gone(pid: int, timeout: float = 20.0) -> bool:
    """pid has exited (or is a zombie), looked at once and then until timeout."""
    end = time.monotonic() + timeout
    while True:
        try:
            st = Path(f"/proc/{pid}/stat").read_text()
        except FileNotFoundError:
            return True
        if st.rsplit(")", 1)[1].split()[0] == "Z":
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(0.05)


def read_with_rosbags(bag: str) -> dict[str, int]:
    """Messages per topic, read by rosbags (an independent reader of rosbag2 MCAP)."""
    from rosbags.highlevel import AnyReader
    p = Path(bag)
    with AnyReader([p.parent if p.suffix == ".mcap" else p]) as r:
        counts: dict[str, int] = {}
        for conn, _t, _raw in r.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def replay_controller(bag: str):
    import subprocess
    return subprocess.run(["./capsule", "replay-controller", bag], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parents[1])

CHUNK = 0.01   # the simulator's real-time chunk (sim_config `chunk`, default): one batch each
