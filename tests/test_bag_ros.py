"""Recording and replay over DDS with real processes: a synthetic producer (closed-form values,
capsule_bag.synthetic) recorded by `./capsule record`, read back by three independent readers;
replayed by `./capsule play` and recorded again; a recorder SIGKILLed mid-run and recovered."""
from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from capsule_bag import BagWarning, load, synthetic
from capsule_bag.reader import BagReader
from capsule_bag.recover import recover

pytestmark = pytest.mark.timeout(240)

CLI = "tools/capsule_cli.py"
TOPICS = list(synthetic.TOPICS)


def start_recorder(ros_procs, out: Path, *extra: str, topics=TOPICS):
    rec = ros_procs.start_python([CLI, "record", "-o", str(out), *extra, *topics],
                                 name="recorder")
    rec.wait_for_line(r"^READY ", timeout=60)
    return rec


def published(proc) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for line in proc.lines
            if (m := re.match(r"PUBLISHED (\S+) (\d+)", line))}


def run_producer(ros_procs, *args: str) -> dict[str, int]:
    prod = ros_procs.start_python(["-m", "capsule_bag.synthetic", *args], name="producer")
    assert prod.wait(timeout=120) == 0, prod.output()
    return published(prod)


def typestore():
    return get_typestore(Stores.ROS2_JAZZY)


def test_recorded_producer_run_reads_back_the_same_with_rosbags_mcap_and_loader(
        ros_procs, tmp_path):
    bag = tmp_path / "run"
    rec = start_recorder(ros_procs, bag, "--max-size", "300000", "--node-params",
                         "synthetic_producer", "--metadata", "experiment=three-readers")
    sent = run_producer(ros_procs, "--duration", "1.0", "--rate-factor", "2")
    assert rec.stop() == 0, rec.output()
    assert sent == {"/capsule/state": 1000, "/capsule/state_batch": 100,
                    "/capsule/events": 100, "/controller/status": 10, "/coil/command": 10}
    files = sorted(bag.glob("*.mcap"))
    assert len(files) >= 2                                   # split by size, nothing lost
    expect = synthetic.samples(np.arange(10000))

    # 1. rosbags, an independent reader (Jazzy typestore + types from the bag's schemas).
    with AnyReader([bag], default_typestore=typestore()) as r:
        assert {c.topic: c.msgtype for c in r.connections} == synthetic.TYPES
        got: dict[str, list] = {}
        for c, _t, raw in r.messages():
            got.setdefault(c.topic, []).append(r.deserialize(raw, c.msgtype))
    assert {t: len(v) for t, v in got.items()} == sent
    assert [m.seq for m in got["/capsule/state"]] == list(range(1000))
    assert [m.batch_seq for m in got["/capsule/state_batch"]] == list(range(100))
    assert [m.first_seq for m in got["/capsule/state_batch"]] == list(range(0, 10000, 100))
    np.testing.assert_array_equal(np.concatenate([m.x_c for m in got["/capsule/state_batch"]]),
                                  expect["x_c"])
    np.testing.assert_array_equal([m.v_r for m in got["/capsule/state"]], expect["v_r"][::10])
    events = [e for m in got["/capsule/events"] for e in m.events]
    assert [(e.seq, e.kind, e.t) for e in events] == [(0, 8, 0.5), (1, 9, 0.8)]

    # 2. the mcap library with its ROS 2 decoder, file by file.
    counts: dict[str, int] = {}
    for f in files:
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            for _s, ch, _m, dec in reader.iter_decoded_messages():
                counts[ch.topic] = counts.get(ch.topic, 0) + 1
                if ch.topic == "/capsule/state":
                    assert dec.x_m == expect["x_m"][dec.seq * 10]
                    assert dec.fold_contact == expect["fold_contact"][dec.seq * 10]
    assert counts == sent

    # 3. the suite's loader: per-sample columns.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run = load(bag)
    b = run["/capsule/state_batch"]
    np.testing.assert_array_equal(b["seq"], np.arange(10000))
    for k in ("t", *synthetic.FIELDS, "mode", "fold_contact"):
        np.testing.assert_array_equal(b[k], expect[k], err_msg=k)
    np.testing.assert_array_equal(run["/capsule/state"]["seq"], np.arange(1000))
    assert list(run["/capsule/events"]["kind"]) == [8, 9]
    # run metadata: command line, versions, extra keys, the producer's parameters
    meta = run.metadata
    assert "record -o" in meta["capsule_run"]["command_line"]
    assert meta["capsule_run"]["experiment"] == "three-readers"
    assert meta["capsule_run"]["version.mcap"] == "1.6.0"
    assert "use_sim_time: false" in meta["capsule_parameters"]["/synthetic_producer"]

    # the recorder's own loss check and `info` agree: no gap
    assert "sequence check: complete" in rec.output()
    info = ros_procs.start_python([CLI, "info", str(bag)], name="info")
    assert info.wait(timeout=60) == 0, info.output()
    assert "/capsule/state: 1000 messages, seq 0..999: complete" in info.output()
    assert "Count: 100 | Serialization Format: cdr" in info.output()


