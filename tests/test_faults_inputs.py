"""Bad input before anything starts (issues 12, 23): every subcommand's bad value is exit 2 with one
line naming it, no traceback, nothing left behind (README "Exit codes")."""
from __future__ import annotations

import math
from pathlib import Path

import pytest

from rosproc import call, ros_client  # noqa: F401  (fixture)



# --- one exit-code convention (README "Exit codes"): bad input or usage -> 2, one line, no traceback

BAD_INPUT = [
    ("unknown subcommand", ["nosuch"]),
    ("sim: YAML syntax error", ["sim", "--params", "{bad_yaml}"]),
    ("sim: file keyed to another node", ["sim", "--params", "{controller_file}"]),
    ("sim: out-of-range parameter", ["sim", "-p", "capsule.k:=-5.0"]),
    ("control: YAML syntax error", ["control", "--params", "{bad_yaml}", "--check"]),
    ("control: file keyed to another node", ["control", "--params", "{sim_file}", "--check"]),
    ("demo: unknown fold", ["demo", "--fold", "case9"]),
    ("demo: domain id out of range", ["demo", "--domain-id", "999"]),
    ("record: no topics", ["record"]),
    ("play: missing bag", ["play", "/nonexistent/bag"]),
    ("info: missing bag", ["info", "/nonexistent/bag"]),
    ("analyze: missing bag", ["analyze", "/nonexistent/bag"]),
    ("bag recover: missing file", ["bag", "recover", "/nonexistent/x.mcap"]),
    ("classify: missing option", ["classify", "--amplitude", "0.2"]),
    ("sweep: unknown kind", ["sweep", "bogus"]),
    ("continue: bad number", ["continue", "--frequency", "abc"]),
]


@pytest.mark.parametrize("what,argv", BAD_INPUT, ids=[w for w, _ in BAD_INPUT])
def test_bad_input_exits_2_with_one_clear_line(what, argv, tmp_path):
    import subprocess
    import sys
    (tmp_path / "bad.yaml").write_text("capsule_sim:\n  ros__parameters: [\n")
    (tmp_path / "ctl.yaml").write_text("capsule_controller:\n  ros__parameters:\n    settle_time: 0.3\n")
    (tmp_path / "sim.yaml").write_text("capsule_sim:\n  ros__parameters:\n    fold: case3\n")
    files = {"bad_yaml": tmp_path / "bad.yaml", "controller_file": tmp_path / "ctl.yaml", "sim_file": tmp_path / "sim.yaml"}
    argv = [a.format(**files) for a in argv]
    p = subprocess.run([sys.executable, str(Path(__file__).resolve().parent.parent / "tools" / "capsule_cli.py"), *argv],
                       capture_output=True, text=True, timeout=120)
    err = p.stderr + p.stdout
    assert p.returncode == 2, f"{what}: rc {p.returncode}\n{err}"
    assert "Traceback" not in err, err
    assert err.strip(), "refused without saying why"


# --- issue 23: one input check before anything starts: every listed bad value is exit 2 with
# --- one line naming it, no traceback, no directory left behind

