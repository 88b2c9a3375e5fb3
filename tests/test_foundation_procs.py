"""The foundation's promises about processes and commands.

- a node process started by a test, and the processes it spawned, are gone after stop();
- the stop ladder escalates SIGINT -> SIGTERM -> SIGKILL for a process that ignores signals;
- the teardown check catches a process that escaped its process group;
- ./capsule --help lists every subcommand; ./capsule with an unknown one fails helpfully;
- `make setup` fails loudly, naming the package, when a pin cannot be had;
- the check before each ./capsule command is one quick listing until a file it reads changes;
- the ament_python packages import from their source tree (edits need no rebuild).
"""
from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import textwrap
from pathlib import Path

import pytest

from rosproc import REPO_ROOT, ProcessError, ProcessTracker, _alive, _stat

CAPSULE = str(REPO_ROOT / "capsule")

# A small rclpy node that also spawns a sleeping grandchild in its own process group.
NODE_WITH_CHILD = textwrap.dedent("""
    import signal, subprocess, sys, threading, rclpy
    from rclpy.signals import SignalHandlerOptions

    # Left running on purpose: the group signal of stop() must end it.
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])
    # Stopped the way the suite's nodes stop (sim_node, the coil driver node): rclpy's own
    # signal handler off, SIGINT/SIGTERM set a flag, the spin loop ends, a clean shutdown.
    # The ros2/examples pattern (rclpy's handler shuts the context down and Python raises
    # KeyboardInterrupt at any later bytecode) raced with rclpy.try_shutdown() in a full
    # make test: RCLError 'rcl_shutdown already called', exit 1.
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    node = rclpy.create_node("foundation_proc_test")
    print("READY", child.pid, flush=True)
    while not stop.is_set():
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
""")

IGNORES_SIGNALS = textwrap.dedent("""
    import signal, time
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    print("READY", flush=True)
    time.sleep(600)
""")

# Spawns a grandchild that leaves the process group (a daemon-like leak), then exits.
LEAKS_A_DAEMON = textwrap.dedent("""
    import subprocess, sys, time
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"],
                             start_new_session=True)
    print("READY", child.pid, flush=True)
    time.sleep(600)
""")


def ident(pid: int) -> tuple[int, int]:
    st = _stat(pid)
    assert st is not None, f"pid {pid} not running"
    return pid, st[3]


def test_stopped_node_and_its_children_are_gone(ros_procs) -> None:
    node = ros_procs.start_python(["-c", NODE_WITH_CHILD], name="node with child")
    grandchild = ident(int(node.wait_for_line(r"^READY (\d+)$", timeout=30).group(1)))
    leader = ident(node.pid)
    assert node.stop() == 0, node.output()
    assert not _alive(leader) and not _alive(grandchild)
    assert node.survivors() == []


def test_stop_escalates_to_sigkill_for_a_process_ignoring_signals(ros_procs) -> None:
    proc = ros_procs.start_python(["-c", IGNORES_SIGNALS], name="stubborn")
    proc.wait_for_line("^READY$", timeout=20)
    assert proc.stop(sigint_timeout=0.3, sigterm_timeout=0.3) == -signal.SIGKILL
    assert proc.survivors() == []


def test_teardown_check_catches_a_process_that_left_its_group() -> None:
    tracker = ProcessTracker()
    proc = tracker.start_python(["-c", LEAKS_A_DAEMON], name="leaker")
    daemon = ident(int(proc.wait_for_line(r"^READY (\d+)$", timeout=20).group(1)))
    try:
        with pytest.raises(ProcessError, match="outlived their test"):
            tracker.close()
    finally:
        if _alive(daemon):
            os.kill(daemon[0], signal.SIGKILL)
    assert not _alive(daemon)  # close() killed it before reporting


def run_capsule(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([CAPSULE, *args], capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL, cwd=REPO_ROOT)


def subcommand_names() -> list[str]:
    spec = importlib.util.spec_from_file_location("capsule_cli", REPO_ROOT / "tools" / "capsule_cli.py")
    assert spec and spec.loader
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    return list(cli.SUBCOMMANDS)


def test_capsule_help_lists_every_subcommand() -> None:
    res = run_capsule("--help")
    assert res.returncode == 0, res.stderr
    names = subcommand_names()
    assert names
    for name in names:
        assert f"  {name} " in res.stdout, f"{name} missing from:\n{res.stdout}"


def test_every_subcommands_help_is_its_usage_without_a_traceback() -> None:
    """`./capsule NAME --help` for every subcommand of the dispatcher, and for each kind of
    `sweep`: exit 0 and its usage on stdout. `sweep --help` was a traceback (argparse took
    "95 % interval" in a help text for a %-format)."""
    import sys
    from concurrent.futures import ThreadPoolExecutor

    argvs = [[n, "--help"] for n in subcommand_names()] + \
        [["sweep", kind, "--help"] for kind in ("bifurcation", "crossing-map", "crossing-probability")]

    def run(argv: list[str]) -> tuple[list[str], subprocess.CompletedProcess[str]]:
        return argv, subprocess.run([sys.executable, str(REPO_ROOT / "tools" / "capsule_cli.py"), *argv],
                                    capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL,
                                    cwd=REPO_ROOT)

    with ThreadPoolExecutor(4) as pool:
        for argv, res in pool.map(run, argvs):
            assert res.returncode == 0 and "Traceback" not in res.stdout + res.stderr, (argv, res.stderr)
            assert res.stdout.lstrip().startswith("usage:"), (argv, res.stdout[:300])


def test_capsule_unknown_subcommand_fails_naming_it_and_listing_the_real_ones() -> None:
    res = run_capsule("no-such-subcommand")
    assert res.returncode != 0
    assert "unknown subcommand 'no-such-subcommand'" in res.stderr
    assert "subcommands:" in res.stderr and subcommand_names()[0] in res.stderr


def test_capsule_runs_in_the_project_environment() -> None:
    env = {k: v for k, v in os.environ.items()
           if k not in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "PYTHONPATH", "LD_LIBRARY_PATH",
                        "AMENT_PREFIX_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE", "VIRTUAL_ENV")}
    env["PATH"] = "/usr/bin:/bin"
    code = ("import os, sys, capsule_msgs.msg, capsule_sim, capsule_control, capsule_bag, capsule_model, capsule_coil; "
            "print(sys.prefix, os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], "
            "os.environ['RMW_IMPLEMENTATION'], os.environ['NUMBA_CACHE_DIR'])")
    res = subprocess.run(["bash", "-c", f'source tools/env.sh && python -c "{code}"'],
                         capture_output=True, text=True, timeout=60, cwd=REPO_ROOT, env=env)
    assert res.returncode == 0, res.stderr
    prefix, rng, rmw, numba = res.stdout.split()
    assert Path(prefix) == Path(os.environ.get("CAPSULE_VENV", REPO_ROOT / ".venv"))
    assert (rng, rmw) == ("LOCALHOST", "rmw_fastrtps_cpp")
    assert numba == str(REPO_ROOT / ".cache" / "numba")


