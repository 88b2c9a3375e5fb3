"""capsule_graph, the suite's ROS glue defined once: the topic table against the .msg files,
the ROS-argument split every node executable uses, the summary line, the exit-code names."""
from __future__ import annotations

import re
import signal

import pytest

from rosproc import REPO_ROOT


def test_every_counted_topic_has_its_counter_field_in_the_message():
    """A topic's `counter` is a field of its message type (the recorder's loss check reads it):
    read from the .msg file, not through rclpy."""
    from capsule_graph.topics import TOPICS
    for t in TOPICS:
        pkg, _, typ = t.type.split("/")
        if pkg != "capsule_msgs":
            assert t.counter is None, t.name       # /clock: rosgraph_msgs, no sequence number
            continue
        fields = re.findall(r"^\s*[\w/]+(?:\[\d*\])?\s+(\w+)", (REPO_ROOT / pkg / "msg" / f"{typ}.msg").read_text(), re.M)
        assert t.counter in fields, f"{t.name}: {t.counter} not a field of {t.type}"


def test_the_tables_derived_lists():
    from capsule_graph import topics as T
    assert T.SUITE_TOPICS["/coil/applied"] == "capsule_msgs/msg/CoilApplied"
    assert "/coil/command" not in T.UNIQUE_TOPICS and "/clock" not in T.UNIQUE_TOPICS
    assert T.required_topics() == ["/capsule/state", "/capsule/state_batch", "/capsule/events", "/coil/command",
                                   "/coil/status", "/coil/applied", "/controller/status"]
    assert "/capsule/state" not in T.required_topics(per_sample_state=False)
    assert T.COIL_STATUS.relative == "coil/status" and T.COIL_STATUS.leaf == "status"


@pytest.mark.parametrize("argv, own, ros", [
    (["-o", "x", "--suite"], ["-o", "x", "--suite"], []),
    (["-o", "x", "--ros-args", "-p", "a:=1", "--log-level", "debug"], ["-o", "x"],
     ["--ros-args", "-p", "a:=1", "--log-level", "debug"]),
    # a `--` ends the ROS block; our options may follow it (as rcl reads them)
    (["--ros-args", "-r", "__node:=rec", "--", "--suite", "--ros-args", "-p", "b:=2"], ["--suite"],
     ["--ros-args", "-r", "__node:=rec", "--ros-args", "-p", "b:=2"]),
])
def test_ros_arguments_are_split_from_the_nodes_own(argv, own, ros):
    from capsule_graph.args import split
    assert split(argv) == (own, ros)


def test_ros_parameters_are_read_in_order():
    from capsule_graph.args import parameters
    files, items = parameters(["--ros-args", "-p", "kick_time:=0.05", "--params-file", "/x.yaml",
                               "--param", "fixed_cruise:=true", "-r", "a:=b"])
    assert files == ["/x.yaml"]
    assert items == [("kick_time", "0.05"), ("fixed_cruise", "true")]


def test_a_summary_line_round_trips(capsys):
    from capsule_graph.log import parse_summary, summary
    summary("capsule_sim", zero_force_chunks=3, model_time=2.85)
    line = capsys.readouterr().out.strip()
    assert line.startswith("SUMMARY {")
    assert parse_summary("[sim] " + line) == {"node": "capsule_sim", "zero_force_chunks": 3, "model_time": 2.85}
    assert parse_summary("SUMMARY of nothing") is None


def test_a_publisher_whose_node_has_left_is_named_so_not_by_rmws_placeholders():
    """rmw reports `_NODE_NAMESPACE_UNKNOWN_` / `_NODE_NAME_UNKNOWN_` for an endpoint whose node
    has been destroyed while its process (participant) lives on: the recorder's --linger line
    and the CONFLICT line say so in words (they printed the placeholders before)."""
    from capsule_graph.handshake import LEFT_NODE, node_path
    assert node_path("/", "capsule_sim") == "/capsule_sim"
    assert node_path("/lab", "capsule_sim") == "/lab/capsule_sim"
    assert node_path("_NODE_NAMESPACE_UNKNOWN_", "_NODE_NAME_UNKNOWN_") == LEFT_NODE
    assert node_path("/", "_NODE_NAME_UNKNOWN_") == LEFT_NODE
    assert "UNKNOWN" not in LEFT_NODE


def test_exit_codes_follow_the_convention():
    from capsule_graph import exits
    assert (exits.OK, exits.FAILED, exits.BAD_INPUT) == (0, 1, 2)
    assert exits.INTERRUPTED == 128 + signal.SIGINT == 130
    assert exits.TERMINATED == 128 + signal.SIGTERM == 143


def test_a_request_keeps_its_first_answer_and_wakes_its_waiter():
    from capsule_graph.request import Request
    woken = []
    r = Request("step", duration=0.5)
    r.wake = lambda: woken.append(1)
    assert r.args == {"duration": 0.5} and not r.wait(0.0)
    assert r.finish("stepped") and not r.finish("again")
    assert r.result == "stepped" and r.wait(0.0) and woken == [1]


def test_an_awaited_request_not_taken_in_time_is_answered_busy():
    """The coroutine form: each resumption is one executor wake-up; past the timeout a request
    the owner has not taken (withdraw -> True) gets the busy answer, one it took is waited for."""
    from capsule_graph.request import Request
    r = Request("pause")
    r.timeout, r.busy = 0.0, "busy"
    it = r.__await__()
    try:
        next(it)
    except StopIteration as stop:
        assert stop.value is r
    assert r.result == "busy"
    taken = Request("pause")
    taken.timeout, taken.withdraw = 0.0, lambda _r: False       # the owner has it
    it = taken.__await__()
    next(it)
    next(it)                                                     # still waiting, not busy
    taken.finish("done")
    try:
        next(it)
    except StopIteration:
        pass
    assert taken.result == "done"