def _mcap_stream_count(path: Path) -> int:
    """Messages the mcap library's stream reader yields before the damage stops it."""
    n = 0
    try:
        for rec in StreamReader(str(path)).records:
            n += isinstance(rec, Message)
    except (McapError, Exception):   # truncated record / chunk: stop there
        pass
    return n


def test_sigkilled_recorder_leaves_every_completed_chunk_recoverable(ros_procs, tmp_path):
    bag = tmp_path / "killed"
    rec = start_recorder(ros_procs, bag, "--flush-interval", "0.2",
                         topics=["/capsule/state", "/capsule/state_batch"])
    prod = ros_procs.start_python(["-m", "capsule_bag.synthetic", "--duration", "30",
                                   "--topics", "/capsule/state", "/capsule/state_batch"],
                                  name="producer")
    prod.wait_for_line("PRODUCING", timeout=60)
    f = bag / "killed_0.mcap"
    import time
    while f.stat().st_size < 400_000:                       # a few chunks are on disk
        assert prod.alive, prod.output()
        time.sleep(0.05)
    rec.send_signal(9)
    assert rec.wait(timeout=10) == -9
    prod.stop()

    with pytest.warns(BagWarning, match="truncated"):
        run = load(bag)                                      # as-is, no repair needed
    seq = run["/capsule/state"]["seq"]
    assert len(seq) > 0
    np.testing.assert_array_equal(seq, np.arange(len(seq)))   # a gap-free prefix
    n_batch = run["/capsule/state_batch"].count
    np.testing.assert_array_equal(run["/capsule/state_batch"]["seq"], np.arange(100 * n_batch))
    # an independent reader finds exactly the messages of the complete chunks as well
    assert _mcap_stream_count(f) == len(seq) + n_batch

    out, reports = recover(bag)
    assert reports[0]["messages"] == len(seq) + n_batch
    with AnyReader([out], default_typestore=typestore()) as r:
        c = {x.topic: x.msgcount for x in r.connections}
    assert c == {"/capsule/state": len(seq), "/capsule/state_batch": n_batch}


def _record_original(ros_procs, tmp_path, *realtime: str) -> Path:
    bag = tmp_path / "orig"
    rec = start_recorder(ros_procs, bag, *realtime)
    run_producer(ros_procs, "--duration", "1.5", "--decimate", "50", *realtime)
    assert rec.stop() == 0
    return bag


def _timeline(bag: Path):
    msgs = list(BagReader(bag).messages_by_time())
    return [m.topic for m in msgs], np.array([m.log_time for m in msgs]), \
        {t: [m.data for m in msgs if m.topic == t] for t in {m.topic for m in msgs}}


