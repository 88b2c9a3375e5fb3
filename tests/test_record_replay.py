"""Issue 11: a run wholly on record, in order, and replayable into the controller.

Evidence comes from readers independent of capsule_bag: rosbags (decodes every message from
the schemas in the file: sequence numbers, stamps) and the mcap library reading the file in
file order (what a streaming reader sees). The demo and the controller are real processes over
DDS.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from rosproc import REPO_ROOT, ros_client, wait_until  # noqa: F401  (fixture)

CLI = [sys.executable, str(REPO_ROOT / "tools" / "capsule_cli.py")]
SUITE_SEQ_TOPICS = {"/capsule/state": "seq", "/capsule/state_batch": "batch_seq",
                    "/capsule/events": "batch_seq", "/coil/command": "seq", "/coil/status": "seq",
                    "/controller/status": "seq"}


def rosbags_read(bag) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        for conn, _t, raw in r.messages():
            out.setdefault(conn.topic, []).append(r.deserialize(raw, conn.msgtype))
    return out


def file_order_log_times(bag) -> list[int]:
    times = []
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            times += [m.log_time for _s, _c, m in make_reader(fh).iter_messages(log_time_order=False)]
    return times


@pytest.fixture(scope="module")
def demo_bag(tmp_path_factory):
    """One default demo (case 3, real time), shortened to 3 s of model time: the crossing
    happens at about 1.5 s."""
    out = tmp_path_factory.mktemp("demo") / "bag"
    p = subprocess.run([*CLI, "demo", "--fold", "case3", "--duration", "3", "--json", "-o", str(out)],
                       capture_output=True, text=True, timeout=150, cwd=str(REPO_ROOT))
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    return out, json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.timeout(180)
def test_demo_bag_holds_every_suite_topic_complete_from_seq_0_and_state_at_1ms(demo_bag):
    bag, res = demo_bag
    msgs = rosbags_read(bag)
    for topic, field in SUITE_SEQ_TOPICS.items():
        seqs = [getattr(m, field) for m in msgs.get(topic, [])]
        assert seqs, f"{topic} not recorded"
        # complete from the publisher's first message: 0, 1, 2, ... with nothing missing
        assert seqs == list(range(len(seqs))), (topic, seqs[:5], len(seqs))
    st = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs["/capsule/state"]])
    assert st[0] == 0.0 and np.allclose(np.diff(st), 1e-3, atol=1e-9)     # per-sample state, 1 kHz
    assert len(st) == 3001                                                   # 0 .. 3 s inclusive
    # the outcome's loss verdict covers every one of those topics
    assert res["lossless"], res["lossless_problems"]
    assert set(SUITE_SEQ_TOPICS) <= set(res["sequence_checked"]), res["sequence_checked"]
    assert res["late_start"] == []
    # the controller's first status (idle) and first command are on record
    first = msgs["/controller/status"][0]
    assert (first.seq, first.phase_label) == (0, "idle")
    assert res["phase_sequence"][0] == "idle", res["phase_sequence"]
    assert msgs["/coil/command"][0].seq == 0


@pytest.mark.timeout(180)
def test_demo_bag_log_times_never_decrease_in_file_order(demo_bag):
    bag, _ = demo_bag
    t = np.array(file_order_log_times(bag), dtype=np.int64)
    assert len(t) > 4000          # 3 s: 3001 states, 300 batches, 300 event arrays, ...
    assert int((np.diff(t) < 0).sum()) == 0      # mcap doctor --strict-message-order


@pytest.mark.timeout(180)
def test_replay_controller_reproduces_every_recorded_command_and_finds_a_changed_parameter(demo_bag):
    bag, _ = demo_bag
    p = subprocess.run([*CLI, "replay-controller", str(bag), "--json"], capture_output=True, text=True,
                       timeout=120, cwd=str(REPO_ROOT))
    assert p.returncode == 0, p.stdout + p.stderr
    rep = json.loads(p.stdout)
    n_cmd = len(rosbags_read(bag)["/coil/command"])
    assert rep["divergence"] is None and rep["replayed_commands"] == rep["recorded_commands"] == n_cmd
    assert rep["configuration"].startswith("recorded in the bag")
    # the kick's burst is 80 ms in config/controller.yaml; replayed with 50 ms the first kick
    # command differs in burst_time, and nothing before it does
    p = subprocess.run([*CLI, "replay-controller", str(bag), "--json", "-p", "kick_time:=0.05"],
                       capture_output=True, text=True, timeout=120, cwd=str(REPO_ROOT))
    assert p.returncode == 1, p.stdout + p.stderr
    d = json.loads(p.stdout)["divergence"]
    assert (d["field"], d["recorded"], d["replayed"]) == ("burst_time", 0.08, 0.05), d
    assert 0 < d["index"] < n_cmd and 0.5 < d["time"] < 3.0


def test_replay_controller_refuses_a_missing_bag_with_exit_2(tmp_path):
    p = subprocess.run([*CLI, "replay-controller", str(tmp_path / "nope")], capture_output=True, text=True,
                       timeout=60, cwd=str(REPO_ROOT))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert "nope" in p.stderr


def _record_controller(ros_procs, ros_client, tmp_path, wait: bool, sim: bool = False) -> tuple[int, str, dict]:
    """The controller starts (alone it publishes its idle status every 0.5 s), the recorder only
    once the controller is seen from outside: a deliberately late recorder match. Without
    `wait` the recorder starts after this test's observer (BEST_EFFORT, not a recorder) has
    received statuses 0..3; with `wait` once the observer is matched to the status publisher
    (a status published from then on would reach it, and none does before the recorder). With
    `sim`, a simulator then runs 1 s of case 3 (waiting for the recorder, and for the
    controller on state batches and driver status). The recorder is stopped first with
    --linger: it records until the controller, stopped next, has gone, so no message the
    controller sent is missing from the tail."""
    from capsule_graph import qos
    from capsule_msgs.msg import ControllerStatus
    seen: list[int] = []
    sub = ros_client.create_subscription(ControllerStatus, "/controller/status",
                                         lambda m: seen.append(m.seq), qos.OBSERVER)
    argv = ["./capsule", "control"] + (["--wait-for-recorder"] if wait else [])
    ctl = ros_procs.start(argv, name="control")
    ctl.wait_for_line("controller ready", timeout=60)
    if wait:
        wait_until(lambda: sub.get_publisher_count() > 0, 30, "the observer matched to /controller/status")
    else:
        wait_until(lambda: seen and seen[-1] >= 3, 30, "idle statuses 0..3 before the recorder")
    early = list(seen)
    bag = tmp_path / "bag"
    rec = ros_procs.start(["./capsule", "record", "--suite", "--linger", "30", "-o", str(bag),
                           "--ros-args", "--log-level", "capsule_recorder:=debug"], name="record")
    rec.wait_for_line("READY", timeout=60)
    if not wait:   # the recorder's own word that the status is on record from here on
        rec.wait_for_line(r"first message on /controller/status", timeout=30)
    if wait:
        ctl.wait_for_line("recorder capsule_recorder matched", timeout=30)
        assert early == [], early     # nothing was published before the recorder came
    if sim:
        s = ros_procs.start(["./capsule", "sim", "--fold", "case3", "--duration", "1", "--fast",
                             "-p", "wait_for_recorder:=capsule_recorder", "--required-subscribers", "2",
                             "-p", "required_topics:=[capsule/state_batch, coil/status]"], name="sim")
        assert s.wait(timeout=90) == 0, s.output(tail=20)
    rec.send_signal(signal.SIGINT)    # --linger: records on while the controller publishes
    assert ctl.stop() == 0, ctl.output(tail=20)
    assert rec.wait(timeout=60) == 0, rec.output(tail=20)
    info = subprocess.run([*CLI, "info", str(bag)], capture_output=True, text=True, timeout=60,
                          cwd=str(REPO_ROOT))
    return info.returncode, info.stdout + info.stderr, rosbags_read(bag)


@pytest.mark.timeout(150)
def test_controller_waiting_for_a_late_recorder_has_its_first_status_and_command_on_record(ros_procs, ros_client,
                                                                                          tmp_path):
    rc, out, msgs = _record_controller(ros_procs, ros_client, tmp_path, wait=True, sim=True)
    status, cmds = msgs.get("/controller/status", []), msgs.get("/coil/command", [])
    assert status and (status[0].seq, status[0].phase_label) == (0, "idle"), [s.seq for s in status]
    assert [s.seq for s in status] == list(range(len(status)))
    assert cmds and cmds[0].seq == 0 and [c.seq for c in cmds] == list(range(len(cmds)))
    assert "cruise" in {s.phase_label for s in status}
    assert rc == 0, out


@pytest.mark.timeout(120)
def test_a_recorder_that_joins_late_is_named_never_lossless(ros_procs, ros_client, tmp_path):
    rc, out, msgs = _record_controller(ros_procs, ros_client, tmp_path, wait=False)
    status = msgs.get("/controller/status", [])
    # idle statuses 0..3 were published (and observed) before the recorder existed
    assert status and status[0].seq >= 3, [s.seq for s in status]
    assert rc == 1 and "LATE START" in out and "/controller/status" in out, out


def recorded(bag, topic: str) -> list[tuple[int, bytes]]:
    """(log_time, CDR bytes) of one topic, read with the mcap library."""
    out = []
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            out += [(m.log_time, bytes(m.data)) for _s, _c, m in make_reader(fh).iter_messages(topics=[topic])]
    return out


def bag_start(bag) -> int:
    return min(file_order_log_times(bag))


def listen(node, topics: dict[str, type]) -> dict[str, list[bytes]]:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
    got: dict[str, list[bytes]] = {t: [] for t in topics}
    for t, cls in topics.items():
        node.create_subscription(cls, t, lambda data, t=t: got[t].append(bytes(data)), qos, raw=True)
    return got


@pytest.mark.timeout(180)
def test_play_filters_duration_and_until_deliver_exactly_the_selected_messages(demo_bag, ros_procs, ros_client):
    from capsule_msgs.msg import CoilApplied, CoilDriverStatus, ControllerStatus, ExcitationCommand
    from rosproc import wait_until

    bag, _ = demo_bag
    start = bag_start(bag)
    # every topic the filters select has a subscriber here (the player waits for one on each)
    got = listen(ros_client, {"/coil/command": ExcitationCommand, "/coil/applied": CoilApplied,
                              "/coil/status": CoilDriverStatus, "/controller/status": ControllerStatus})
    # /coil/* by regex, status excluded, the bag's first D s: up to 0.5 s past the first command
    cmds = recorded(bag, "/coil/command")
    duration = (cmds[0][0] - start) / 1e9 + 0.5
    play = ros_procs.start(["./capsule", "play", str(bag), "--regex", "^/coil/", "--exclude", "status",
                            "--playback-duration", repr(duration), "--delay", "0.2",
                            "--read-ahead-queue-size", "5", "--wait-for-subscribers", "30"], name="player")
    assert play.wait(timeout=120) == 0, play.output()
    want = [d for t, d in cmds if t <= start + int(duration * 1e9)]
    assert 10 < len(want) < len(cmds)      # 20 ms command period: about 25
    applied = recorded(bag, "/coil/applied")
    want_applied = [d for t, d in applied if t <= start + int(duration * 1e9)]
    assert 0 < len(want_applied) < len(applied)
    wait_until(lambda: len(got["/coil/command"]) >= len(want) and len(got["/coil/applied"]) >= len(want_applied),
               timeout=10, what="commands and applied pieces")
    assert got["/coil/command"] == want
    assert got["/coil/applied"] == want_applied
    assert got["/coil/status"] == [] and got["/controller/status"] == []
    # --playback-until: up to and including the 11th controller status
    st = recorded(bag, "/controller/status")
    until = (st[10][0] + 500) / 1e9
    play = ros_procs.start(["./capsule", "play", str(bag), "--topics", "/controller/status",
                            "--playback-until", repr(until), "--wait-for-subscribers", "30"], name="player2")
    assert play.wait(timeout=120) == 0, play.output()
    wait_until(lambda: len(got["/controller/status"]) >= 11, timeout=10, what="statuses")
    assert got["/controller/status"] == [d for _, d in st[:11]]


@pytest.mark.timeout(180)
def test_player_services_is_paused_get_rate_play_next_burst_seek(demo_bag, ros_procs, ros_client):
    from capsule_msgs.msg import ControllerStatus
    from capsule_msgs.srv import Burst, Seek
    from std_srvs.srv import Trigger
    from rosproc import call, wait_until

    bag, _ = demo_bag
    st = recorded(bag, "/controller/status")
    orig = [d for _, d in st]
    got = listen(ros_client, {"/controller/status": ControllerStatus})["/controller/status"]
    play = ros_procs.start(["./capsule", "play", str(bag), "--topics", "/controller/status", "--start-paused",
                            "--wait-for-subscribers", "30"],
                           name="player")
    play.wait_for_line("PLAYING", timeout=60)
    p = call(ros_client, Trigger, "/capsule_player/is_paused", Trigger.Request())
    assert p.success is True
    assert call(ros_client, Trigger, "/capsule_player/get_rate", Trigger.Request()).message == "1.0"
    assert call(ros_client, Trigger, "/capsule_player/play_next", Trigger.Request()).success
    wait_until(lambda: len(got) >= 1, timeout=10, what="play_next")
    assert got == orig[:1]
    assert call(ros_client, Burst, "/capsule_player/burst", Burst.Request(num_messages=4)).actually_burst == 4
    wait_until(lambda: len(got) >= 5, timeout=10, what="burst")
    assert got == orig[:5]
    assert len(st) > 40
    t100 = st[30][0]
    req = Seek.Request()
    req.time.sec, req.time.nanosec = t100 // 1_000_000_000, t100 % 1_000_000_000
    assert call(ros_client, Seek, "/capsule_player/seek", req).success
    assert call(ros_client, Burst, "/capsule_player/burst", Burst.Request(num_messages=1)).actually_burst == 1
    wait_until(lambda: len(got) >= 6, timeout=10, what="burst after seek")
    assert got[5] == orig[30]
    # still paused; resumed, the rest plays from there on
    assert call(ros_client, Trigger, "/capsule_player/is_paused", Trigger.Request()).success is True
    assert call(ros_client, Trigger, "/capsule_player/resume", Trigger.Request()).success
    assert call(ros_client, Trigger, "/capsule_player/is_paused", Trigger.Request()).success is False
    assert play.wait(timeout=120) == 0, play.output()
    wait_until(lambda: len(got) >= 5 + len(orig) - 30, timeout=10, what="the rest")
    assert got == orig[:5] + orig[30:]
