"""capsule_bringup.plan without ROS or launch: the children of a demo run (what the launch file
starts) and the run's account from their exits (what the launch does next, its closing line)."""
from __future__ import annotations

import pytest

from capsule_bringup.judge import BagCheck
from capsule_bringup.plan import (Child, DemoOptions, RunWatch, default_duration, demo_children, demo_start,
                                  parse_items)


def names(kids):
    return [k.name for k in kids]


def test_a_demo_starts_the_recorder_first_and_every_producer_waits_for_it():
    kids = demo_children(DemoOptions(), "/tmp/bag", 6.0)
    assert names(kids) == ["record", "sim", "control"]
    rec, sim, ctl = kids
    assert rec.role == "recorder" and "--linger" in rec.arguments and "--suite" in rec.arguments
    assert dict(sim.parameters)["wait_for_recorder"] == "capsule_recorder"
    assert ctl.arguments[:2] == ("--wait-for-recorder", "capsule_recorder")
    assert sim.ends_run and not ctl.ends_run
    # the simulator waits for both the recorder and the controller on the controller's input
    assert dict(sim.parameters)["required_subscribers"] == "2"
    assert dict(sim.parameters)["required_topics"] == "[capsule/state_batch, coil/status]"
    # launch's SIGTERM comes after the recorder's linger and the simulator's 10 s drain
    assert rec.stop_timeout > 30.0 and sim.stop_timeout > 10.0


def test_demo_options_become_the_same_parameters_as_capsule_demo_gives():
    o = DemoOptions(fold="case2", fast=True, external_coil="rl_coil", view=True, view_port=9000,
                    coil_params=(("coil.inductance", "0.02"),), sim_params=(("capsule.mu", "0.25"),),
                    controller_params=(("fixed_cruise", "true"),))
    kids = {k.name: k for k in demo_children(o, "b", 12.5)}
    assert list(kids) == ["record", "view", "coil", "sim", "control"]
    assert kids["view"].role == "observer" and kids["view"].arguments[-2:] == ("--fold", "case2")
    assert dict(kids["coil"].parameters) == {"driver": "rl_coil", "use_sim_time": "true",
                                            "coil.inductance": "0.02"}
    sim = dict(kids["sim"].parameters)
    assert (sim["fast"], sim["fast_max_lead"], sim["coil.driver"], sim["capsule.mu"], sim["duration"]) == \
        ("true", "0.01", "external", "0.25", "12.5")
    assert kids["control"].command() == [
        "ros2", "run", "capsule_control", "controller_node", "--wait-for-recorder", "capsule_recorder",
        "--recorder-timeout", "120", "--ros-args", "-p", "fixed_cruise:=true"]


def test_default_duration_is_two_and_a_half_seconds_plus_ten_per_fold():
    assert default_duration(1) == 12.5 and default_duration(3) == 32.5 and default_duration(0) == 12.5


def test_launch_argument_items_are_name_value_pairs_or_refused_by_name():
    assert parse_items("a:=1 b:=2", "p") == [("a", "1"), ("b", "2")]
    with pytest.raises(ValueError, match="sim_params: 'mu=0.3' is not NAME:=VALUE"):
        parse_items("mu=0.3", "sim_params")


def watch():
    return RunWatch(demo_children(DemoOptions(), "b", 6.0), t0=100.0)


def test_the_simulator_running_its_duration_ends_the_run_and_the_recorder_is_stopped_last():
    w = watch()
    assert w.exited("sim", 11, 0, 120.0, stopping=False) == ["shutdown"]
    # the controller stopped by the shutdown: now no producer is left, the recorder's 2nd SIGINT
    assert w.exited("control", 12, 0, 120.5, stopping=True) == ["stop_recorder"]
    assert w.exited("record", 10, 0, 121.0, stopping=True) == ["finish"]
    assert not w.failed
    assert w.verdict() == "run OK: sim ran its duration (sim (pid 11) exited with code 0 20.0 s after the start)"


def test_a_killed_controller_ends_the_run_and_is_named_in_the_verdict():
    w = watch()
    assert w.exited("control", 12, -9, 103.25, stopping=False) == ["shutdown"]
    assert w.exited("sim", 11, 0, 113.0, stopping=True) == ["stop_recorder"]
    assert w.exited("record", 10, 0, 114.0, stopping=True) == ["finish"]
    assert w.verdict() == "run FAILED: control (pid 12) killed by SIGKILL 3.2 s after the start"


