"""The coil driver conformance suite (`./capsule coil-check`, capsule_coil/conformance/), and the
serial_coil driver against a simulated amplifier process on a pseudo-terminal
(capsule_coil/amplifier_sim.py): every registered driver passes every check, two broken fixture
drivers (tests/fixtures/broken_coils.py) fail naming the check they break, and a lost amplifier
is a fault, never a hang."""
from __future__ import annotations

import json
import math
import re
import signal
import time
from pathlib import Path

import pytest

from capsule_coil import conformance
from capsule_coil.amplifier_sim import Amplifier
from capsule_coil.contract import CoilLimits, DriverState, Transition
from capsule_coil.drivers.serial import SerialCoil
from capsule_coil.registry import driver_class
from rosproc import _stat, wait_until

CHECKS = {"lifecycle", "activation_from_zero", "continuous_limit", "peak_budget", "band", "slew", "status",
          "refusal", "watchdog", "phase_continuity", "burst_phase", "burst_length", "response_lag", "tracking"}
FIXTURES = Path(__file__).parent / "fixtures" / "broken_coils.py"
LAB_COIL = Path(__file__).parent / "fixtures" / "lab_coil_package" / "my_lab_coil" / "__init__.py"


@pytest.mark.parametrize("name", ["sim", "rl_coil"])
def test_registered_driver_passes_every_check_in_process(name):
    rows = conformance.run_checks(driver_class(name))
    assert {r.check for r in rows} == CHECKS
    assert [(r.check, r.measured, r.detail) for r in rows if not r.passed] == []


def test_serial_coil_passes_every_check_against_the_simulated_amplifier(ros_procs):
    """`coil-check` starts the pty amplifier itself (lag, noise, 0.5 % garbled and 0.5 %
    missing replies, seeded) and stops it: the tracker proves it is gone."""
    p = ros_procs.start(["./capsule", "coil-check", "--driver", "serial_coil", "--set", "reply_timeout=0.05",
                         "--json"])
    assert p.wait(timeout=240) == 0, p.output()
    out = json.loads(p.output())
    assert out["driver"] == "serial_coil" and out["passed"] is True
    assert "simulated amplifier on /dev/pts/" in out["note"]
    assert {r["check"] for r in out["checks"]} == CHECKS
    assert all(r["passed"] for r in out["checks"])


@pytest.mark.parametrize("cls, broken", [("NoWatchdogCoil", "watchdog"), ("PhaseRestartCoil", "phase_continuity")])
def test_broken_driver_fails_the_check_it_breaks_and_only_that(ros_procs, cls, broken):
    p = ros_procs.start(["./capsule", "coil-check", "--driver", f"{FIXTURES}:{cls}"])
    assert p.wait(timeout=60) == 1, p.output()
    assert p.lines[-1] == f"coil-check: {len(CHECKS) - 1}/{len(CHECKS)} passed; FAILED: {broken}"
    row = next(line for line in p.lines if line.startswith(broken + " "))
    assert "FAIL" in row


