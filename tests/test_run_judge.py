"""capsule_bringup.judge without ROS: a run judged from how its children ended, their SUMMARY
lines (written here by hand, with counts a reader can add up) and the bag check. Each case is
one the demo and the launch must tell apart: a clean run, a killed or frozen required part, a
dead observer, a second commander, zero-force chunks at the stop, a conflict, lost messages."""
from __future__ import annotations

from capsule_bringup.judge import BagCheck, Ended, judge

# A 6 s case-3 run: 1 kHz states (6001 with t = 0), a batch and an event array every 10 ms (600),
# the in-process coil's applied pieces per batch (600) and a status at 50 Hz of model time (301),
# a command every 20 ms (300) and 130 controller statuses.
SIM = {"node": "capsule_sim", "exit_code": 0, "model_time": 6.0, "state": 6001, "batches": 600,
       "applied": 600, "status": 301, "zero_force_chunks": 0, "zero_force_from": None, "conflict": "",
       "commander": "/capsule_controller", "commands_refused": 0, "intruders": {}}
CONTROL = {"node": "capsule_controller", "exit_code": 0, "commands": 300, "statuses": 130,
           "folds_crossed": 1, "phase": "stale"}
RECORD = {"node": "capsule_recorder", "exit_code": 0, "conflict": "", "closed": True}
COUNTS = {"/capsule/state": 6001, "/capsule/state_batch": 600, "/capsule/events": 600, "/coil/applied": 600,
          "/coil/status": 301, "/coil/command": 300, "/controller/status": 130}


def clean_ends(**changes: Ended) -> list[Ended]:
    ends = {"sim": Ended("sim", "producer", 0, 20.0, 11, asked=False, ends_run=True),
            "control": Ended("control", "producer", 0, 21.0, 12, asked=True),
            "record": Ended("record", "recorder", 0, 22.0, 10, asked=True)}
    ends.update(changes)
    return list(ends.values())


def summaries(**changes: dict) -> dict[str, dict]:
    return {"sim": SIM, "control": CONTROL, "record": RECORD, **changes}


def bag(**changes) -> BagCheck:
    return BagCheck(**{"counts": COUNTS, "model_time": 6.0, **changes})


def test_a_clean_run_passes_and_every_message_sent_is_accounted_for():
    o = judge(clean_ends(), summaries(), bag())
    assert o.ok and o.error is None and o.problems == ()
    # batches count the state batches and the event arrays alike (one of each per chunk)
    assert o.sent == COUNTS
    assert o.intruders == () and o.commands_refused == 0 and o.observers_ended == ()


def test_a_required_part_killed_mid_run_is_the_error_and_what_followed_comes_after():
    ends = clean_ends(control=Ended("control", "producer", -9, 3.3, 12, tail="[control] phase cruise"),
                      sim=Ended("sim", "producer", 1, 14.0, 11, asked=True, ends_run=True))
    o = judge(ends, summaries(), bag())
    assert o.error == "control (pid 12) killed by SIGKILL 3.3 s after the start (last output:\n[control] phase cruise)"
    # the simulator, stopped after it, exits 1 (its required subscriber did not take everything)
    assert o.problems[1] == "sim (pid 11) exited with code 1 14.0 s after the start when stopped"


def test_a_frozen_part_comes_first_and_its_kill_by_the_supervisor_is_not_a_second_failure():
    why = ("control froze: its liveliness on /capsule_controller/alive (lease 0.5 s) lapsed (model time "
           "1.780 s); stopped, or its loop stuck")
    ends = clean_ends(control=Ended("control", "producer", -9, 4.0, 12, asked=True),
                      sim=Ended("sim", "producer", 0, 4.6, 11, asked=True, ends_run=True))
    o = judge(ends, summaries(), bag(), frozen=[("control", why)])
    assert o.problems == (why,)


