"""Issue 22: a bag replayed over ROS into a live controller gives back the recorded commands.

`./capsule replay-controller BAG --over-ros` plays the recorded inputs (state stream, driver
status, /clock) with `./capsule play` into a live `./capsule control` and records its commands
with `./capsule record`, real processes on a ROS domain of their own. The evidence is read
from both files with rosbags (decodes the messages from the schemas in the files, no
capsule_bag code): the live controller's /coil/command equals the demo's, command for
command, every field and stamp, at rate 1. The bags come from the demo: case 3 in real time
(the demo's default) and the mixed fold train in fast mode (its recorded timing, replayed at
rate 1, is the fast run's: a stiffer test of the player's pace and the controller's order).

Also here: the player's start waits (a named node, a subscriber count per topic), the
controller's use_sim_time, and the status gate's independence from the order in which the
executor hands over the two input topics (offline, from the same bag).
"""
from __future__ import annotations

import json
import sys

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from rosproc import REPO_ROOT, call, ros_client, wait_until  # noqa: F401  (fixture)

CLI = [sys.executable, str(REPO_ROOT / "tools" / "capsule_cli.py")]
FIELDS = ("amplitude", "frequency", "ramp_time", "start_phase", "burst_time")


def read(bag, topics: set[str]) -> dict[str, list]:
    """Every message of `topics` in `bag`, decoded by rosbags, in log-time order."""
    out: dict[str, list] = {t: [] for t in topics}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = [c for c in r.connections if c.topic in topics]
        for conn, _t, raw in r.messages(connections=conns):
            out[conn.topic].append(r.deserialize(raw, conn.msgtype))
    return out


