"""Facts written once: the Python tables the code uses agree with the `.msg` constants that
the wire carries (read here from the .msg files with a regular expression, not through rclpy),
and "crossed" is one function with one meaning."""
from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from rosproc import REPO_ROOT

MSG = REPO_ROOT / "capsule_msgs" / "msg"

# kernel constant -> HybridEvent.msg constant (the kernel's names are shorter)
KERNEL_EVENTS = {"EV_K1_BEGIN": "IMPACT_K1_BEGIN", "EV_K1_END": "IMPACT_K1_END",
                 "EV_K2_BEGIN": "IMPACT_K2_BEGIN", "EV_K2_END": "IMPACT_K2_END", "EV_STICK": "STICK",
                 "EV_SLIP_FWD": "SLIP_FORWARD", "EV_SLIP_BWD": "SLIP_BACKWARD", "EV_REVERSE": "REVERSE",
                 "EV_FOLD_BEGIN": "FOLD_CONTACT_BEGIN", "EV_FOLD_END": "FOLD_CONTACT_END",
                 "EV_FOLD_SEGMENT": "FOLD_SEGMENT"}


def msg_constants(path: Path, prefix: str = "") -> dict[str, int]:
    """`uint8 NAME=value` lines of a .msg file (prefix stripped), in file order."""
    out = {}
    for name, value in re.findall(r"^\s*u?int\d+\s+([A-Z][A-Z0-9_]*)\s*=\s*(\d+)", path.read_text(), re.M):
        if name.startswith(prefix):
            out[name[len(prefix):]] = int(value)
    return out


def test_msg_constant_parser_reads_the_files():
    modes = msg_constants(MSG / "CapsuleState.msg", "MODE_")
    events = msg_constants(MSG / "HybridEvent.msg")
    assert len(modes) == 18 and modes["CK1_VCP_CB"] == 9          # Table 3: 3 x 3 x 2 modes
    assert len(events) == 11 and events["FOLD_SEGMENT"] == 10


def test_model_mode_names_are_the_capsule_state_constants():
    from capsule_model import MODE_NAMES
    modes = msg_constants(MSG / "CapsuleState.msg", "MODE_")
    assert {name.replace("-", "_").upper(): i for i, name in enumerate(MODE_NAMES)} == modes


def test_kernel_mode_index_and_decode_agree_with_the_msg_names():
    """mode_index(h1, h2, slide, contact) lands on the constant whose name says the same."""
    from capsule_model import _kernel as K
    from capsule_model.dynamics import decode_mode
    modes = msg_constants(MSG / "CapsuleState.msg", "MODE_")
    for h1, h2, slide, contact in itertools.product((0, 1), (0, 1), (0, 1, -1), (0, 1)):
        if h1 and h2:
            continue                      # both springs at once cannot happen (g_1, g_2 > 0)
        name = "_".join(("CK1" if h1 else "CK2" if h2 else "NCK", {0: "VC0", 1: "VCP", -1: "VCN"}[slide],
                         "CB" if contact else "NCB"))
        m = int(K.mode_index(h1, h2, slide, contact))
        assert m == modes[name], name
        assert decode_mode(m) == (h1, h2, slide, contact), name


def test_event_codes_are_the_hybrid_event_constants():
    from capsule_model import EVENT_NAMES
    from capsule_model import _kernel as K
    events = msg_constants(MSG / "HybridEvent.msg")
    assert {getattr(K, k): events[v] for k, v in KERNEL_EVENTS.items()} == {events[v]: events[v]
                                                                            for v in KERNEL_EVENTS.values()}
    assert sorted(KERNEL_EVENTS.values()) == sorted(events)
    assert {n.upper(): i for i, n in enumerate(EVENT_NAMES)} == events


def test_bag_mode_labels_are_the_model_mode_names():
    from capsule_bag.msgdefs import mode_label
    from capsule_model import MODE_NAMES
    assert [mode_label(i) for i in range(len(MODE_NAMES))] == list(MODE_NAMES)
    assert mode_label(18) == "?18"


def test_controller_phases_and_driver_states_are_the_status_constants():
    from capsule_coil.contract import DriverState
    from capsule_control.logic import Phase
    assert {p.name: p.value for p in Phase} == msg_constants(MSG / "ControllerStatus.msg", "PHASE_")
    assert {s.name: s.value for s in DriverState} == msg_constants(MSG / "CoilDriverStatus.msg", "STATE_")


@pytest.mark.parametrize("x_c, expect", [
    ([0.0, 1.0, 2.0, 3.0], 2.0),            # first sample strictly beyond the far end (1.5)
    ([0.0, 1.5, 1.5, 1.6], 3.0),            # at the far end is not past it
    ([0.0, 1.0, 1.4, 1.0], None),           # never past
])
def test_crossed_is_the_first_sample_past_the_far_end(x_c, expect):
    from capsule_model.analysis import crossed
    assert crossed(np.arange(4.0), np.array(x_c), 1.5) == expect


