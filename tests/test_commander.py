"""One commander for a coil driver (capsule_coil.commander, issue 23 case 8), without ROS: which
messages the gate admits, from the writer sequence numbers DDS gives each writer's samples (1,
2, 3, ...) and the number of writers matched. Over DDS: tests/test_faults_commander.py."""
from __future__ import annotations

from capsule_coil.commander import WINDOW, CommanderGate, refuse
from capsule_coil.contract import Command, send


def controller(n0: int, n: int) -> list[tuple[int, int]]:
    """(writer sequence number, message seq) of a suite controller's commands n0..n0+n-1: its
    first command is seq 0 and DDS sample 1."""
    return [(k + 1, k) for k in range(n0, n0 + n)]


def test_a_second_writer_started_later_is_refused_every_time_and_the_commander_never():
    g = CommanderGate()
    for p, s in controller(0, 150):            # the controller alone for 3 s at 50 Hz
        assert g.admit(p, s, writers=1)
    seen = {"ctl": 0, "intruder": 0}
    # then `topic pub` at the same rate: its writer counts from 1 again, its seq field stays 0
    for (p, s), q in zip(controller(150, 300), range(1, 301)):
        seen["ctl"] += g.admit(p, s, writers=2)
        seen["intruder"] += g.admit(q, 0, writers=2)
    assert seen == {"ctl": 300, "intruder": 0}
    assert g.refused == 300


def test_a_burst_from_an_intruder_does_not_take_the_lock():
    """2000 commands at once from a writer the gate has not locked onto (issue 23's burst; its
    seq fields as a client sets them: 0), also through the commander's window: none admitted,
    and the commander's next message still is."""
    g = CommanderGate()
    for p, s in controller(0, 3):
        assert g.admit(p, s, 1)
    assert not any(g.admit(q, 0, 2) for q in range(1, 2001))
    assert not any(g.admit(q, 7 * q, 2) for q in range(1, 2001))   # any seq that does not count with it
    assert g.admit(4, 3, 2) and g.refused == 4000


def test_the_commander_may_skip_up_to_the_window_a_keep_last_writer_overwrote():
    g = CommanderGate()
    assert g.admit(10, 9, 1) and g.admit(11, 10, 1)
    assert g.admit(11 + WINDOW, 10 + WINDOW, 2)         # skipped WINDOW - 1 samples: still the commander's
    assert not g.admit(11 + 3 * WINDOW, 10 + 3 * WINDOW, 2)   # far ahead: another writer's counter


def test_a_client_that_sends_one_seq_throughout_commands_while_alone():
    """A hand-written client or `topic pub` (seq 0 in every message) as the only commander:
    every message is its own, so every one is admitted; a second writer with the same habit then
    stays refused, the first one's window still followed."""
    g = CommanderGate()
    assert all(g.admit(q, 0, 1) for q in range(1, 40))
    assert not g.counting
    assert g.admit(40, 0, 2) and not g.admit(1, 0, 2) and g.admit(41, 0, 2)


def test_a_commander_that_left_is_replaced_by_the_one_writer_left():
    g = CommanderGate()
    for p, s in controller(0, 99):
        g.admit(p, s, 1)
    assert g.admit(1, 0, writers=1) and g.new_lock   # a restarted controller, alone on the topic
    assert g.admit(2, 1, writers=2) and not g.new_lock


def test_take_over_refuses_the_former_commander_and_locks_onto_the_next_writer():
    g = CommanderGate(commander="/capsule_controller")
    for p, s in controller(0, 50):
        g.admit(p, s, 1)
    assert g.take_over() == "/capsule_controller"
    assert not g.admit(51, 50, 2)   # the controller, still publishing
    assert g.admit(1, 0, 2)         # the user's `topic pub --take-over`: now the commander
    assert not g.admit(52, 51, 2) and g.admit(2, 0, 2)
    assert g.refused == 2


def test_a_refusal_reaches_the_driver_as_a_counted_reason_and_changes_nothing_else():
    from capsule_coil.contract import DriverState, Transition
    from capsule_coil.registry import make_driver, limits_and_settings
    lim, settings = limits_and_settings("sim", {})
    d = make_driver("sim", lim, settings)
    d.transition(Transition.CONFIGURE)
    d.transition(Transition.ACTIVATE)
    assert d.state == DriverState.ACTIVE
    g = CommanderGate(commander="/capsule_controller")
    reason = g.refusal(["/intruder"])
    refuse(d, reason)
    st = d.status()
    assert st.commands_refused == 1 and st.commands_accepted == 0
    assert "/intruder" in st.last_refusal and "/capsule_controller" in st.last_refusal
    assert st.target_amplitude == 0.0   # nothing applied
    assert send(d, Command(0.1, 50.0)).accepted


def test_intruders_are_said_once_each_and_counted():
    g = CommanderGate()
    assert g.note(["/a"]) == ["/a"]
    assert g.note(["/a", "/b"]) == ["/b"]
    assert g.note(["/a"]) == []
    assert g.intruders == {"/a": 3, "/b": 1}