def stamp_ns(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def commands(bag) -> list[tuple]:
    """(stamp [ns], amplitude, frequency, ramp_time, start_phase, burst_time) of each command."""
    return [(stamp_ns(m), *(getattr(m, f) for f in FIELDS)) for m in read(bag, {"/coil/command"})["/coil/command"]]


def make_demo(ros_procs, tmp_path_factory, name: str, *args: str):
    out = tmp_path_factory.mktemp(name) / "bag"
    p = ros_procs.start(["./capsule", "demo", "--json", "-o", str(out), *args], name=f"demo {name}")
    assert p.wait(timeout=170) == 0, p.output(tail=40)
    res = json.loads(p.lines[-1])
    assert res["lossless"], res
    return out, res


@pytest.fixture(scope="module")
def module_procs():
    from rosproc import ProcessTracker
    tracker = ProcessTracker()
    yield tracker
    tracker.close()


@pytest.fixture(scope="module")
def case3_bag(module_procs, tmp_path_factory):
    """The default demo (case 3, real time), 3 s of model time: crossed at about 1.3 s."""
    return make_demo(module_procs, tmp_path_factory, "case3", "--fold", "case3", "--duration", "3")


@pytest.fixture(scope="module")
def train_bag(module_procs, tmp_path_factory):
    """The mixed fold train (three folds), fast mode, 3.5 s of model time."""
    return make_demo(module_procs, tmp_path_factory, "train", "--fold-train", "config/fold_train_mixed.yaml",
                     "--fast", "--duration", "3.5")


def over_ros(ros_procs, bag, live, *args: str) -> tuple[int, dict, str]:
    p = ros_procs.start(["./capsule", "replay-controller", str(bag), "--over-ros", "--json", "-o", str(live), *args],
                        name="replay over ros")
    rc = p.wait(timeout=240)
    return rc, json.loads(p.lines[-1]), p.output(tail=40)


def assert_every_command_back(ros_procs, bag, tmp_path, duration: float) -> None:
    live = tmp_path / "live"
    rc, rep, out = over_ros(ros_procs, bag, live)
    assert rc == 0, out
    want, got = commands(bag), commands(live)
    print(f"over ROS: {len(got)} of {len(want)} recorded commands back")
    assert len(want) > 100                 # re-sent every 20 ms of model time, and on each change
    assert got == want                     # count, stamps, every field, exactly
    seqs = [m.seq for m in read(live, {"/coil/command"})["/coil/command"]]
    assert seqs == list(range(len(want)))  # the live recording is complete from its first command
    assert rep["identical"] and rep["divergence"] is None
    assert rep["replayed_commands"] == rep["recorded_commands"] == len(want)
    # the controller's last input is the last state sample of the demo's budget
    assert rep["inputs_end"] == pytest.approx(duration, abs=1e-9)
    assert rep["stale_at"] and rep["stale_at"][0] == pytest.approx(duration, abs=1e-9), rep["stale_at"]


@pytest.mark.timeout(420)
def test_over_ros_a_case3_demo_bag_gives_back_every_recorded_command(ros_procs, case3_bag, tmp_path):
    assert_every_command_back(ros_procs, case3_bag[0], tmp_path, 3.0)


def with_a_status_received_late(bag, out, topic: str = "/coil/status", after: int = 2):
    """`bag` copied to `out` (a directory of one MCAP file and its metadata.yaml) with one
    /coil/status logged as a recorder gets a sample that DDS lost and repaired: after the next
    `after` state batches, its publish time (when it was sent) kept. The status is the first one
    whose late arrival changes the commands that the controller's logic makes from the inputs
    in log order (the controller, which got it in time, made the recorded ones). Returns (the
    status's publish time [ns], the commands made in log order from the copy)."""
    import shutil

    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    (src,) = sorted(bag.glob("*.mcap"))
    with open(src, "rb") as fh:
        r = make_reader(fh)
        summary = r.get_summary()
        metadata = [(m.name, dict(m.metadata)) for m in r.iter_metadata()]
        msgs = [m for _s, _c, m in r.iter_messages(log_time_order=True)]
    names = {c.id: c.topic for c in summary.channels.values()}
    batches = [k for k, m in enumerate(msgs) if names[m.channel_id] == "/capsule/state_batch"]
    values, seq = controller_inputs(bag)
    recorded = [c[1:] for c in commands(bag)]
    assert [c[1:] for c in gate_commands(values, seq, greedy=False)] == recorded   # as sent, the same
    order = sorted((k for k, m in enumerate(msgs) if names[m.channel_id] == topic),
                   key=lambda k: msgs[k].publish_time)
    for k in order:
        later = [b for b in batches if b > k][:after]
        if len(later) < after:
            continue
        moved = list(msgs)
        late = moved.pop(k)
        at = later[-1]              # the last of the `after` batches, one index back after the pop
        moved.insert(at, type(late)(channel_id=late.channel_id, sequence=late.sequence,
                                    log_time=moved[at - 1].log_time, publish_time=late.publish_time,
                                    data=late.data))
        by_log = [(names[m.channel_id], m) for m in moved]
        got = [c[1:] for c in gate_commands(values, decoded(by_log), greedy=False)]
        if got != recorded:
            break
    else:
        raise AssertionError("no /coil/status of the bag changes the commands when it comes late")
    out.mkdir()
    with open(out / src.name, "wb") as fo:
        w = Writer(fo, compression=CompressionType.NONE)
        w.start(profile="ros2", library="test_replay_ros")
        for sc in summary.schemas.values():
            w.register_schema(sc.name, sc.encoding, sc.data)     # ids follow the source's: 1, 2, ...
        for c in sorted(summary.channels.values(), key=lambda c: c.id):
            w.register_channel(c.topic, c.message_encoding, c.schema_id, c.metadata)
        for m in moved:
            w.add_message(m.channel_id, m.log_time, m.data, m.publish_time, m.sequence)
        for name, data in metadata:
            w.add_metadata(name, data)
        w.finish()
    shutil.copy(bag / "metadata.yaml", out / "metadata.yaml")
    return late.publish_time, got


def decoded(by_log: list) -> list:
    from capsule_msgs.msg import CapsuleStateBatch, CoilDriverStatus, ControllerStatus
    from rclpy.serialization import deserialize_message
    types = {"/capsule/state_batch": CapsuleStateBatch, "/coil/status": CoilDriverStatus,
             "/controller/status": ControllerStatus}
    return [(t, deserialize_message(m.data, types[t])) for t, m in by_log if t in types]


@pytest.mark.timeout(420)
def test_over_ros_a_fold_train_demo_bag_gives_back_every_recorded_command_a_status_received_late_too(
        ros_procs, train_bag, tmp_path):
    """The fast fold train's bag, with one /coil/status that the recorder got late (as a sample
    DDS repaired: logged two batches after its place; test_the_replay_takes_the_inputs_in_the_
    order_they_were_sent shows that it matters): over ROS, the player plays the inputs in the
    order they were sent (--message-order sent) and every recorded command comes back."""
    late = tmp_path / "late"
    with_a_status_received_late(train_bag[0], late)
    assert_every_command_back(ros_procs, late, tmp_path, 3.5)


@pytest.mark.timeout(300)
def test_the_replay_takes_the_inputs_in_the_order_they_were_sent(train_bag, tmp_path):
    """A /coil/status received late by the recorder (logged after two later state batches; its
    publish time kept): the controller's logic fed in log order makes other commands than the
    controller did (the copy is chosen so), and `./capsule replay-controller`, which feeds the
    inputs in the order they were sent, gives back every recorded command."""
    from capsule_control.replay import replay

    late = tmp_path / "late"
    sent_ns, by_log = with_a_status_received_late(train_bag[0], late)
    recorded = [c[1:] for c in commands(late)]
    assert by_log != recorded and recorded == [c[1:] for c in commands(train_bag[0])]
    values, seq = controller_inputs(late)                       # as sent: the status in its place
    assert [c[1:] for c in gate_commands(values, seq, greedy=False)] == recorded
    rep = replay(late)
    assert rep["identical"] and rep["replayed_commands"] == rep["recorded_commands"] == len(recorded), rep


STALE_SENT_LATE = REPO_ROOT / "tests" / "fixtures" / "bags" / "stale_sent_late.mcap"


def test_a_stale_the_controller_sent_after_states_it_had_not_taken_is_replayed_after_its_stamp():
    """A real bag: a case 5 demo of a full `make test` (the other worker busy), its controller's
    inputs and outputs up to the command of 0.621 s. The simulator stalled and the controller went
    STALE on its wall-clock check at 0.260 s of model time, the last state it had taken; it sent
    that status 0.29 s later, after the simulator had sent its batches to 0.550 s, none of which
    it had taken. Fed at its place in the sent order, the stale comes 29 batches late, and once
    the state stream is back the commands leave the recorded 20 ms grid (command 28 at 0.551 s, recorded at
    0.561 s: the divergence this bag failed with). `./capsule replay-controller` applies it right
    after the state it is stamped with, and every recorded command comes back."""
    from mcap.reader import make_reader
    from capsule_msgs.msg import CapsuleStateBatch, ControllerStatus
    from rclpy.serialization import deserialize_message

    from capsule_control.replay import replay

    types = {"/capsule/state_batch": CapsuleStateBatch, "/controller/status": ControllerStatus}
    with open(STALE_SENT_LATE, "rb") as f:        # mcap's reader: publish time, not capsule_bag's
        sent = sorted((m.publish_time, ch.topic, deserialize_message(m.data, types[ch.topic]))
                      for _s, ch, m in make_reader(f).iter_messages(topics=list(types)))
    k = next(i for i, (_p, topic, m) in enumerate(sent)
             if topic == "/controller/status" and m.phase == ControllerStatus.PHASE_STALE)
    assert stamp_ns(sent[k][2]) == 260_000_000
    batches_before = [stamp_ns(m) for _p, topic, m in sent[:k] if topic == "/capsule/state_batch"]
    assert batches_before[-1] == 540_100_000      # the simulator had sent its batches to 0.5500 s
    values, seq = controller_inputs(STALE_SENT_LATE)
    at_its_place = gate_commands(values, seq, greedy=False)
    recorded = commands(STALE_SENT_LATE)
    first = next(i for i, (a, b) in enumerate(zip(at_its_place, recorded)) if a != b)
    assert first == 28 and (at_its_place[28][0], recorded[28][0]) == (551_000_000, 561_000_000)
    rep = replay(STALE_SENT_LATE)
    assert rep["identical"] and rep["stale_applied"] == 1, rep
    assert rep["replayed_commands"] == rep["recorded_commands"] == len(recorded) == 32, rep


def test_a_recorded_stale_is_due_after_its_stamp_in_its_own_run_after_a_simulator_reset():
    """StalePoints over a recording with a simulator reset (model time back to 0): the first
    run's STALE (stamped 300 ns) after its sample 300, the second run's (stamped 200 ns) after
    the second run's sample 200, not after the first run's 400 (a stamp of the second run
    is not reached by the first's)."""
    from capsule_control.feed import StalePoints
    from capsule_control.logic import Phase

    S, C, I = Phase.STALE, Phase.CRUISE, Phase.IDLE
    pts = StalePoints([(0, I, ""), (100, C, ""), (300, S, "a"), (300, S, "a again"), (0, I, "reset"),
                       (50, C, ""), (200, S, "b")], S)
    fed = [0, 100, 200, 300, 400, 500, 0, 100, 200, 300]
    assert [(t, pts.due(t)) for t in fed] == [
        (0, None), (100, None), (200, None), (300, "a"), (400, None), (500, None),
        (0, None), (100, None), (200, "b"), (300, None)]
    assert pts.rest() == 0


@pytest.mark.timeout(420)
def test_a_changed_parameter_gives_the_same_first_divergence_over_ros_as_offline(ros_procs, case3_bag, tmp_path):
    bag = case3_bag[0]
    p = ros_procs.start(["./capsule", "replay-controller", str(bag), "--json", "-p", "kick_time:=0.05"], name="offline")
    assert p.wait(timeout=120) == 1, p.output()
    offline = json.loads(p.lines[-1])["divergence"]
    rc, rep, out = over_ros(ros_procs, bag, tmp_path / "live", "-p", "kick_time:=0.05")
    assert rc == 1, out
    # config/controller.yaml's kick lasts 80 ms; with 50 ms the first kick command differs in
    # burst_time and nothing before it does: over ROS as offline
    assert (offline["field"], offline["recorded"], offline["replayed"]) == ("burst_time", 0.08, 0.05), offline
    assert rep["divergence"] == offline
    want, got = commands(bag), commands(tmp_path / "live")
    i = offline["index"]
    assert got[:i] == want[:i] and got[i][5] == 0.05 and want[i][5] == 0.08


def test_over_ros_refuses_a_missing_bag_with_exit_2(ros_procs, tmp_path):
    p = ros_procs.start(["./capsule", "replay-controller", str(tmp_path / "nope"), "--over-ros"], name="replay")
    assert p.wait(timeout=60) == 2
    assert "Traceback" not in p.output() and "nope" in p.output(), p.output()


# --- the player's start ---------------------------------------------------------------------------

def listen_raw(node, topic: str, cls) -> list[bytes]:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    got: list[bytes] = []
    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_ALL)
    node.create_subscription(cls, topic, lambda data: got.append(bytes(data)), qos, raw=True)
    return got


