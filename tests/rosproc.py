"""Child processes for tests: start them in the project env, wait for their output, stop them,
and prove that nothing they started outlives the test.

Every process started here gets its own session and process group (so a signal reaches the
node and whatever it spawned), stdout and stderr merged into one pipe read by a thread, and
the test environment of conftest.py (ROS_DOMAIN_ID of this test run,
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ...), inherited from os.environ.

Use the `ros_procs` fixture (conftest.py makes it available to every test):

    def test_sim_answers(ros_procs):
        sim = ros_procs.start_python(["-m", "capsule_sim.sim_node", "--ros-args", "-p", "rate:=100.0"])
        sim.wait_for_line(r"simulator ready", timeout=30)   # regex, searched in each line
        ...                                                 # talk to it over ROS
        assert sim.stop() == 0                              # SIGINT -> SIGTERM -> SIGKILL

    def test_cli(ros_procs):
        p = ros_procs.start(["./capsule", "record", "--duration", "2"])  # any argv, cwd = repo
        assert p.wait(timeout=20) == 0, p.output()

At teardown the fixture stops whatever is still running, then asserts that every process it
started, every member of their process groups and every descendant seen while they ran is
gone (survivors are SIGKILLed and reported, so a leaking node fails its test).

`RosProcess` API: `wait_for_line(pattern, timeout) -> re.Match` (raises `ProcessError` with
the output so far if the process exits or the timeout passes first), `lines` / `output()`,
`stop(sigint_timeout=5, sigterm_timeout=3, sigkill_timeout=3) -> returncode`,
`wait(timeout)`, `alive`, `pid`, `returncode`, and `send_signal(sig)` (to the whole group).
Output lines are kept in memory; print what you need to assert on, not megabytes.

A node should exit 0 on SIGINT, promptly (stop() gives it 5 s before SIGTERM). On SIGINT rclpy
shuts its context down, so spin() raises ExternalShutdownException, and Python also raises
KeyboardInterrupt at some later bytecode, possibly inside your `finally`. So catch
KeyboardInterrupt outermost, as ros2/examples do:

    def main(argv=None):
        rclpy.init(args=argv)
        try:
            rclpy.spin(MyNode())
        except ExternalShutdownException:
            pass
        finally:
            rclpy.try_shutdown()

    if __name__ == "__main__":
        try:
            main()
        except KeyboardInterrupt:
            pass

Why a Python child gets PYTHONUNBUFFERED=1: otherwise its prints sit in a block buffer and
`wait_for_line` times out although the line was printed. Print readiness lines only after
whatever the test needs is in place (publishers created, services up).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Iterator, Sequence

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


class ProcessError(AssertionError):
    """A child did not do what the test waited for; the message carries its output."""


# --- /proc helpers: identity of a process is (pid, start time) so that a reused pid is
# --- never mistaken for a survivor.

def _stat(pid: int) -> tuple[str, int, int, int] | None:
    """(state, ppid, pgid, starttime) of a live pid, None if there is no such process."""
    try:
        data = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    # comm may contain spaces and parentheses: split after the last ')'.
    fields = data[data.rindex(")") + 2:].split()
    return fields[0], int(fields[1]), int(fields[2]), int(fields[19])


def _all_pids() -> list[int]:
    return [int(n) for n in os.listdir("/proc") if n.isdigit()]


def _alive(ident: tuple[int, int]) -> bool:
    st = _stat(ident[0])
    return st is not None and st[3] == ident[1] and st[0] not in ("Z", "X")


def group_members(pgid: int) -> list[tuple[int, int]]:
    """Live (not zombie) processes in process group pgid, as (pid, starttime)."""
    out = []
    for pid in _all_pids():
        st = _stat(pid)
        if st is not None and st[2] == pgid and st[0] not in ("Z", "X"):
            out.append((pid, st[3]))
    return out


def descendants(pid: int) -> list[tuple[int, int]]:
    """Live descendants of pid (any process group), as (pid, starttime)."""
    children: dict[int, list[tuple[int, int]]] = {}
    for p in _all_pids():
        st = _stat(p)
        if st is not None and st[0] not in ("Z", "X"):
            children.setdefault(st[1], []).append((p, st[3]))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child[0])
    return out


def project_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """os.environ (already the test environment) plus PYTHONUNBUFFERED and `extra`."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra or {})
    return env


