"""`--domain-id N` on every ./capsule subcommand that joins a ROS graph (issue 24), one definition
in the dispatcher (tools/capsule_cli.py): checked the same way everywhere, and a node started
with it is on that domain and on no other."""
from __future__ import annotations

import importlib.util

import pytest
import yaml

from capsule_bringup.domains import allocate_domain_id
from rosproc import REPO_ROOT

CAPSULE = str(REPO_ROOT / "capsule")
_spec = importlib.util.spec_from_file_location("capsule_cli", REPO_ROOT / "tools" / "capsule_cli.py")
cli = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cli)


@pytest.mark.parametrize("argv, rest, domain", [
    (["--fold", "case3", "--domain-id", "7"], ["--fold", "case3"], 7),
    (["--domain-id=0", "bag"], ["bag"], 0),
    (["--domain-id", "3", "--domain-id", "232"], [], 232),            # the last one wins
    (["-p", "x:=1", "--", "--domain-id", "9"], ["-p", "x:=1", "--", "--domain-id", "9"], None),
    (["bag"], ["bag"], None),
])
def test_take_domain_id(argv, rest, domain):
    assert cli.take_domain_id(argv) == (rest, domain)


def test_every_graph_subcommand_has_the_option():
    assert {"sim", "control", "record", "play", "coil", "coil-check", "view"} <= cli.DOMAIN_SUBCOMMANDS
    assert cli.DOMAIN_SUBCOMMANDS | cli.OWN_DOMAIN_OPTION <= set(cli.SUBCOMMANDS)


@pytest.mark.parametrize("argv", [["sim"], ["control"], ["record", "--suite"], ["play", "bag"], ["coil"],
                                  ["coil-check", "--node"], ["view", "--live"], ["demo"], ["topic", "list"],
                                  ["node", "list"], ["param", "list", "/x"], ["service", "list"],
                                  ["lifecycle", "nodes"]])
@pytest.mark.parametrize("bad, says", [("233", "--domain-id 233: allowed 0..232"),
                                       ("x", "--domain-id 'x': not an integer")])
def test_a_bad_domain_id_is_one_line_exit_2(ros_procs, argv, bad, says):
    p = ros_procs.start([CAPSULE, *argv, "--domain-id", bad])
    assert p.wait(timeout=60) == 2, p.output()
    assert p.lines == [f"capsule {argv[0]}: {says}"], p.output()


@pytest.mark.timeout(180)
def test_a_node_started_with_domain_id_is_on_that_domain_only(ros_procs, ros_domain_id):
    """The coil driver node on another free domain D: `topic list --domain-id D` sees its
    /coil/status, this test run's own domain has none, and `topic echo --once --domain-id D`
    gets one of its statuses (driver sim, active). (coil-check --node ran its 14 checks here
    before, 24 s of the driver's wall-clock timers that test_coil_conformance runs against a
    node already; the dispatcher's one --domain-id is checked for every subcommand above.)"""
    other, lock = allocate_domain_id(exclude={ros_domain_id})
    try:
        node = ros_procs.start([CAPSULE, "coil", "--driver", "sim", "--activate", "--domain-id", str(other)])
        node.wait_for_line(r"ready: driver sim", timeout=60)
        there = ros_procs.start([CAPSULE, "topic", "list", "--domain-id", str(other)])
        assert there.wait(timeout=60) == 0, there.output()
        assert "/coil/status" in there.lines
        here = ros_procs.start([CAPSULE, "topic", "list"])
        assert here.wait(timeout=60) == 0, here.output()
        assert "/coil/status" not in here.lines
        echo = ros_procs.start([CAPSULE, "topic", "echo", "/coil/status", "--once", "--domain-id", str(other)])
        assert echo.wait(timeout=60) == 0, echo.output()
        (status,) = [d for d in yaml.safe_load_all(echo.output()) if d is not None]
        assert (status["driver"], status["state_label"]) == ("sim", "active"), status
        assert node.stop() == 0
    finally:
        lock.close()