def recorded_raw(bag, topic: str) -> list[bytes]:
    from mcap.reader import make_reader
    out = []
    for f in sorted(bag.glob("*.mcap")):
        with open(f, "rb") as fh:
            out += [bytes(m.data) for _s, _c, m in make_reader(fh).iter_messages(topics=[topic])]
    return out


@pytest.mark.timeout(300)
def test_player_waits_for_a_named_node_that_subscribes_late_and_it_gets_the_bag_from_the_first_message(
        ros_procs, ros_client, case3_bag):
    from capsule_msgs.msg import CoilDriverStatus

    bag = case3_bag[0]
    want = recorded_raw(bag, "/coil/status")
    play = ros_procs.start(["./capsule", "play", str(bag), "--topics", "/coil/status",
                            "--wait-for-node", "capsule_test_client", "--node-timeout", "60"], name="player")
    # the player is up (its publisher is on the graph) and has played nothing: no subscriber of ours yet
    wait_until(lambda: ros_client.count_publishers("/coil/status") >= 1, timeout=60, what="the player's publisher")
    assert not any("PLAYING" in ln for ln in play.lines), play.output()
    got = listen_raw(ros_client, "/coil/status", CoilDriverStatus)
    assert play.wait(timeout=120) == 0, play.output()
    wait_until(lambda: len(got) >= len(want), timeout=10, what="every driver status")
    assert len(want) >= 150 and got == want     # 50 Hz for 3 s, from the first (seq 0)


