"""A lab's coil driver package from outside the tree (issue 24): installed by the one documented
command, `./capsule coil install PATH`, then found everywhere a run looks for drivers, and put
back by setup when the venv lost it.

The package is tests/fixtures/lab_coil_package (the driver `my_lab_lag`: a 15 ms first-order lag
and a gain of 0.97), copied to a temporary directory outside the repository and installed from
there into this tree's venv; the record goes to a temporary file (CAPSULE_COIL_DRIVERS), so the
repository's own coil_drivers.txt is untouched. The module's teardown uninstalls it and proves
the registry no longer lists it.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rosproc import REPO_ROOT, lab_driver_lock, venv_lock

CAPSULE = str(REPO_ROOT / "capsule")
FIXTURE = Path(__file__).parent / "fixtures" / "lab_coil_package"
NAME = "my_lab_lag"
# Hang guards, not speed limits: `coil install` is ~6 s of CPU (a dozen interpreter starts, pip),
# which took 234 s of wall time at nice 10 beside two busy loops on the shared 2 cores.
# venv_writer: pip's writes (install, removal, setup's re-install) hold the venv exclusively
# (rosproc.venv_lock), so no test on the other worker runs a program of the venv meanwhile. In
# between, the lab's driver is in every process's parameter table, as in a lab's own venv: the
# other worker's tests run beside it (the whole suite passed with it installed, but for
# config/sim/default.yaml's test, which lists the installed drivers' settings: that one is
# marked no_lab_driver and waits, rosproc.lab_driver_lock). Holding the venv for the whole
# module instead kept the other worker waiting 35 s of a 584 s suite.
pytestmark = [pytest.mark.timeout(1500), pytest.mark.venv_writer]


def _run(argv: list[str], env: dict, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout, cwd=str(REPO_ROOT))


def _listed(env: dict) -> list[str]:
    r = _run([CAPSULE, "coil-check", "--list"], env)
    assert r.returncode == 0, r.stderr
    return r.stdout.split()


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    with lab_driver_lock(exclusive=True):
        yield from _lab(tmp_path_factory)


def _lab(tmp_path_factory):
    where = tmp_path_factory.mktemp("lab")
    pkg = where / "my_lab_coil"
    shutil.copytree(FIXTURE, pkg, ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
    assert REPO_ROOT not in pkg.resolve().parents
    env = dict(os.environ, CAPSULE_COIL_DRIVERS=str(where / "coil_drivers.txt"))
    assert NAME not in _listed(env)
    with venv_lock(exclusive=True):
        r = _run([CAPSULE, "coil", "install", str(pkg)], env)
    try:
        assert r.returncode == 0, r.stdout + r.stderr
        yield {"pkg": pkg, "env": env, "install": r, "record": where / "coil_drivers.txt"}
    finally:
        with venv_lock(exclusive=True):
            u = _run([CAPSULE, "coil", "uninstall", str(pkg)], env)
        assert u.returncode == 0, u.stdout + u.stderr
        assert NAME not in _listed(env)
        assert str(pkg) not in (where / "coil_drivers.txt").read_text()


def test_install_names_the_driver_and_records_the_path(lab):
    out = lab["install"].stdout
    assert f"driver {NAME} = my_lab_coil:LagGainCoil (distribution my-lab-coil) from {lab['pkg']}: " \
           "found by the registry" in out
    assert str(lab["pkg"]) in lab["record"].read_text().splitlines()
    shown = _run([CAPSULE, "coil", "installed"], lab["env"])
    assert shown.returncode == 0 and f"{lab['pkg']}: my-lab-coil; drivers {NAME}" in shown.stdout


def test_installed_driver_is_listed_and_found_in_process(lab):
    assert NAME in _listed(lab["env"])
    probe = ("from capsule_coil.registry import driver_class, make_driver, parameter_table;"
             "from capsule_coil.contract import CoilLimits;"
             f"d = make_driver('{NAME}', CoilLimits(), {{'gain': 0.99}});"
             f"t = parameter_table();"
             "print(type(d).__module__, d.gain, d.tau,"
             f" 'coil.{NAME}.response_time' in t, 'coil.serial_coil.response_time' in t)")
    r = _run([sys.executable, "-c", probe], lab["env"])
    assert r.returncode == 0, r.stderr
    # its settings are its own: coil.my_lab_lag.response_time beside serial_coil's, no clash
    assert r.stdout.split() == ["my_lab_coil", "0.99", "0.015", "True", "True"]


def test_installed_driver_at_gain_097_fails_exactly_tracking(lab):
    r = _run([CAPSULE, "coil-check", "--driver", NAME, "--json"], lab["env"])
    assert r.returncode == 1, r.stdout + r.stderr
    out = json.loads(r.stdout)
    assert [c["check"] for c in out["checks"] if not c["passed"]] == ["tracking"]
    r = _run([CAPSULE, "coil-check", "--driver", NAME, "--set", "gain=0.99",
              "--set", "calibration_tolerance=0.02"], lab["env"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.splitlines()[-1] == "coil-check: 14/14 passed"


def test_setup_reinstalls_a_recorded_package_the_venv_lost(lab):
    """What a new venv (make distclean; make setup) amounts to for the lab's package: gone from
    the venv, its record kept. tools/setup.sh installs it again, the same way."""
    env = lab["env"]
    with venv_lock(exclusive=True):
        r = _run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", "my-lab-coil"], env)
        assert r.returncode == 0, r.stderr
        assert NAME not in _listed(env)
        Path(os.environ.get("CAPSULE_VENV", REPO_ROOT / ".venv"), ".capsule-drivers.stamp").unlink(missing_ok=True)
        r = _run([str(REPO_ROOT / "tools" / "setup.sh")], env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"re-installing lab coil driver package {lab['pkg']}" in r.stderr
    assert NAME in _listed(env)


def test_driver_node_runs_the_installed_driver_with_its_own_settings(lab, ros_procs):
    """The node declares `coil.my_lab_lag.response_time` beside `coil.serial_coil.response_time`:
    setting the lab's leaves serial_coil's at its default (0.02 s); another driver's setting is
    refused, naming it."""
    node = ros_procs.start([CAPSULE, "coil", "--driver", NAME, "--activate",
                            "-p", f"coil.{NAME}.gain:=0.99", "-p", f"coil.{NAME}.response_time:=0.09"],
                           env=lab["env"])
    node.wait_for_line(rf"ready: driver {NAME}", timeout=60)
    got = {}
    for name in (f"coil.{NAME}.gain", f"coil.{NAME}.response_time", "coil.serial_coil.response_time"):
        p = ros_procs.start([CAPSULE, "param", "get", "/coil/driver", name, "--hide-type"], env=lab["env"])
        assert p.wait(timeout=60) == 0, p.output()
        got[name] = float(p.lines[-1])
    assert got == {f"coil.{NAME}.gain": 0.99, f"coil.{NAME}.response_time": 0.09,
                   "coil.serial_coil.response_time": 0.02}
    assert node.stop() == 0
    other = ros_procs.start([CAPSULE, "coil", "--driver", NAME, "-p", "coil.serial_coil.response_time:=0.5"],
                            env=lab["env"])
    assert other.wait(timeout=60) == 2
    assert "coil.serial_coil.response_time = 0.5" in other.output() and f"{NAME} driver" in other.output()


def test_a_driver_not_installed_says_how_to_install_one(ros_procs):
    for argv in ([CAPSULE, "coil", "--driver", "no_such_lab"], [CAPSULE, "coil-check", "--driver", "no_such_lab"],
                 [CAPSULE, "demo", "--external-coil", "no_such_lab"]):
        p = ros_procs.start(argv)
        assert p.wait(timeout=120) == 2, p.output()
        assert "./capsule coil install PATH" in p.output() and "Traceback" not in p.output(), p.output()


def test_install_refuses_what_is_not_a_driver_package(tmp_path, ros_procs):
    p = ros_procs.start([CAPSULE, "coil", "install", str(tmp_path / "nope")])
    assert p.wait(timeout=60) == 2 and "no such directory" in p.output()
    p = ros_procs.start([CAPSULE, "coil", "install", str(tmp_path)])
    assert p.wait(timeout=60) == 2 and "not a Python package" in p.output()


@pytest.mark.timeout(1500)
def test_demo_with_the_installed_driver_says_it_has_not_passed_coil_check(lab, ros_procs, tmp_path):
    """The demo runs the in-process checks with the driver node's settings before the run and
    says the result; the run itself (the driver node beside the simulator) is whole."""
    p = ros_procs.start([CAPSULE, "demo", "--external-coil", NAME, "--fold", "case3", "--duration", "3",
                         "--json", "-o", str(tmp_path / "bag")], env=lab["env"])
    rc = p.wait(timeout=1200)
    res = json.loads(p.lines[-1])
    assert rc == 0, p.output(tail=40)
    assert res["coil_check"]["passed"] is False and res["coil_check"]["failed"] == ["tracking"], res
    line = next(ln for ln in p.lines if ln.startswith(f"demo: coil driver {NAME}: coil-check"))
    assert "13/14 passed; FAILED: tracking" in line and "has NOT passed coil-check" in line
    assert res["lossless"] is True and res["zero_force_chunks"] == 0, res
    assert res["applied_until"] == pytest.approx(res["model_time"], abs=1e-9)
