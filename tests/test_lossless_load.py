"""Issue 12: every recorded topic is lossless from the first message, also in fast mode with
the CPU loaded (two CPU-bound processes beside the demo). /coil/status, /coil/command and
/controller/status were KEEP_LAST 10 publishers: a recorder slow to acknowledge lost samples
(gaps such as 18 -> 21); now KEEP_ALL. Checked by sequence numbers read by rosbags."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from capsule_bag.info import bag_info
from rosproc import REPO_ROOT

CLI = [sys.executable, str(REPO_ROOT / "tools" / "capsule_cli.py")]
SEQ = {"/coil/status": "seq", "/coil/command": "seq", "/controller/status": "seq"}


@pytest.mark.timeout(240)
def test_fast_demo_under_cpu_load_records_coil_and_controller_topics_without_a_gap(tmp_path):
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        out = tmp_path / "bag"
        p = subprocess.run([*CLI, "demo", "--fold", "case3", "--fast", "--duration", "6",
                            "--json", "-o", str(out)],
                           capture_output=True, text=True, timeout=200, cwd=str(REPO_ROOT))
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert all(h.returncode is not None for h in hogs)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    info = bag_info(out)
    assert not info.gaps and not info.problems, (info.gaps, info.problems)
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        seqs: dict[str, list[int]] = {}
        for conn, _t, raw in r.messages():
            if conn.topic in SEQ:
                seqs.setdefault(conn.topic, []).append(
                    getattr(r.deserialize(raw, conn.msgtype), SEQ[conn.topic]))
    for topic in SEQ:
        s = sorted(seqs.get(topic, []))
        assert len(s) > 20, (topic, len(s))
        assert s == list(range(len(s))), (topic, [b for a, b in zip(s, s[1:]) if b != a + 1][:5])
    assert res["lossless"], res.get("lossless_problems")


@pytest.mark.timeout(240)
def test_fast_demo_without_per_sample_state_is_whole_and_crosses(tmp_path):
    """The speed configuration of a recorded fast run (README, issue 14): `--sim-param
    state_rate:=0`. The simulator publishes no per-sample /capsule/state (every sample is in the
    batches, which the controller follows), so the bag has none, and the run is still whole:
    every other suite topic sequence-complete, the fold crossed, exit 0."""
    out = tmp_path / "bag"
    p = subprocess.run([*CLI, "demo", "--fold", "case3", "--fast", "--duration", "4", "--sim-param",
                        "state_rate:=0", "--json", "-o", str(out)],
                       capture_output=True, text=True, timeout=200, cwd=str(REPO_ROOT))
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["crossed"] and res["lossless"], res
    assert "/capsule/state" not in res["sequence_checked"]
    assert {"/capsule/state_batch", "/coil/applied", "/coil/command", "/controller/status"} <= set(res["sequence_checked"])
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
    assert counts.get("/capsule/state", 0) == 0
    assert counts["/capsule/state_batch"] == 4 / 0.05   # 4 s of model time in 50 ms fast chunks