class RosProcess:
    """One child process in its own process group, its output collected line by line."""

    def __init__(self, argv: Sequence[str], *, env: dict[str, str] | None = None,
                 cwd: str | os.PathLike[str] | None = None, name: str | None = None,
                 stdin: int | None = subprocess.DEVNULL) -> None:
        self.argv = [str(a) for a in argv]
        self.name = name or Path(self.argv[0]).name
        self._lines: list[str] = []
        self._cond = threading.Condition()
        self._eof = False
        self._seen: dict[int, tuple[int, int]] = {}
        self.popen = subprocess.Popen(
            self.argv, cwd=str(cwd or REPO_ROOT), env=project_env(env),
            stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True, text=True, encoding="utf-8", errors="replace", bufsize=1)
        self.pid = self.popen.pid
        self.pgid = self.pid  # start_new_session: the child leads its own group
        st = _stat(self.pid)
        self._ident = (self.pid, st[3]) if st else (self.pid, -1)
        self._reader = threading.Thread(target=self._read, name=f"rosproc-{self.pid}", daemon=True)
        self._reader.start()

    # --- output
    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            with self._cond:
                self._lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._eof = True
            self._cond.notify_all()

    @property
    def lines(self) -> list[str]:
        with self._cond:
            return list(self._lines)

    def output(self, tail: int | None = None) -> str:
        lines = self.lines
        return "\n".join(lines[-tail:] if tail else lines)

    def wait_for_line(self, pattern: str | re.Pattern[str], timeout: float = 30.0,
                      start: int = 0) -> re.Match[str]:
        """First line (from index `start`) matching the regex; ProcessError if none in time."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        i = start
        with self._cond:
            while True:
                while i < len(self._lines):
                    m = rx.search(self._lines[i])
                    i += 1
                    if m:
                        return m
                if self._eof:
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(min(left, 0.5))
                self._snapshot()
        why = (f"exited with {self.popen.poll()}" if self._eof else f"no match within {timeout} s")
        raise ProcessError(f"{self.name} (pid {self.pid}): waited for /{rx.pattern}/, {why}. "
                           f"Output:\n{self.output(tail=80)}")

    # --- lifetime
    @property
    def alive(self) -> bool:
        return self.popen.poll() is None

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def wait(self, timeout: float | None = None) -> int:
        """Wait for exit (subprocess.TimeoutExpired on timeout), then for the output's end."""
        self._snapshot()
        rc = self.popen.wait(timeout)
        # EOF comes when the last holder of the pipe exits; a process that escaped the group
        # may hold it forever (close() reports such a process).
        self._reader.join(timeout=1)
        return rc

    def send_signal(self, sig: int) -> None:
        """Signal the whole process group (the node and anything it spawned)."""
        self._snapshot()
        try:
            os.killpg(self.pgid, sig)
        except ProcessLookupError:
            pass

    def _snapshot(self) -> None:
        """Remember the descendants alive now, to prove later that they are gone."""
        if self.popen.poll() is None:
            for ident in descendants(self.pid):
                self._seen.setdefault(ident[0], ident)

    def _group_empty_within(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while True:
            if self.popen.poll() is not None and not group_members(self.pgid):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)

    def stop(self, sigint_timeout: float = 5.0, sigterm_timeout: float = 3.0,
             sigkill_timeout: float = 3.0) -> int:
        """SIGINT the group, then SIGTERM, then SIGKILL, each given its timeout to work.

        Returns the leader's return code (negative: killed by that signal, e.g. -9).
        Raises ProcessError if even SIGKILL left a member of the group alive.
        """
        self._snapshot()
        for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                             (signal.SIGKILL, sigkill_timeout)):
            if self._group_empty_within(0):
                break
            self.send_signal(sig)
            if self._group_empty_within(timeout):
                break
        try:
            rc = self.wait(timeout=1)
        except subprocess.TimeoutExpired:
            raise ProcessError(f"{self.name} (pid {self.pid}) survived SIGKILL") from None
        if group_members(self.pgid):
            raise ProcessError(f"{self.name} (pid {self.pid}): process group survived SIGKILL: "
                               f"{group_members(self.pgid)}")
        return rc

    def survivors(self) -> list[tuple[int, int]]:
        """Processes started by this child (leader, group, descendants seen) still alive."""
        found = {i[0]: i for i in group_members(self.pgid)}
        for ident in [self._ident, *self._seen.values()]:
            if _alive(ident):
                found[ident[0]] = ident
        return sorted(found.values())