def test_a_simulator_that_fails_ends_the_run_failed_and_a_late_failure_is_added():
    w = watch()
    assert w.exited("sim", 11, 1, 105.0, stopping=False) == ["shutdown"]
    w.exited("control", 12, 0, 105.5, stopping=True)
    w.exited("record", 10, 1, 106.0, stopping=True)     # e.g. the bag could not be closed
    assert w.verdict() == ("run FAILED: sim (pid 11) exited with code 1 5.0 s after the start; "
                           "record (pid 10) exited with code 1 6.0 s after the start when stopped")


def test_an_observer_may_die_without_ending_the_run():
    w = RunWatch(demo_children(DemoOptions(view=True), "b", 6.0), t0=0.0)
    assert w.exited("view", 9, 1, 2.0, stopping=False) == []
    assert w.notes == ["observer view (pid 9) exited with code 1 2.0 s after the start; the run goes on"]
    assert w.exited("sim", 11, 0, 20.0, stopping=False) == ["shutdown"]
    assert not w.failed


def test_a_ctrl_c_is_an_interrupted_run_and_a_bag_problem_fails_it_too():
    w = watch()
    w.shutdown("ctrl-c (SIGINT)", due_to_sigint=True)
    assert w.failed and w.verdict().startswith("run FAILED: interrupted")
    w2 = watch()
    w2.exited("sim", 11, 0, 120.0, stopping=False)
    w2.output("sim", 'SUMMARY {"node": "capsule_sim", "batches": 600, "state": 6001}\n')
    gap = BagCheck(lossless=False, problems=("/coil/status: 1 gap(s)",),
                   counts={"/capsule/state": 6001, "/capsule/state_batch": 600, "/capsule/events": 600})
    assert w2.verdict(w2.outcome(gap)) == \
        "run FAILED: the recorded bag fails its sequence check: /coil/status: 1 gap(s)"


def test_a_child_role_is_one_of_three():
    with pytest.raises(ValueError, match="role 'helper'"):
        Child("x", "p", "e", role="helper")


def test_the_watch_keeps_a_childs_summary_line_from_pieces_of_its_output():
    w = watch()
    w.output("sim", "[INFO] x\nSUMMARY {\"node\": \"capsule_sim\", \"st")
    assert w.summaries == {}
    w.output("sim", "ate\": 6001, \"batches\": 600}\nmore\n")
    assert w.summaries["sim"] == {"node": "capsule_sim", "state": 6001, "batches": 600}


def test_the_demo_starts_the_producers_first_and_with_a_driver_node_the_recorder_first():
    assert [names(g) for g in demo_start(demo_children(DemoOptions(view=True), "b", 6.0))] == \
        [["sim", "control"], ["view"], ["record"]]
    kids = demo_children(DemoOptions(external_coil="serial_coil", amplifier_sim=True), "b", 6.0)
    assert [names(g) for g in demo_start(kids)] == [["record"], ["amplifier"], ["coil"], ["sim", "control"]]
    # every child the demo waits for says when it is up; the liveliness watch covers the required nodes
    assert all(k.ready for k in kids)
    assert {k.name: k.node for k in kids if k.node} == {"record": "/capsule_recorder", "coil": "/coil/driver",
                                                          "control": "/capsule_controller"}


def test_the_demo_runs_the_very_executables_ros2_run_would_with_the_same_arguments():
    from capsule_bringup.demo import command_line
    for k in demo_children(DemoOptions(external_coil="rl_coil", view=True, fast=True,
                                       sim_params=(("capsule.mu", "0.25"),)), "/tmp/b", 6.0):
        argv = command_line(k)
        assert argv[0].endswith(f"/lib/{k.package}/{k.executable}"), argv
        assert argv[1:] == k.command()[4:]      # ros2 run PKG EXE ...
    amp = command_line(Child("amplifier", "capsule_coil", module="capsule_coil.amplifier_sim"))
    assert amp[1:] == ["-m", "capsule_coil.amplifier_sim"]