def test_a_lapse_after_an_interruption_comes_after_it():
    # the demo SIGTERMed mid-cruise: its orderly stop began at once, and the recorder's liveliness
    # lapsed while the controller drained (it then closed the bag whole and exited 0): the cause
    # is the interruption, which came first; the lapse is said, after it
    why = ("record froze: its liveliness on /capsule_recorder/alive (lease 1 s) lapsed (model time "
           "2.940 s): stopped, or its loop stuck")
    ends = clean_ends(sim=Ended("sim", "producer", 0, 12.0, 11, asked=True, ends_run=True))
    o = judge(ends, summaries(), bag(), interrupted="SIGTERM", lapsed=[("record", why)])
    assert o.problems == ("interrupted by SIGTERM", why + " (after the run's stop had begun)")


def test_an_observer_that_dies_is_noted_and_the_run_passes():
    ends = [*clean_ends(), Ended("view", "observer", -9, 3.0, 9)]
    o = judge(ends, summaries(), bag())
    assert o.ok and o.observers_ended == ("view (pid 9) killed by SIGKILL 3.0 s after the start",)


def test_a_second_commander_is_named_with_its_refused_commands():
    sim = {**SIM, "commands_refused": 56, "intruders": {"/capsule_test_client": 56}}
    # the bag's /coil/command holds the intruder's 56 beside the controller's 300: more than sent is no loss
    o = judge(clean_ends(), summaries(sim=sim), bag(counts={**COUNTS, "/coil/command": 356}))
    assert o.problems == ("a second commander on /coil/command: /capsule_test_client published beside the "
                          "commander /capsule_controller; 56 command(s) refused",)
    assert o.intruders == ("/capsule_test_client",) and o.commands_refused == 56


def test_a_driver_node_killed_leaves_zero_force_chunks_counted_at_the_stop():
    # chunks of 10 ms: the driver's last piece ended at 2.84 s, the run at 2.85 s
    sim = {**SIM, "external_coil": True, "model_time": 2.85, "zero_force_chunks": 1, "zero_force_from": 2.84,
           "state": 2851, "batches": 285, "applied_until": 2.84}
    sim.pop("applied"), sim.pop("status"), sim.pop("commander"), sim.pop("commands_refused"), sim.pop("intruders")
    coil = {"node": "driver", "exit_code": 0, "applied": 284, "status": 150, "commander": "/capsule_controller",
            "commands_refused": 0, "intruders": {}}
    counts = {**COUNTS, "/capsule/state": 2851, "/capsule/state_batch": 285, "/capsule/events": 285,
              "/coil/applied": 284, "/coil/status": 150}
    ends = [Ended("record", "recorder", 0, 9.0, 10, asked=True), Ended("coil", "producer", -9, 3.0, 13),
            Ended("sim", "producer", 0, 8.0, 11, asked=True, ends_run=True),
            Ended("control", "producer", 0, 8.5, 12, asked=True)]
    o = judge(ends, summaries(sim=sim, coil=coil), bag(counts=counts, model_time=2.85, applied_until=2.84),
              external_coil=True)
    assert o.error == "coil (pid 13) killed by SIGKILL 3.0 s after the start"
    assert o.zero_force_chunks == 1
    assert o.problems[1:] == (
        "the simulator integrated 1 chunk(s) at zero force from t = 2.84 s: the driver node's pieces did not "
        "come within its watchdog horizon",
        "/coil/applied on record ends at t = 2.84 s, the run at 2.85 s: the driver's last pieces are not in the bag")


def test_zero_force_chunks_alone_fail_a_run_with_a_driver_node_only():
    sim = {**SIM, "zero_force_chunks": 3, "zero_force_from": 1.5}
    assert judge(clean_ends(), summaries(sim=sim), bag(applied_until=6.0), external_coil=True).problems == (
        "the simulator integrated 3 chunk(s) at zero force from t = 1.5 s: the driver node's pieces did not "
        "come within its watchdog horizon",)
    # the in-process coil applies whatever it integrates: the count is not a failure there
    assert judge(clean_ends(), summaries(sim=sim), bag()).ok