def test_crossed_has_one_definition():
    """grep: one `def crossed` in the packages; the rest call it."""
    hits = [str(p.relative_to(REPO_ROOT)) for p in REPO_ROOT.glob("capsule_*/capsule_*/**/*.py")
            if re.search(r"^\s*def crossed\b", p.read_text(), re.M)]
    assert hits == ["capsule_model/capsule_model/analysis.py"]


def test_crossing_events_by_hand_two_folds_one_engagement():
    """Samples every 1 s; fold 1 on [2, 4] m, fold 2 on [6, 8] m. x_c enters fold 1 at t = 2,
    backs out at t = 4 (x 1.5), re-enters at 5, is past its far end at t = 7 (x 4.5), then a
    kick carries it over fold 2 too (past 8 at t = 9). The controller engaged at t = 4.5 (and
    earlier at 0.5, before the first episode) and cleared at 8.5: fold 1 takes the last
    engagement before its crossing, fold 2 none."""
    from capsule_model.analysis import crossing_events, format_crossing
    t = np.arange(11.0)
    x = np.array([0.0, 1.0, 2.5, 3.0, 1.5, 2.2, 3.9, 4.5, 7.0, 8.5, 9.0])
    contact = ((x >= 2) & (x < 4)) | ((x >= 6) & (x < 8))
    status = ([0.0, 0.5, 1.0, 4.5, 4.5, 8.5, 9.5],
              ["idle", "engaged", "crossing", "engaged", "crossing", "crossed", "cruise"])
    f1, f2 = crossing_events(t, x, [(2.0, 4.0), (6.0, 8.0)], contact, status, merge_gap=0.5)
    assert (f1.crossed_at, f1.engaged_at, f1.time_to_cross, f1.cleared_at) == (7.0, 4.5, 2.5, 8.5)
    assert [(e.begin, e.end, e.left) for e in f1.contact] == [(2.0, 4.0, "backward"), (5.0, 7.0, "forward")]
    assert (f2.crossed_at, f2.engaged_at, f2.time_to_cross, f2.cleared_at) == (9.0, None, None, None)
    assert [(e.begin, e.end, e.left) for e in f2.contact] == [(8.0, 9.0, "forward")]
    assert format_crossing(f1) == ("fold 1 (g_b 2000.00 mm, far end 4000.00 mm): engaged_at 4.500 s, "
                                   "crossed_at 7.000 s, time_to_cross 2.500 s, cleared_at 8.500 s; "
                                   "contact 2.0000..4.0000 s left backward; 5.0000..7.0000 s left forward")


def test_the_crossing_event_names_are_the_fields_and_the_readme_defines_each():
    from dataclasses import fields

    from capsule_model.analysis import CROSSING_EVENTS, FoldCrossing
    assert set(CROSSING_EVENTS) <= {f.name for f in fields(FoldCrossing)}
    readme = (REPO_ROOT / "README.md").read_text()
    section = readme[readme.index("### Crossing events"):]
    for name in CROSSING_EVENTS:
        assert f"`{name}`" in section, name


@pytest.mark.parametrize("env", [None, "/tmp/capsule-root-elsewhere"])
def test_repo_root_has_one_definition(env):
    """capsule_params.repo_root, the pure base's: $CAPSULE_ROOT, else the tree the file is in;
    the model, the controller and the bag code use that one (no other `def repo_root`)."""
    import os
    import subprocess
    import sys
    hits = [str(p.relative_to(REPO_ROOT)) for p in REPO_ROOT.glob("capsule_*/capsule_*/**/*.py")
            if re.search(r"^\s*def repo_root\b", p.read_text(), re.M)]
    assert hits == ["capsule_params/capsule_params/__init__.py"]
    code = ("from capsule_model.presets import repo_root as a; from capsule_control.params import repo_root as b; "
            "from capsule_bag.msgdefs import repo_root as c, REPO_ROOT; print(a(), b(), c(), REPO_ROOT)")
    e = {k: v for k, v in os.environ.items() if k != "CAPSULE_ROOT"}
    if env:
        e["CAPSULE_ROOT"] = env
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=e, cwd="/", timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == [env or str(REPO_ROOT)] * 4


def test_command_type_is_the_drivers_arguments_and_the_message_fields():
    """One excitation command: capsule_coil.contract.Command, whose fields are the driver's
    `command` arguments (in order: `send` passes them so) and ExcitationCommand.msg's fields."""
    import dataclasses
    import inspect

    from capsule_coil.contract import CoilDriver, Command, send
    from capsule_coil.drivers.sim import SimulatedCoil
    from capsule_control.logic import Command as ControllerCommand
    names = [f.name for f in dataclasses.fields(Command)]
    assert ControllerCommand is Command
    assert list(inspect.signature(CoilDriver.command).parameters)[1:] == names
    msg = re.findall(r"^\s*float64\s+(\w+)", (MSG / "ExcitationCommand.msg").read_text(), re.M)
    assert msg == names
    d = SimulatedCoil()
    assert "unconfigured" in send(d, Command(0.1, 45.0)).reason and d.refused == 1