def test_replay_rerecorded_is_the_same_messages_in_the_same_order(ros_procs, tmp_path):
    """A bag played back and recorded again holds the same messages: per topic the same bytes
    in the same order, as many in all, and the copy spans the original's duration (the
    player keeps the recorded timing rather than bursting). How closely it keeps it, in ms per
    message, is a wall-clock figure of the machine, measured by bench/replay_timing.py (p50,
    p99, max): asserted at 1 ms for every message, it failed in CI on one message at 3.5 ms of
    630, the receive jitter of two Python recorders on 2 cores."""
    # --realtime (SCHED_FIFO, when permitted): on a 2-core machine that other processes keep
    # busy, ordinary wake-ups come milliseconds late. For the original too: a producer that
    # stalls, then catches up, leaves bursts denser than any Python publisher can replay.
    orig = _record_original(ros_procs, tmp_path, "--realtime")
    again = tmp_path / "again"
    rec = start_recorder(ros_procs, again, "--realtime")
    play = ros_procs.start_python([CLI, "play", str(orig), "--wait-for-subscribers", "30",
                                   "--realtime"], name="player")
    assert play.wait(timeout=120) == 0, play.output()
    assert rec.stop() == 0

    topics_a, ta, data_a = _timeline(orig)
    topics_b, tb, data_b = _timeline(again)
    assert data_b == data_a                      # per topic: same bytes, same order
    assert len(tb) == len(ta)
    # the producer ran 1.5 s; played at rate 1, the copy spans most of it: a player that
    # published as fast as it could would be done in milliseconds. How close the two spans are
    # is a wall-clock figure (bench/replay_timing.py): the copy's first message arrives late when
    # the recorder is slow to take it or DDS repairs it (a full suite run: 1.367 s against the
    # original's 1.490 s), and a late player lengthens the copy, by far less than 1 s
    span_a, span_b = (ta[-1] - ta[0]) / 1e9, (tb[-1] - tb[0]) / 1e9
    # span_a > 1.0: the original has timing to keep (a burst is milliseconds). How close it comes
    # to the producer's 1.5 s is the producer's real-time lateness, a wall-clock figure: 1.359 s
    # in a two-worker suite run, where the producer's first 0.14 s came late and caught up
    assert span_a > 1.0 and span_a / 2 < span_b < span_a + 1.0, (span_a, span_b)
    # no topic held back: message k of each topic, against message k of the same topic in the
    # original, within 0.25 s (a gross-error bound, some 200 times the p99 that
    # bench/replay_timing.py measures; a player that delayed or reordered a topic fails it)
    def per_topic(topics, t):
        out: dict[str, list[int]] = {}
        for name, x in zip(topics, t):
            out.setdefault(name, []).append(int(x))
        return out
    pa, pb = per_topic(topics_a, ta), per_topic(topics_b, tb)
    d = np.concatenate([(np.array(pb[k]) - tb[0]) - (np.array(pa[k]) - ta[0]) for k in pa])
    d = np.abs(d - np.median(d)) / 1e9
    assert d.max() < 0.25, f"a message {d.max():.3f} s off the original's relative timing"


