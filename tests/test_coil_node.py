"""Issue 10b: the coil driver as its own lifecycle node, the simulator integrating its
/coil/applied pieces (coil.driver external), and the phase owned by the driver alone."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]


def read_topics(bag: Path, topics: list[str]) -> dict[str, list]:
    from mcap_ros2.reader import read_ros2_messages
    out: dict[str, list] = {t: [] for t in topics}
    for m in read_ros2_messages(str(bag), topics=topics):
        out[m.channel.topic].append(m.ros_msg)
    return out


@pytest.mark.timeout(240)
def test_external_coil_demo_crosses_and_bag_replays_bit_for_bit_through_advance(tmp_path):
    """recorder, driver node, simulator (coil.driver external) and controller as processes: the
    capsule crosses case 3, /coil/applied is sequence-complete, and the recorded pieces, fed to
    the model's advance() from the initial state with each piece's phase0, give the recorded
    state samples bit for bit (the phase is integrated in one place: the driver)."""
    r = subprocess.run([sys.executable, str(REPO / "tools" / "capsule_cli.py"), "demo", "--fold", "case3",
                        "--external-coil", "sim", "--fast", "--json", "-o", str(tmp_path / "bag")],
                       capture_output=True, text=True, cwd=REPO, timeout=220)
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert r.returncode == 0, r.stderr[-3000:]
    assert res["crossed"] and res["lossless"], res
    assert res["children"]["coil"]["returncode"] == 0
    bag = Path(res["bag"])
    d = read_topics(bag, ["/coil/applied", "/capsule/state_batch"])
    applied, batches = d["/coil/applied"], d["/capsule/state_batch"]
    assert [m.seq for m in applied] == list(range(len(applied))) and len(applied) > 100
    assert {m.driver for m in applied} == {"sim"}
    pieces = [p for m in applied for p in m.pieces]
    # the pieces tile time from 0 with no gap
    assert pieces[0].t0 == 0.0 and all(a.t1 == b.t0 for a, b in zip(pieces, pieces[1:]))
    assert max(p.amplitude1 for p in pieces) > 0.1   # the controller really drove the coil

    from capsule_sim.sim_config import build_config
    from capsule_model import advance, initial_state
    cfg = build_config({"fold": "case3"})
    dt = cfg["sample_period"]
    st = initial_state(cfg.model, dt_out=dt)
    xs, ts = [], []
    for p in pieces:
        st, seg = advance(cfg.model, st, p.t1, p.amplitude0, p.frequency0, p.amplitude1, p.frequency1,
                          dt_out=dt, phase=p.phase0)
        xs.append(seg.x_c)
        ts.append(seg.t)
    rec_t = np.concatenate([np.asarray(b.t) for b in batches])
    rec_x = np.concatenate([np.asarray(b.x_c) for b in batches])
    rec_ph = np.concatenate([np.asarray(b.phase) for b in batches])
    t, x = np.concatenate(ts), np.concatenate(xs)
    n = len(rec_t)
    assert n == len(t) > 100_000
    assert np.array_equal(rec_t, t) and np.array_equal(rec_x, x)
    assert np.all(np.isfinite(rec_ph))