def test_the_suite_nodes_qos_profiles_are_defined_once():
    """Every package of the suite takes its QoS profiles (lossless, control, command, clock,
    observer) and its adaptation to offered profiles from capsule_graph.qos: no other module
    builds a QoSProfile, so a recorder and its producers cannot drift apart (the same RELIABLE
    KEEP_ALL once stood in four files, the adaptation in three). The lossless profile keeps
    every sample for every reliable reader."""
    from rclpy.qos import HistoryPolicy, ReliabilityPolicy

    from capsule_graph import qos
    builders = sorted(str(f.relative_to(REPO_ROOT)) for f in REPO_ROOT.glob("capsule_*/capsule_*/**/*.py")
                      if "QoSProfile(" in f.read_text())
    assert builders == ["capsule_graph/capsule_graph/qos.py"]
    assert qos.LOSSLESS.history == HistoryPolicy.KEEP_ALL
    assert qos.LOSSLESS.reliability == ReliabilityPolicy.RELIABLE
    assert qos.COMMAND is qos.LOSSLESS and qos.CLOCK is qos.CONTROL


@pytest.mark.parametrize("offers, history, expect", [
    # (reliability, durability) of each publisher -> (reliability, durability, history) asked
    ([], "keep_all", ("RELIABLE", "VOLATILE", "KEEP_ALL")),
    ([("reliable", "volatile"), ("best_effort", "volatile")], "keep_all", ("BEST_EFFORT", "VOLATILE", "KEEP_ALL")),
    ([("reliable", "transient_local")], "keep_last", ("RELIABLE", "TRANSIENT_LOCAL", "KEEP_LAST")),
    ([("reliable", "transient_local"), ("reliable", "volatile")], "keep_last", ("RELIABLE", "VOLATILE", "KEEP_LAST")),
    ([("best_effort", "volatile")], "keep_all_if_reliable", ("BEST_EFFORT", "VOLATILE", "KEEP_LAST")),
    ([("reliable", "volatile")], "keep_all_if_reliable", ("RELIABLE", "VOLATILE", "KEEP_ALL")),
])
def test_qos_adaptation_pairs_with_every_offer(offers, history, expect):
    """rosbag2's rule: reliable unless one publisher is best effort, transient-local only if all
    are; the same from the graph's QoSProfiles and a bag's offered_qos_profiles dicts."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from capsule_graph.qos import adapted
    dicts = [{"reliability": r, "durability": d} for r, d in offers]
    profiles = [QoSProfile(depth=1, reliability=ReliabilityPolicy[r.upper()], durability=DurabilityPolicy[d.upper()])
                for r, d in offers]
    for given in (dicts, profiles):
        q = adapted(given, history=history)
        assert (q.reliability.name, q.durability.name, q.history.name) == expect


def test_the_suite_topics_are_listed_once():
    """No module but capsule_graph/topics.py writes a list of suite topics (a tuple, list, set
    or dict literal naming two or more of them): the recorder's, the demo's, the view's, the
    simulator's and the synthetic bag's lists are all read from the one table."""
    import ast

    from capsule_graph.topics import TOPICS
    names = {t.name for t in TOPICS} | {t.relative for t in TOPICS}
    hits = set()
    for f in REPO_ROOT.glob("capsule_*/capsule_*/**/*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            items = n.keys if isinstance(n, ast.Dict) else n.elts if isinstance(n, (ast.Tuple, ast.List, ast.Set)) else []
            named = [k.value for k in items if isinstance(k, ast.Constant) and k.value in names]
            if len(named) >= 2:
                hits.add(f"{f.relative_to(REPO_ROOT)}:{n.lineno}")
    assert sorted(h.split(":")[0] for h in hits) == ["capsule_graph/capsule_graph/topics.py"] * len(hits), sorted(hits)


def test_excitation_energy_of_a_linear_piece_by_hand():
    """A from 0 to 0.2 N over 1 s: the integral of (0.2 t)^2 dt = 0.04 / 3; constant 0.15 N for
    2 s: 0.045 N^2 s."""
    from capsule_analysis.replay_closed_loop import piece_energy
    assert piece_energy(0.0, 1.0, 0.0, 0.2) == pytest.approx(0.04 / 3, rel=1e-15)
    assert piece_energy(1.0, 3.0, 0.15, 0.15) == pytest.approx(0.045, rel=1e-15)