@pytest.mark.timeout(180)
def test_player_short_of_a_named_node_or_a_topics_subscriber_count_plays_nothing_and_exits_1(
        ros_procs, ros_client, case3_bag):
    from capsule_msgs.msg import CoilDriverStatus

    bag = case3_bag[0]
    got = listen_raw(ros_client, "/coil/status", CoilDriverStatus)     # one subscriber
    p = ros_procs.start(["./capsule", "play", str(bag), "--topics", "/coil/status", "/clock",
                         "--min-subscribers", "/coil/status:=2", "--min-subscribers", "/clock:=0",
                         "--wait-for-subscribers", "10"], name="count")
    # 10 s: the time a new player's participant is given to discover this test's subscriber (3 s
    # was not enough once in a two-worker run: 0 of 2 seen); the count it reports is the point
    assert p.wait(timeout=60) == 1, p.output()
    assert "/coil/status has 1 of 2 subscribers after 10 s; nothing played" in p.output(), p.output()
    p = ros_procs.start(["./capsule", "play", str(bag), "--topics", "/coil/status",
                         "--wait-for-node", "capsule_nobody", "--node-timeout", "2"], name="node")
    assert p.wait(timeout=60) == 1, p.output()
    assert "node capsule_nobody was not subscribed and matched within 2 s on /coil/status; nothing played" \
        in p.output(), p.output()
    p = ros_procs.start(["./capsule", "play", str(bag), "--min-subscribers", "/nope:=1"], name="bad")
    assert p.wait(timeout=60) == 2 and "/nope is not a played topic" in p.output(), p.output()
    assert got == []