def test_a_conflict_said_by_a_child_fails_the_run_in_its_words():
    text = ("CONFLICT: 2 publishers of /coil/status on ROS_DOMAIN_ID=84 (/capsule_sim, /other): another "
            "coil driver serves this domain")
    # the recorder says it, and exits 1 when stopped: the conflict is the cause, named first
    o = judge(clean_ends(record=Ended("record", "recorder", 1, 22.0, 10, asked=True)),
              summaries(record={**RECORD, "conflict": text}), bag())
    assert o.problems == (text, "record (pid 10) exited with code 1 22.0 s after the start when stopped")
    # a simulator that found another simulator ends the run itself, exit 1: still the conflict first
    sim_text = "CONFLICT: 2 publishers of /capsule/state on ROS_DOMAIN_ID=84 (/capsule_sim, /capsule_sim)"
    o = judge(clean_ends(sim=Ended("sim", "producer", 1, 2.0, 11, ends_run=True)),
              summaries(sim={**SIM, "conflict": sim_text}), None)
    assert o.problems == (sim_text, "sim (pid 11) exited with code 1 2.0 s after the start")


def test_a_sequence_gap_and_a_lost_tail_are_both_lost_messages():
    o = judge(clean_ends(), summaries(), bag(lossless=False, problems=("/coil/status: 1 gap(s), first 10 -> 12",),
                                             counts={**COUNTS, "/coil/status": 300}))
    assert o.problems[0] == "the recorded bag fails its sequence check: /coil/status: 1 gap(s), first 10 -> 12"
    # a tail the recorder never got has no gap: only the senders' counts show it
    o = judge(clean_ends(), summaries(), bag(counts={**COUNTS, "/capsule/state": 5994, "/coil/command": 91}))
    assert o.problems == ("the bag does not hold every message the run's nodes sent: /capsule/state 5994 of "
                          "6001, /coil/command 91 of 300",)


def test_an_interrupted_run_says_so_and_an_unreadable_bag_or_a_missing_summary_fail_it():
    ends = clean_ends(sim=Ended("sim", "producer", 0, 5.0, 11, asked=True, ends_run=True))
    assert judge(ends, summaries(), bag(), interrupted="SIGTERM").problems == ("interrupted by SIGTERM",)
    assert judge(clean_ends(), summaries(), BagCheck(error="bag /tmp/b: no recorded state")).problems == \
        ("bag /tmp/b: no recorded state",)
    no_sim = {"control": CONTROL, "record": RECORD}
    assert judge(clean_ends(), no_sim, bag()).problems == \
        ("the simulator left no SUMMARY line: what it sent is unknown",)


def test_what_the_supervisor_saw_comes_before_the_exits_it_caused():
    ends = clean_ends(record=Ended("record", "recorder", -15, 61.0, 10, asked=True))
    o = judge(ends, summaries(), None, stuck=["record did not print 'READY' in 60 s"])
    assert o.problems == ("record did not print 'READY' in 60 s",
                          "record (pid 10) killed by SIGTERM 61.0 s after the start when stopped")


def test_a_driver_fault_before_the_runs_end_fails_it_and_one_at_the_end_is_its_stop():
    # the in-process coil's watchdog fired at 0.7 s of the 6 s (a fast-mode simulator that ran past
    # a starved controller): the coil stopped driving, whatever the bag and the exits say
    faulted = {**CONTROL, "driver_faults": [[0.7, "watchdog: no command for 0.5 s"]]}
    o = judge(clean_ends(), summaries(control=faulted), bag())
    assert o.error == ("the coil driver faulted at t = 0.700 s of the run's 6 s (watchdog: no command "
                       "for 0.5 s): the coil stopped driving mid-run")
    # a driver node's watchdog after the simulator stopped: the controller's last state is the run's last
    at_end = {**CONTROL, "driver_faults": [[6.0, "watchdog: no command for 0.5 s"]]}
    assert judge(clean_ends(), summaries(control=at_end), bag()).ok
    # in fault before any state reached the controller
    o = judge(clean_ends(), summaries(control={**CONTROL, "driver_faults": [[None, "overcurrent"]]}), bag())
    assert o.error == "the coil driver faulted at the start of the run's 6 s (overcurrent): the coil stopped driving mid-run"