def _lab_coil():
    import importlib.util
    spec = importlib.util.spec_from_file_location("my_lab_coil_fixture", LAB_COIL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.LagGainCoil


def test_a_gain_error_fails_exactly_the_tracking_check():
    """Issue 24's lab amplifier: a 15 ms lag and a gain of 0.97. Only `tracking` fails, with the
    gain as its measured figure (0.97 at every steady point, 3 % against the default 1 %): the
    continuous limit is judged against the driver's own steady output (0.97 x 0.2 N), refusal
    from where the output stood, response_lag around where it settles. At gain 0.99 with a
    declared tolerance of 2 % every check passes; at 0.97 with 2 % tracking still fails."""
    cls = _lab_coil()
    rows = conformance.run_checks(cls, {"gain": 0.97})
    assert {r.check for r in rows} == CHECKS
    assert [r.check for r in rows if not r.passed] == ["tracking"]
    tracking = next(r for r in rows if r.check == "tracking")
    assert "0.9700, 0.9700, 0.9700, 0.9700" in tracking.measured and "3.00 %" in tracking.measured
    limit = next(r for r in rows if r.check == "continuous_limit")
    assert "steady output for a 0.2 N command: 0.194 N" in limit.measured
    assert [r.check for r in conformance.run_checks(cls, {"gain": 0.99}, CoilLimits(calibration_tolerance=0.02))
            if not r.passed] == []
    assert [r.check for r in conformance.run_checks(cls, {"gain": 0.97}, CoilLimits(calibration_tolerance=0.02))
            if not r.passed] == ["tracking"]


def test_coil_check_sets_the_calibration_tolerance_and_driver_settings_by_name(ros_procs):
    """`--set` takes a limit (`calibration_tolerance`) or a driver setting, with or without its
    `coil.` / `coil.<driver>.` prefix."""
    p = ros_procs.start(["./capsule", "coil-check", "--driver", f"{LAB_COIL}:LagGainCoil", "--json",
                         "--set", "coil.my_lab_lag.gain=0.99", "--set", "coil.calibration_tolerance=0.02"])
    assert p.wait(timeout=60) == 0, p.output()
    out = json.loads(p.output())
    row = next(r for r in out["checks"] if r["check"] == "tracking")
    assert row["passed"] and "0.9900" in row["measured"] and "+-2 %" in row["limit"]


@pytest.mark.parametrize("argv, says", [
    (["--driver", "no_such_driver"], "--driver = 'no_such_driver'"),
    (["--driver", "sim", "--set", "inductance=1"], "coil.sim.inductance"),
    (["--driver", "rl_coil", "--set", "inductance=-1"], "coil.rl_coil.inductance = -1.0: allowed [1e-06, 10] H"),
    (["--driver", "tests/fixtures/missing.py:X"], "no file tests/fixtures/missing.py"),
    ([], "give --driver"),
    (["--timeout", "x"], "argument --timeout: 'x': allowed a number in (0, 3600] s"),
    (["--node", "--driver", "sim"], "--node checks the node's own driver and settings"),
])
def test_coil_check_bad_usage_exits_2_with_one_line(ros_procs, argv, says):
    p = ros_procs.start(["./capsule", "coil-check", *argv])
    assert p.wait(timeout=30) == 2
    assert len(p.lines) == 1 and says in p.lines[0], p.output()


def test_amplifier_sim_bad_option_exits_2_with_one_line(ros_procs):
    p = ros_procs.start(["./capsule", "amplifier-sim", "--drop", "2"])
    assert p.wait(timeout=30) == 2
    assert p.lines == ["capsule amplifier-sim: --drop = 2.0: allowed [0, 1]"]


# --- the simulated amplifier alone -------------------------------------------------------

def test_amplifier_current_follows_a_step_with_its_time_constant():
    """tau y' = s - y: a step of 2 A is at 2 (1 - 1/e) = 1.264241 A after one tau."""
    amp = Amplifier(tau=0.002, noise=0.0, rng=__import__("random").Random(0))
    assert amp.answer("EN 1") == "OK EN 1"
    assert amp.answer("SET 0 2 30 0").split()[2] == "0.000000000"
    words = amp.answer("MEAS? 0.002").split()
    assert float(words[2]) == pytest.approx(2 * (1 - math.exp(-1)), abs=1e-9)
    assert amp.answer("SET 0.002 nan 30 0").startswith("ERR")
    assert amp.answer("HELLO").startswith("ERR unknown request")


# --- serial_coil against the amplifier process -------------------------------------------

@pytest.fixture
def amplifier(ros_procs):
    def start(*args: str):
        p = ros_procs.start_python(["-m", "capsule_coil.amplifier_sim", *args])
        return p, p.wait_for_line(r"^PORT (\S+)", timeout=30).group(1)
    return start


def _active(port: str, **kw) -> SerialCoil:
    d = SerialCoil(CoilLimits(), port=port, **kw)
    for tr in (Transition.CONFIGURE, Transition.ACTIVATE):
        res = d.transition(tr)
        assert res.success, res.message
    return d


def test_serial_coil_reports_the_measured_current_through_the_calibration(amplifier, tmp_path):
    """0.2 N/A from the YAML: 0.1 N is sent as 0.5 A. The first 1 ms tick of the 5 N/s ramp asks
    s = 0.025 A rising at k = 25 A/s; the amplifier's lag (tau = 2 ms) gives
    y = s - k tau + k tau e^(-dt/tau) = 0.025 - 0.05 + 0.05 e^(-0.5) = 0.0053265 A, reported as
    0.2 N/A x y = 1.0653 mN."""
    _, port = amplifier("--noise", "0", "--garble", "0", "--drop", "0", "--tau", "0.002")
    cal = tmp_path / "amp.yaml"
    cal.write_text("newton_per_amp: 0.2\nmax_current: 2.0\n")
    d = _active(port, calibration=str(cal))
    sent: list[bytes] = []
    write = d._ser.write
    d._ser.write = lambda b: (sent.append(b), write(b))[1]
    assert d.command(0.1, 30.0, 0.0).accepted
    pieces = [p for t in range(1, 31) for p in d.update(t * 0.01)]
    y = 0.025 - 0.05 + 0.05 * math.exp(-0.5)
    assert pieces[0].t1 == pytest.approx(0.001) and pieces[0].amplitude1 == pytest.approx(0.2 * y, abs=1e-9)
    sets = [line.split() for line in b"".join(sent).decode().splitlines() if line.startswith("SET")]
    assert float(sets[-1][2]) == pytest.approx(0.5, abs=1e-9)          # 0.1 N / 0.2 N/A
    assert pieces[-1].amplitude1 == 0.1 and d.status().applied_amplitude == 0.1   # settled on it
    # a calibration whose amplifier cannot carry the peak limit (0.25 N / 0.2 N/A = 1.25 A > 1 A)
    cal.write_text("newton_per_amp: 0.2\nmax_current: 1.0\n")
    res = SerialCoil(CoilLimits(), port=port, calibration=str(cal)).transition(Transition.CONFIGURE)
    assert not res.success and "needs 1.25 A, above the amplifier's max_current 1 A" in res.message


def test_serial_coil_configure_fails_cleanly_without_a_device():
    res = SerialCoil(CoilLimits()).transition(Transition.CONFIGURE)
    assert not res.success and "coil.serial_coil.port is empty" in res.message and res.state == DriverState.UNCONFIGURED
    res = SerialCoil(CoilLimits(), port="/dev/no-such-tty").transition(Transition.CONFIGURE)
    assert not res.success and "/dev/no-such-tty" in res.message and res.state == DriverState.UNCONFIGURED


def test_serial_coil_retries_garbled_and_missing_replies(amplifier):
    _, port = amplifier("--seed", "5", "--garble", "0.1", "--drop", "0.1")
    # the driver's default reply_timeout (0.1 s), the real line's: a USB-serial adapter alone holds
    # a reply up to its 16 ms latency timer, and the amplifier here is a process a loaded machine
    # starves for tens of ms (0.02 s faulted it at load 7: four misses in a row)
    d = _active(port)
    assert d.command(0.15, 30.0, 0.0).accepted
    for t in range(1, 21):
        d.update(t * 0.01)
        d.command(0.15, 30.0, 0.0)
    assert d.garbled > 0 and d.missing > 0, (d.garbled, d.missing)
    assert d.state == DriverState.ACTIVE and d.status().applied_amplitude == 0.15


def test_serial_coil_sets_the_current_again_when_a_poll_finds_it_off(amplifier):
    """The amplifier's own watchdog (0.2 s of silence) drops its setpoint while the driver holds
    0.15 N; the next poll finds the current off and sets it again: 1.5 A (0.15 N / 0.1 N/A)."""
    _, port = amplifier("--garble", "0", "--drop", "0", "--noise", "0", "--watchdog", "0.2")
    d = _active(port)
    t = 0.0
    for _ in range(30):
        t += 0.01
        d.command(0.15, 30.0, 0.0)
        d.update(t)
    time.sleep(0.4)   # silence: the amplifier cuts (no assertion on time)
    for _ in range(5):
        t += 0.01
        d.command(0.15, 30.0, 0.0)
        d.update(t)
    w = d._exchange(f"MEAS? {t + 0.05:.9f}", d._reply_at(t + 0.05))
    assert float(w[2]) == pytest.approx(1.5, abs=1e-6) and d.state == DriverState.ACTIVE


@pytest.mark.parametrize("how", ["stopped", "killed"])
def test_serial_coil_faults_when_the_amplifier_is_lost(amplifier, how):
    """SIGSTOP: no reply, `retries` requests, then fault; SIGKILL: the port fails, fault at once.
    Either way update() returns (the test's own timeout guards a hang) and the amplitude goes
    to zero within fault_ramp_time."""
    proc, port = amplifier("--garble", "0", "--drop", "0")
    d = _active(port, retries=4)    # the default reply_timeout, 0.1 s (see above)
    d.command(0.2, 30.0, 0.0)
    d.update(0.1)
    assert d.status().applied_amplitude == 0.2
    proc.send_signal(signal.SIGSTOP if how == "stopped" else signal.SIGKILL)
    if how == "stopped":
        wait_until(lambda: (_stat(proc.pid) or ("?",))[0] == "T", timeout=10, what="amplifier stopped")
    else:
        proc.wait(timeout=10)
    sent = d.requests
    d.command(0.1, 30.0, 0.0)        # a change: the next tick talks to the amplifier
    pieces = d.update(0.3)
    if how == "stopped":
        proc.send_signal(signal.SIGCONT)
        assert d.requests - sent == 4
        assert d.fault_reason == f"serial: no valid reply from {port} to SET after 4 tries of 0.1 s"
    else:
        assert d.requests - sent <= 1   # the port fails at the flush or the write: no retries
        assert d.fault_reason.startswith(f"serial: {port}: ")
    assert d.state == DriverState.FAULT
    t_fault = next(p.t0 for p in pieces if p.amplitude1 < p.amplitude0)
    t_zero = next(p.t1 for p in pieces if p.amplitude1 == 0.0)
    assert t_zero - t_fault <= CoilLimits().fault_ramp_time + CoilLimits().tick + 1e-9
    assert not d.command(0.1, 30.0, 0.0).accepted


# --- --node: the same checks against a driver node over ROS ------------------------------

@pytest.mark.timeout(240)
def test_coil_check_node_mode_passes_against_a_serial_coil_node(ros_procs, amplifier):
    """`./capsule coil --driver serial_coil` (its own process, the pty amplifier behind it) on
    its monotonic clock; the boost window shortened by parameters (0.8 s in 4 s) so the run is
    short, and the suite judges against what the node reports as its limits."""
    _, port = amplifier()
    node = ros_procs.start(["./capsule", "coil", "--driver", "serial_coil", "-p", f"coil.serial_coil.port:={port}",
                            "-p", "coil.boost_window:=4.0", "-p", "coil.boost_time:=0.8"])
    node.wait_for_line(r"ready: driver serial_coil, namespace /coil", timeout=60)
    chk = ros_procs.start(["./capsule", "coil-check", "--node", "--json"])
    assert chk.wait(timeout=180) == 0, chk.output() + "\n--- node:\n" + node.output(tail=30)
    out = json.loads(chk.output())
    assert out["driver"] == "serial_coil" and out["mode"] == "node /coil" and f"port={port}" in out["note"]
    rows = {r["check"]: r for r in out["checks"]}
    assert set(rows) == CHECKS and all(r["passed"] for r in rows.values())
    boost = float(re.search(r"first boost ([\d.]+) s", rows["peak_budget"]["measured"]).group(1))
    assert 0.4 < boost <= 0.801   # the node's own 0.8 s budget (less the reserve), not the default 2 s
    assert node.stop() == 0


def test_coil_check_node_mode_without_a_node_exits_1_naming_it(ros_procs):
    p = ros_procs.start(["./capsule", "coil-check", "--node", "/nobody_here", "--timeout", "2"])
    assert p.wait(timeout=60) == 1
    assert p.lines == ["capsule coil-check: no coil driver node at /nobody_here (status, transition and "
                       "driver/get_parameters not all there after 2 s)"]