def _setup_processes() -> int:
    """Processes that one `tools/setup.sh --quiet` (what ./capsule runs first) executes, counted by strace."""
    out = REPO_ROOT / ".cache" / f"setup-strace-{os.getpid()}.txt"
    try:
        res = subprocess.run(["strace", "-f", "-qq", "-e", "trace=execve", "-o", str(out),
                              str(REPO_ROOT / "tools" / "setup.sh"), "--quiet"],
                             capture_output=True, text=True, timeout=120, cwd=REPO_ROOT)
        assert res.returncode == 0 and res.stdout == res.stderr == "", res.stdout + res.stderr
        return sum(1 for line in out.read_text().splitlines() if "execve(" in line and "ENOENT" not in line)
    finally:
        out.unlink(missing_ok=True)


@pytest.mark.skipif(shutil.which("strace") is None, reason="strace not installed")
def test_setup_check_is_one_quick_listing_until_a_file_it_reads_changes() -> None:
    """Nothing changed since the full check last passed: one listing (names, sizes, modification
    times) hashed once decides, 12 processes (strace: bash, 3 find, 2 sha256sum, cut ...). A
    package file with a new modification time, its content the same, makes the next check the
    full one (the content hashes of every package: more than 100 processes, no rebuild), and
    the one after that is quick again."""
    _setup_processes()                          # whichever it is: afterwards the key is saved
    assert _setup_processes() <= 12
    xml = REPO_ROOT / "capsule_msgs" / "package.xml"
    os.utime(xml)
    assert _setup_processes() > 100
    assert _setup_processes() <= 12


def test_setup_in_a_tree_with_nothing_built_gets_to_its_first_step(tmp_path: Path) -> None:
    """A fresh clone: no venv, no ros2_ws. The quick check lists what is there (nothing of the
    build) and setup goes on to its first step, which here names the missing interpreter (an
    earlier quick check ended the script there under set -e, exit 1 and not a word)."""
    (tmp_path / "tools").mkdir()
    for name in ("setup.sh", "requirements.in", "constraints.txt", "venv_hook.py"):
        shutil.copy2(REPO_ROOT / "tools" / name, tmp_path / "tools" / name)
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAPSULE_")}
    env["CAPSULE_PYTHON"] = str(tmp_path / "no-python3.11")
    res = subprocess.run(["bash", str(tmp_path / "tools" / "setup.sh")], capture_output=True, text=True,
                         timeout=60, env=env)
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == [
        f"setup: FAILED: {tmp_path / 'no-python3.11'} not found: CPython 3.11 is required (set CAPSULE_PYTHON)"], res.stderr


@pytest.mark.parametrize("pkg", ["capsule_model", "capsule_coil", "capsule_sim", "capsule_control", "capsule_analysis",
                                 "capsule_bag", "capsule_bringup"])
def test_python_packages_import_from_the_source_tree(pkg: str) -> None:
    """--symlink-install: the imported package is the repo's directory, so edits apply."""
    mod = importlib.import_module(pkg)
    assert Path(mod.__file__).resolve().parent == REPO_ROOT / pkg / pkg


def test_make_setup_fails_naming_a_pinned_package_that_cannot_be_had(tmp_path: Path) -> None:
    bogus = "numpy==0.0.999"
    for name in ("requirements.in", "constraints.txt"):
        text = (REPO_ROOT / "tools" / name).read_text()
        lines = [bogus if line.startswith("numpy==") else line for line in text.splitlines()]
        assert bogus in lines
        (tmp_path / name).write_text("\n".join(lines) + "\n")
    env = dict(os.environ, CAPSULE_VENV=str(tmp_path / "venv"),
               CAPSULE_REQUIREMENTS=str(tmp_path / "requirements.in"),
               CAPSULE_CONSTRAINTS=str(tmp_path / "constraints.txt"))
    res = subprocess.run(["make", "-s", "setup"], capture_output=True, text=True, timeout=240,
                         cwd=REPO_ROOT, env=env, stdin=subprocess.DEVNULL)
    out = res.stdout + res.stderr
    assert res.returncode != 0, out
    failure = [line for line in out.splitlines() if line.startswith("setup: ")]
    assert any("FAILED" in line for line in failure), out
    assert any(bogus in line for line in failure), out
    # The real tree was not touched.
    assert not (tmp_path / "venv" / ".capsule-deps.stamp").exists()
    shutil.rmtree(tmp_path / "venv", ignore_errors=True)