class ProcessTracker:
    """Starts RosProcesses and, in `close()`, stops them all and proves they are gone."""

    def __init__(self) -> None:
        self.procs: list[RosProcess] = []

    def start(self, argv: Sequence[str], **kwargs) -> RosProcess:
        """Start any command; cwd defaults to the repo root, so "./capsule" works."""
        proc = RosProcess(argv, **kwargs)
        self.procs.append(proc)
        return proc

    def start_python(self, args: Sequence[str], **kwargs) -> RosProcess:
        """Start the venv's Python with args, e.g. ["-m", "capsule_sim.sim_node", ...]."""
        kwargs.setdefault("name", " ".join(str(a) for a in args[:2]))
        return self.start([sys.executable, *args], **kwargs)

    def stop_all(self) -> None:
        errors = []
        for proc in reversed(self.procs):
            try:
                proc.stop()
            except ProcessError as exc:
                errors.append(str(exc))
        if errors:
            raise ProcessError("\n".join(errors))

    def survivors(self) -> dict[str, list[tuple[int, int]]]:
        return {f"{p.name} (pid {p.pid})": s for p in self.procs if (s := p.survivors())}

    def close(self) -> None:
        """Stop everything; kill and report whatever is still alive afterwards."""
        self.stop_all()
        left = self.survivors()
        if left:
            doomed = [i for idents in left.values() for i in idents]
            for pid, _ in doomed:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + 5
            while any(map(_alive, doomed)) and time.monotonic() < deadline:
                time.sleep(0.02)
            raise ProcessError(f"processes outlived their test (now SIGKILLed): {left}")


@pytest.fixture
def ros_procs() -> Iterator[ProcessTracker]:
    """A ProcessTracker whose processes are all proven gone when the test ends."""
    tracker = ProcessTracker()
    try:
        yield tracker
    finally:
        tracker.close()


@pytest.fixture
def ros_client():
    """An rclpy node of the test process, in its own context, spun in a background thread; shut
    down after the test. For subscribing to the suite's topics and calling its services."""
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("capsule_test_client", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    th = threading.Thread(target=ex.spin, daemon=True)
    th.start()
    try:
        yield node
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        th.join(timeout=5)


# --- the venv, shared by every test process of this tree --------------------------------------

VENV_LOCK = REPO_ROOT / ".cache" / "tests-venv.lock"
VENV_GATE = REPO_ROOT / ".cache" / "tests-venv-gate.lock"
LAB_LOCK = REPO_ROOT / ".cache" / "tests-lab-driver.lock"
LAB_GATE = REPO_ROOT / ".cache" / "tests-lab-driver-gate.lock"


@contextlib.contextmanager
def _readers_writer(lock: Path, gate: Path, exclusive: bool) -> Iterator[None]:
    """Hold `lock` shared (a reader) or exclusively (the writer), across processes (flock).

    A writer first closes the gate, which readers pass on their way in: flock grants a shared
    lock whenever only shared ones are held, so without the gate a worker starting test after
    test could keep a waiting writer out for the rest of its files."""
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(gate, "a") as g, open(lock, "a") as f:
        fcntl.flock(g, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        fcntl.flock(f, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        fcntl.flock(g, fcntl.LOCK_UN)
        yield


def venv_lock(exclusive: bool):
    """Hold the venv as a reader (shared: the test runs programs of the venv as it is) or as
    its writer (exclusive: while pip installs into it or removes from it what every other
    process would import or list, e.g. a lab's coil driver). conftest.py takes the shared lock
    around each test not marked `venv_writer`, so that under pytest-xdist no test runs beside
    a write, whatever worker it is on. tests/test_coil_install.py (venv_writer) takes it
    exclusively around each of its writes only: between them its driver is installed, and the
    other worker's tests run beside it (as they would in a lab's venv that has its own driver)."""
    return _readers_writer(VENV_LOCK, VENV_GATE, exclusive)


def lab_driver_lock(exclusive: bool):
    """Held exclusively by tests/test_coil_install.py from the install of its lab driver to its
    removal, shared by the tests marked `no_lab_driver` (conftest.py: taken before venv_lock,
    always in that order): those whose subject is the suite's own drivers alone, such as
    config/sim/default.yaml, which lists every installed driver's settings."""
    return _readers_writer(LAB_LOCK, LAB_GATE, exclusive)


def call(node, srv_type, name, request, timeout=30.0):
    """Call service `name` from `node` (spun elsewhere) and return its response."""
    import time

    cli = node.create_client(srv_type, name)
    assert cli.wait_for_service(timeout_sec=timeout), f"{name} not offered"
    fut = cli.call_async(request)
    end = time.monotonic() + timeout
    while not fut.done() and time.monotonic() < end:
        time.sleep(0.01)
    assert fut.done(), f"{name}: no response"
    return fut.result()


def wait_until(pred, timeout: float = 30.0, what: str = "condition") -> None:
    """Poll pred() every 10 ms until it is true; fail naming `what` after `timeout` s."""
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.01)