def test_min_subscribers_items_give_a_count_per_played_topic():
    from capsule_bag.play_options import subscriber_counts

    topics = ["/a", "/b"]
    assert subscriber_counts([], topics) == ({"/a": 1, "/b": 1}, False)
    assert subscriber_counts(["2"], topics) == ({"/a": 2, "/b": 2}, True)
    assert subscriber_counts(["2", "/b:=0"], topics) == ({"/a": 2, "/b": 0}, True)
    assert subscriber_counts(["/b:=3", "1"], topics) == ({"/a": 1, "/b": 1}, True)   # later items win
    for bad in ["x", "-1", "/a:=x", "/c:=1"]:
        with pytest.raises(ValueError):
            subscriber_counts([bad], topics)


# --- the controller: use_sim_time, and the status gate ----------------------------------------------

def controller_param(node, name: str):
    from rcl_interfaces.srv import GetParameters
    v = call(node, GetParameters, "/capsule_controller/get_parameters", GetParameters.Request(names=[name]),
             timeout=60).values[0]
    return v.bool_value


@pytest.mark.timeout(180)
@pytest.mark.parametrize("given, expected", [([], True), (["-p", "use_sim_time:=false"], False),
                                             (["-p", "use_sim_time:=true"], True),
                                             (["--ros-args", "-p", "use_sim_time:=false"], False)])
def test_controller_takes_use_sim_time_and_then_follows_clock_or_not(ros_procs, ros_client, given, expected):
    ctl = ros_procs.start(["./capsule", "control", *given], name="control")
    ctl.wait_for_line("controller ready", timeout=60)
    assert controller_param(ros_client, "use_sim_time") is expected
    # rclpy's time source subscribes to /clock exactly when use_sim_time is true
    subs = lambda: [i.node_name for i in ros_client.get_subscriptions_info_by_topic("/clock")]  # noqa: E731
    if expected:
        wait_until(lambda: "capsule_controller" in subs(), timeout=20, what="the controller on /clock")
    else:
        assert "capsule_controller" not in subs()
    assert ctl.stop() == 0


