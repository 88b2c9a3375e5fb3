"""A run of the real simulator (capsule_sim.sim_node), recorded by `./capsule record` and read
back by rosbags, the mcap library and capsule_bag.load (test_bag_ros.py proves the same with a
synthetic producer). Not skipped: a missing or broken simulator node is a failure."""
from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from capsule_bag import load

pytestmark = pytest.mark.timeout(300)

CLI = "tools/capsule_cli.py"
LOSSLESS = ["/capsule/state", "/capsule/state_batch", "/capsule/events"]


def test_recorded_simulator_run_reads_back_the_same_with_rosbags_mcap_and_loader(
        ros_procs, tmp_path):
    bag = tmp_path / "sim"
    rec = ros_procs.start_python([CLI, "record", "-o", str(bag), "--suite"], name="recorder")
    rec.wait_for_line(r"^READY ", timeout=60)
    sim = ros_procs.start_python(
        ["-m", "capsule_sim.sim_node", "--ros-args", "-p", "duration:=0.5", "-p", "fast:=true",
         "-p", "required_subscribers:=1", "-p", "subscriber_timeout:=60.0"], name="sim")
    assert sim.wait(timeout=240) == 0, sim.output()
    assert rec.stop() == 0, rec.output()
    m = re.search(r"(\d+) state, (\d+) batches, (\d+) events", sim.output())
    assert m, sim.output()
    # the simulator counts located events; it publishes one HybridEventArray per batch
    sent = {"/capsule/state": int(m.group(1)), "/capsule/state_batch": int(m.group(2)),
            "/capsule/events": int(m.group(2))}
    n_events = int(m.group(3))
    assert sent["/capsule/state_batch"] > 0 and sent["/capsule/state"] > 0

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run = load(bag)
    assert {t: run[t].count for t in LOSSLESS} == sent
    assert len(run["/capsule/events"].get("seq", [])) == n_events
    st, b = run["/capsule/state"], run["/capsule/state_batch"]
    np.testing.assert_array_equal(st["seq"], np.arange(len(st["seq"])))
    np.testing.assert_array_equal(b.messages["batch_seq"], np.arange(b.count))
    np.testing.assert_array_equal(b["seq"], np.arange(len(b["seq"])))     # batches tile
    # every per-sample state is one of the batch samples, field for field
    idx = np.searchsorted(b["t"], st["stamp"])
    idx = np.clip(idx, 0, len(b["t"]) - 1)
    idx = np.where(np.abs(b["t"][np.maximum(idx - 1, 0)] - st["stamp"])
                   < np.abs(b["t"][idx] - st["stamp"]), np.maximum(idx - 1, 0), idx)
    err = np.abs(b["t"][idx] - st["stamp"])
    assert err.max() < 2e-9, (err.max(), np.nonzero(err >= 2e-9)[0][:10])  # stamps are in ns
    for k in ("x_m", "v_m", "x_c", "v_c", "x_r", "v_r", "f_e", "mode", "fold_contact"):
        np.testing.assert_array_equal(st[k], b[k][idx], err_msg=k)

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        xs = [r.deserialize(raw, c.msgtype).x_c for c, _t, raw in r.messages()
              if c.topic == "/capsule/state"]
    assert {t: counts[t] for t in LOSSLESS} == sent
    np.testing.assert_array_equal(xs, st["x_c"])

    n = 0
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _s, _ch, _m, dec in make_reader(fh, decoder_factories=[DecoderFactory()]) \
                    .iter_decoded_messages(topics=["/capsule/state_batch"]):
                assert list(dec.x_c) == list(b["x_c"][b["batch_seq"] == dec.batch_seq])
                n += 1
    assert n == sent["/capsule/state_batch"]


def _sent(sim) -> dict[str, int]:
    """What the simulator says it published (its closing line), per lossless topic."""
    m = re.search(r"(\d+) state, (\d+) batches, (\d+) events", sim.output())
    assert m, sim.output()
    return {"/capsule/state": int(m.group(1)), "/capsule/state_batch": int(m.group(2)),
            "/capsule/events": int(m.group(2))}


def test_lingering_recorder_signalled_with_its_producer_records_what_came_after(ros_procs, tmp_path):
    """ros2 launch's shutdown (and a terminal's Ctrl-C) signal every process at once; the
    simulator then still integrates and publishes its chunk in progress and drains. With
    --linger the recorder's first SIGINT only starts lingering until the simulator has left
    the graph, so the bag holds every message the simulator says it sent. (Without --linger
    this run lost the tail, 5994 of 11001 /capsule/state, which no sequence check can see.)"""
    bag = tmp_path / "linger"
    rec = ros_procs.start_python([CLI, "record", "-o", str(bag), "--suite", "--linger", "30"],
                                 name="recorder")
    rec.wait_for_line(r"^READY ", timeout=60)
    # fast, 0.2 s chunks: a chunk in progress at the signal is many messages
    sim = ros_procs.start_python(
        ["-m", "capsule_sim.sim_node", "--ros-args", "-p", "fast:=true", "-p", "fast_chunk:=0.2",
         "-p", "wait_for_recorder:=capsule_recorder"], name="sim")
    sim.wait_for_line(r"running \(", timeout=120)
    rec.wait_for_line(r"^READY ", timeout=1)
    import signal
    rec.send_signal(signal.SIGINT)      # the recorder first: the harder order
    sim.send_signal(signal.SIGINT)
    assert sim.wait(timeout=60) == 0, sim.output()
    assert rec.wait(timeout=60) == 0, rec.output()
    assert "every producer gone" in rec.output()
    sent = _sent(sim)
    assert sent["/capsule/state_batch"] > 0
    run = load(bag)
    assert {t: run[t].count for t in LOSSLESS} == sent
    np.testing.assert_array_equal(run["/capsule/state"]["seq"], np.arange(sent["/capsule/state"]))


def test_lingering_recorder_stops_at_a_second_sigint_while_its_producer_runs(ros_procs, tmp_path):
    bag = tmp_path / "linger2"
    rec = ros_procs.start_python([CLI, "record", "-o", str(bag), "--suite", "--linger", "600"],
                                 name="recorder")
    rec.wait_for_line(r"^READY ", timeout=60)
    sim = ros_procs.start_python(
        ["-m", "capsule_sim.sim_node", "--ros-args", "-p", "wait_for_recorder:=capsule_recorder"],
        name="sim")
    sim.wait_for_line(r"running \(", timeout=120)
    import signal
    rec.send_signal(signal.SIGINT)
    rec.wait_for_line(r"SIGINT: recording on while /capsule_sim publish", timeout=30)
    rec.send_signal(signal.SIGINT)      # 600 s of linger left: only the second signal ends it
    assert rec.wait(timeout=60) == 0, rec.output()
    assert sim.alive                    # the producer was still there
    assert "every producer gone" not in rec.output()
    assert load(bag)["/capsule/state"].count > 0
    assert sim.stop() == 0, sim.output()