def test_player_stopped_mid_play_reports_how_far_behind_the_recorded_timing_it_published(ros_procs, tmp_path):
    """The player's SUMMARY says how late (wall time after the recorded timing at its rate) its
    latest message went out, and where in the bag: SIGSTOPped for 0.5 s while playing at rate
    0.25 (a message due every 40 ms of wall time), the message due first in the stop goes out
    after it, at least 0.46 s late. It is what tells an over-ROS replay's divergence at a STALE
    from the player's stall (replay-controller prints it)."""
    import signal
    import time

    from capsule_graph.log import parse_summary

    orig = _record_original(ros_procs, tmp_path)
    span = (lambda t: (t[-1] - t[0]) * 1e-9)(_timeline(orig)[1])
    play = ros_procs.start_python([CLI, "play", str(orig), "--rate", "0.25"], name="player")
    play.wait_for_line("PLAYING", timeout=60)
    # PLAYING comes before the read-ahead queue is filled and the clock starts (a stop then
    # delays the whole timeline, which is no lateness); the bag's 1.5 s take 6 s at rate 0.25
    time.sleep(1.0)
    play.send_signal(signal.SIGSTOP)
    time.sleep(0.5)                  # stopped for at least this long
    play.send_signal(signal.SIGCONT)
    assert play.wait(timeout=120) == 0, play.output()
    s = [f for f in map(parse_summary, play.lines) if f is not None]
    assert len(s) == 1 and s[0]["node"] == "capsule_player", play.output()
    assert s[0]["published"] == len(_timeline(orig)[0])
    assert s[0]["late_max"] >= 0.46, s[0]
    assert 0.0 <= s[0]["late_at"] <= span, (s[0], span)
    assert "ms behind the recorded timing" in play.output()