def test_controller_takes_a_param_dump_file_and_refuses_a_bad_use_sim_time(ros_procs, tmp_path):
    dump = tmp_path / "dump.yaml"      # what `./capsule param dump /capsule_controller` writes
    dump.write_text("/capsule_controller:\n  ros__parameters:\n    stall_speed: 0.003\n"
                    "    start_type_description_service: true\n    use_sim_time: true\n")
    p = ros_procs.start(["./capsule", "control", "--params", str(dump), "--check"], name="check")
    assert p.wait(timeout=60) == 0, p.output()
    p = ros_procs.start(["./capsule", "control", "-p", "use_sim_time:=maybe", "--check"], name="bad")
    assert p.wait(timeout=60) == 2
    assert "refused to start: invalid parameter use_sim_time = 'maybe': allowed true or false" in p.output()
    assert "Traceback" not in p.output()


def controller_inputs(bag) -> tuple[dict, list]:
    """The controller's recorded parameters and its inputs in the bag (topic, message), in the
    order they were sent (publish time: the order the controller got them, README "Recording and replay")."""
    from capsule_bag.reader import BagReader
    from capsule_msgs.msg import CapsuleStateBatch, CoilDriverStatus, ControllerStatus
    from rclpy.serialization import deserialize_message

    from capsule_control.replay import controller_values

    types = {"/capsule/state_batch": CapsuleStateBatch, "/coil/status": CoilDriverStatus,
             "/controller/status": ControllerStatus}
    return controller_values(bag)[0], [(raw.topic, deserialize_message(raw.data, types[raw.topic]))
                                       for raw in BagReader(bag).messages_by_time(set(types), order="sent")]


def gate_commands(values: dict, seq: list, greedy: bool) -> list[tuple]:
    """The controller's commands for the inputs `seq` through the node's gate and logic, the
    driver statuses offered in log order (greedy False: as the offline replay) or each as
    early as the node's executor can take it (greedy True: every status logged before the
    next batch is offered before this batch is stepped, as when the status subscription is
    served, or its queue taken, ahead of a batch waiting in the executor)."""
    from capsule_graph.ros_time import to_seconds
    from capsule_control.logic import Phase
    from capsule_control.node import DriverStatusGate, batch_samples, build_controller, command_due, driver_info

    ctrl = build_controller(values)
    gate = DriverStatusGate(ctrl.on_driver_status)
    out, last, t_cmd = [], None, -float("inf")
    offered: set[int] = set()
    for k, (topic, m) in enumerate(seq):
        if topic == "/coil/status" and k not in offered:
            gate.offer(to_seconds(m.header.stamp), driver_info(m))
        elif topic == "/controller/status" and m.phase == Phase.STALE and ctrl.phase != Phase.STALE:
            gate.flush()
            ctrl.on_stale(m.message)
            last = None
        elif topic == "/capsule/state_batch":
            if greedy:
                for j in range(k + 1, len(seq)):
                    if seq[j][0] == "/capsule/state_batch":
                        break
                    if seq[j][0] == "/coil/status":
                        gate.offer(to_seconds(seq[j][1].header.stamp), driver_info(seq[j][1]))
                        offered.add(j)
            for t, x_c, v_c in batch_samples(m, ctrl.cfg.state_rate):
                gate.before_state(t)
                cmd = ctrl.on_state(t, x_c, v_c)
                if command_due(cmd, last, t, t_cmd, ctrl.cfg.command_period):
                    out.append((round(t * 1e9), *(getattr(cmd, f) for f in FIELDS)))
                    last, t_cmd = cmd, t
    return out


@pytest.mark.timeout(300)
def test_the_status_gate_makes_the_commands_independent_of_which_input_topic_the_executor_serves_first(
        case3_bag, train_bag):
    for bag, _ in (case3_bag, train_bag):
        values, seq = controller_inputs(bag)
        in_order, greedy = gate_commands(values, seq, greedy=False), gate_commands(values, seq, greedy=True)
        assert len(in_order) > 100 and greedy == in_order
        assert [c[1:] for c in in_order] == [c[1:] for c in commands(bag)]