BAD_VALUES = [
    # (what, argv, a word the line must hold); {out} is a directory that must not appear
    ("play --rate nan (hung for ever)", ["play", "{bag}", "--rate", "nan"], "--rate"),
    ("play --start-offset inf (OverflowError)", ["play", "{bag}", "--start-offset", "inf"], "--start-offset"),
    ("play --start-offset -5", ["play", "{bag}", "--start-offset", "-5"], "--start-offset"),
    ("play --rate inf", ["play", "{bag}", "--rate", "inf"], "--rate"),
    ("play --playback-duration nan", ["play", "{bag}", "--playback-duration", "nan"], "--playback-duration"),
    ("demo --duration -5", ["demo", "--duration", "-5", "-o", "{out}"], "--duration"),
    ("demo --duration nan", ["demo", "--duration", "nan", "-o", "{out}"], "--duration"),
    ("demo --duration inf", ["demo", "--duration", "inf", "-o", "{out}"], "--duration"),
    ("demo --duration 1e9", ["demo", "--duration", "1e9", "-o", "{out}"], "1e+07"),
    ("demo --external-coil nosuchdriver", ["demo", "--external-coil", "nosuchdriver", "-o", "{out}"], "nosuchdriver"),
    ("demo --view --view-port 70000", ["demo", "--view", "--view-port", "70000", "-o", "{out}"], "--view-port"),
    ("record --max-duration -1", ["record", "--suite", "--max-duration", "-1", "-o", "{out}"], "--max-duration"),
    ("record --flush-interval nan", ["record", "--suite", "--flush-interval", "nan", "-o", "{out}"], "--flush-interval"),
    ("record --stop-after -5 (exited 0 at once)", ["record", "--suite", "--stop-after", "-5", "-o", "{out}"],
     "--stop-after"),
    ("sim --params /nonexistent.yaml (exit 1)", ["sim", "--params", "/nonexistent.yaml"], "no such file"),
    ("sim --params DIR (exit 1, 'not found')", ["sim", "--params", "{dir}"], "a directory"),
    ("sim --duration nan", ["sim", "--duration", "nan"], "--duration"),
    ("coil --params DIR (rcl's parse location)", ["coil", "--params", "{dir}"], "a directory"),
    ("sweep --amplitude nan ('na' is not a number)",
     ["sweep", "crossing-probability", "--fold", "case3", "--amplitude", "nan", "--frequency", "45", "--samples", "3"],
     "'nan'"),
    ("sweep --amplitude 1e9 (np.float64 in the line)",
     ["sweep", "crossing-probability", "--fold", "case3", "--amplitude", "1e9", "--frequency", "45", "--samples", "3"],
     "= 1000000000.0: allowed [0, 10] N"),
    # a negative number after an option is its value (capsule_params.cli.NegativeValues): argparse
    # took '-3' for an option where the parser has one like it (topic pub -1), and '-1e9', '-inf'
    # everywhere, and said "expected one argument", naming neither
    ("topic pub -t -3 ('expected one argument')", ["topic", "pub", "/x", "std_msgs/msg/Empty", "-t", "-3"],
     "-t/--times: must be > 0: '-3'"),
    ("topic pub --rate -inf", ["topic", "pub", "/x", "std_msgs/msg/Empty", "--rate", "-inf"], "--rate: must be > 0: '-inf'"),
    ("demo --duration -1e9", ["demo", "--duration", "-1e9", "-o", "{out}"], "--duration: '-1e9': allowed (0, 1e+07] s"),
    ("sim --duration -inf", ["sim", "--duration", "-inf"], "--duration: '-inf': allowed [0, 1e+07] s"),
    ("play --rate -1e9", ["play", "{bag}", "--rate", "-1e9"], "--rate: '-1e9': allowed (0, 1000]"),
    ("record --max-duration -inf", ["record", "--suite", "--max-duration", "-inf", "-o", "{out}"],
     "--max-duration: '-inf': allowed [0, inf) s"),
    ("classify --amplitude -1e9", ["classify", "--amplitude", "-1e9", "--frequency", "30"],
     "amplitude = -1000000000.0: allowed [0, 10] N"),
    ("coil-check --node --timeout -inf (was accepted)", ["coil-check", "--node", "/coil/driver", "--timeout", "-inf"],
     "--timeout: '-inf': allowed (0, 3600] s"),
    ("sweep --amplitude -inf",
     ["sweep", "crossing-probability", "--fold", "case3", "--amplitude", "-inf", "--frequency", "45", "--samples", "3"],
     "--amplitude: '-inf'"),
]


@pytest.mark.parametrize("what,argv,needle", BAD_VALUES, ids=[w for w, _, _ in BAD_VALUES])
def test_a_bad_value_is_refused_before_anything_starts_in_one_line(what, argv, needle, tmp_path):
    import subprocess
    import sys
    bag = tmp_path / "run.mcap"
    bag.write_bytes(b"")   # never opened: the options are refused first
    (tmp_path / "adir").mkdir()
    out = tmp_path / "out"
    argv = [a.format(bag=bag, out=out, dir=tmp_path / "adir") for a in argv]
    p = subprocess.run([sys.executable, str(Path(__file__).resolve().parent.parent / "tools" / "capsule_cli.py"), *argv],
                       capture_output=True, text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    print(f"{what}: exit {p.returncode}: {p.stderr.strip()}")
    assert p.returncode == 2, f"{what}: rc {p.returncode}\n{p.stdout}{p.stderr}"
    assert len(lines) == 1 and needle in lines[0], (what, lines)
    assert "Traceback" not in p.stdout + p.stderr
    assert not out.exists(), f"{what}: left {out} behind"


def test_yaml_1_2_numbers_are_numbers_wherever_the_suite_reads_a_users_yaml():
    """PyYAML (YAML 1.1) reads 1e9 and 1.0e9 as strings: `service call /sim/step '{duration: 1e9}'`
    said "expected a number" and `param set ... real_time_factor 1.0e9` sent a string."""
    from capsule_inspect.convert import parse_yaml
    from capsule_params.cli import load_yaml, number
    assert load_yaml("{duration: 1e9, a: 1.0e9, b: -2E+3, c: 1e-3, d: 1.5, e: 12, f: .inf, g: abc}") == \
        {"duration": 1e9, "a": 1e9, "b": -2000.0, "c": 0.001, "d": 1.5, "e": 12, "f": math.inf, "g": "abc"}
    assert parse_yaml("{duration: 1e9}", "request") == {"duration": 1e9}
    assert [number(t) for t in ("1e9", "1.0e9", "-5", "abc")] == [1e9, 1e9, -5.0, None]
    assert math.isnan(number("nan")) and number("inf") == math.inf