def test_player_services_pause_resume_and_set_rate(ros_procs, tmp_path):
    import rclpy
    from capsule_msgs.srv import SetRate
    from std_srvs.srv import Trigger

    orig = _record_original(ros_procs, tmp_path)
    again = tmp_path / "again"
    rec = start_recorder(ros_procs, again)
    play = ros_procs.start_python([CLI, "play", str(orig), "--start-paused",
                                   "--wait-for-subscribers", "30"], name="player")
    play.wait_for_line("PLAYING", timeout=60)

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("test_player_client", context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def call(srv, name, req):
        cl = node.create_client(srv, name)
        assert cl.wait_for_service(timeout_sec=30), name
        fut = cl.call_async(req)
        ex.spin_until_future_complete(fut, timeout_sec=30)
        assert fut.done(), name
        return fut.result()

    try:
        bad = call(SetRate, "/capsule_player/set_rate", SetRate.Request(rate=-1.0))
        assert not bad.success and "rate must be > 0" in bad.message
        ok = call(SetRate, "/capsule_player/set_rate", SetRate.Request(rate=4.0))
        assert ok.success and ok.message == "paused at rate 4"
        resumed = call(Trigger, "/capsule_player/resume", Trigger.Request())
        assert resumed.success and resumed.message == "playing at rate 4"
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert play.wait(timeout=120) == 0, play.output()
    assert rec.stop() == 0
    # Rate 4 is checked by the set_rate/resume responses above, not by timing the replay
    # (no wall-clock assertion here): the replay carries every message, per topic the same
    # bytes in the same order.
    topics_a, _, data_a = _timeline(orig)
    topics_b, _, data_b = _timeline(again)
    assert len(topics_b) == len(topics_a)
    assert data_b == data_a


def test_play_of_damaged_or_foreign_files_fails_clearly_and_plays_what_is_readable(
        ros_procs, tmp_path):
    orig = _record_original(ros_procs, tmp_path)
    data = (orig / "orig_0.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.warns(BagWarning):
        readable = sum(t.count for t in load(cut).values())
    assert readable > 0

    again = tmp_path / "again"
    rec = start_recorder(ros_procs, again)
    play = ros_procs.start_python([CLI, "play", str(cut), "--rate", "4",
                                   "--wait-for-subscribers", "30"], name="player")
    assert play.wait(timeout=120) == 1, play.output()
    assert f"{cut}" in play.output() and "truncated" in play.output()
    assert rec.stop() == 0
    assert sum(t.count for t in load(again).values()) == readable

    junk = tmp_path / "junk.mcap"
    junk.write_text("not a bag\n")
    for path, why in ((junk, "not an MCAP file"), (tmp_path / "missing.mcap", "no such file")):
        p = ros_procs.start_python([CLI, "play", str(path)], name="player")
        assert p.wait(timeout=60) == 2, p.output()
        assert f"{path}" in p.output() and why in p.output()
        assert "Traceback" not in p.output()


def test_play_options_topics_remap_start_offset_clock(ros_procs, tmp_path):
    orig = _record_original(ros_procs, tmp_path)
    src = load(orig)
    state = src["/capsule/state"]
    start = src.start_ns + 500_000_000                         # --start-offset 0.5
    expected = state["seq"][state.log_time >= start]
    again = tmp_path / "again"
    rec = start_recorder(ros_procs, again, topics=[
        "/replayed/state:capsule_msgs/msg/CapsuleState", "/clock", "/capsule/state_batch"])
    play = ros_procs.start_python(
        [CLI, "play", str(orig), "--topics", "/capsule/state", "--remap",
         "/capsule/state:=/replayed/state", "--start-offset", "0.5", "--clock", "50",
         "--rate", "2", "--wait-for-subscribers", "30"], name="player")
    assert play.wait(timeout=120) == 0, play.output()
    assert rec.stop() == 0
    run = load(again)
    assert set(run) == {"/replayed/state", "/clock"}          # only the chosen topic, renamed
    np.testing.assert_array_equal(run["/replayed/state"]["seq"], expected)
    c = run["/clock"]
    clock_ns = c["clock.sec"].astype(np.int64) * 1_000_000_000 + c["clock.nanosec"]
    assert c.count >= 2 and np.all(np.diff(clock_ns) > 0)
    # /clock carries bag time: from the offset on, within the bag's time span
    assert start <= clock_ns[0] and clock_ns[-1] <= src.end_ns + 100_000_000


def _late_state_bag(path: Path, late: float = 0.6) -> tuple[int, int]:
    """A synthetic bag whose /capsule/state starts `late` s after its other topics (as a demo's
    first state after the driver's and the controller's first statuses). Returns (bag start,
    first state) log times [ns]."""
    from capsule_bag.writer import BagWriter
    w = BagWriter(path)
    for t in TOPICS:
        w.add_topic(t, synthetic.TYPES[t])
    first = start = None
    for topic, _typ, log_time, data in synthetic.cdr_messages(1.2, topics=TOPICS):
        start = log_time if start is None else start
        if topic == "/capsule/state" and log_time < start + late * 1e9:
            continue
        if topic == "/capsule/state" and first is None:
            first = log_time
        w.write(topic, log_time, data)
    w.close()
    return start, first


def test_play_skip_to_first_starts_at_the_played_topics_first_message(ros_procs, tmp_path):
    """--skip-to-first: /clock (bag time) starts at the first /capsule/state, 0.6 s into the bag,
    not at the bag's start, and every state is played; --start-offset then counts from it."""
    start, first = _late_state_bag(tmp_path / "late")
    src = load(tmp_path / "late")["/capsule/state"]
    for offset, t_first in ((0.0, first), (0.2, first + 200_000_000)):
        again = tmp_path / f"again-{offset}"
        rec = start_recorder(ros_procs, again, topics=["/capsule/state", "/clock"])
        play = ros_procs.start_python(
            [CLI, "play", str(tmp_path / "late"), "--topics", "/capsule/state", "--skip-to-first",
             "--start-offset", str(offset), "--clock", "50", "--wait-for-subscribers", "30"],
            name="player")
        assert play.wait(timeout=120) == 0, play.output()
        assert rec.stop() == 0
        run = load(again)
        c = run["/clock"]
        clock_ns = c["clock.sec"].astype(np.int64) * 1_000_000_000 + c["clock.nanosec"]
        # bag time begins at the first played message (+ offset); without --skip-to-first it
        # would begin at the bag's start, 0.6 s earlier
        assert t_first <= clock_ns[0] < t_first + 100_000_000, (clock_ns[0] - start) * 1e-9
        np.testing.assert_array_equal(run["/capsule/state"]["seq"], src["seq"][src.log_time >= t_first])
