"""Environment of a test run, shared by every suite under tests/.

- Each pytest process takes a ROS_DOMAIN_ID of its own in 1..100, held by an exclusive lock
  file in $TMPDIR/capsule-ros-domains/ for the whole run (the lock dies with the process), so
  parallel runs, from this clone or another, never see each other's nodes. Under pytest-xdist
  (`make test` runs `-n 2`) each worker is such a process and takes its own domain; the
  controlling process starts no node and takes none. CAPSULE_TEST_DOMAIN_ID=N forces a
  domain: N for a single process, N + k for xdist worker gw<k>.
- os.environ, which every child process inherits, gets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  (forced: tests never send traffic beyond loopback), no ROS_STATIC_PEERS, the Fast DDS RMW,
  ROS_LOG_DIR in a temporary directory, and NUMBA_CACHE_DIR=<repo>/.cache/numba unless set.
- Fixtures: `ros_domain_id` (session, autouse) and `ros_procs` (tests/rosproc.py: start
  child processes and prove at teardown that they are all gone).
- The venv is shared by the workers: each test holds it shared (rosproc.venv_lock) but those
  marked `venv_writer` (tests/test_coil_install.py installs a lab driver into it), which hold it
  exclusively around each install or removal. While the lab's driver is installed, the tests
  marked `no_lab_driver` wait (rosproc.lab_driver_lock); every other test runs beside it.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from typing import IO

import pytest

from rosproc import REPO_ROOT, lab_driver_lock, ros_procs, venv_lock  # noqa: F401  (re-exported fixture)

_state: dict[str, object] = {}


def xdist_worker() -> int | None:
    """k of xdist worker gw<k> for this process, None outside xdist's workers."""
    name = os.environ.get("PYTEST_XDIST_WORKER", "")
    return int(name[2:]) if name.startswith("gw") and name[2:].isdigit() else None


def allocate_domain_id() -> tuple[int, IO[str] | None]:
    """A domain id no other live run holds (capsule_bringup.domains: the demo uses the same
    locks), and the open lock file that holds it."""
    forced = os.environ.get("CAPSULE_TEST_DOMAIN_ID")
    if forced:
        return int(forced) + (xdist_worker() or 0), None
    from capsule_bringup.domains import allocate_domain_id as allocate

    return allocate()


def _xdist_controller(config: pytest.Config) -> bool:
    """This process hands tests to xdist workers and runs none itself."""
    return xdist_worker() is None and bool(getattr(config.option, "numprocesses", None)) \
        and getattr(config.option, "dist", "no") != "no"


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "venv_writer: the test changes the venv every test process "
                            "uses (holds rosproc.venv_lock exclusively itself around each write; others wait)")
    config.addinivalue_line("markers", "no_lab_driver: the test's subject is the suite's own coil drivers "
                            "alone (waits while tests/test_coil_install.py has its lab driver installed)")
    if _xdist_controller(config):
        return  # each worker runs this hook for itself
    domain, lock = allocate_domain_id()
    _state["lock"] = lock  # keep the file open: closing it releases the domain
    _state["log_dir"] = tempfile.mkdtemp(prefix="capsule-ros-log-")
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range above rules
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    os.environ["ROS_LOG_DIR"] = str(_state["log_dir"])
    os.environ.setdefault("NUMBA_CACHE_DIR", str(REPO_ROOT / ".cache" / "numba"))
    # rosidl_parser's lark imports sre_parse: noise in every run, nothing to act on.
    config.addinivalue_line("filterwarnings", "ignore:module 'sre_:DeprecationWarning")


def pytest_unconfigure(config: pytest.Config) -> None:
    lock = _state.pop("lock", None)
    if lock is not None:
        lock.close()  # type: ignore[attr-defined]
    log_dir = _state.pop("log_dir", None)
    if log_dir:
        shutil.rmtree(str(log_dir), ignore_errors=True)


def pytest_report_header(config: pytest.Config) -> str:
    if _xdist_controller(config):
        return "ROS_DOMAIN_ID: one per xdist worker"
    return (f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} "
            f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}")


# The longest files first (per-file sums of a two-worker run, --junitxml): xdist hands files out
# in collection order, so a long file collected last would run alone at the end while the other
# worker idles.
LONG_FILES = ("test_control_ros.py", "test_ros2cli.py", "test_replay_ros.py", "test_faults_freeze.py",
              "test_bag_ros.py", "test_faults.py", "test_sim_node.py", "test_inspect.py", "test_faults_inputs.py",
              "test_control_logic.py", "test_coil_conformance.py", "test_view.py", "test_record_replay.py",
              "test_faults_commander.py", "test_analysis_sweeps.py", "test_trial.py", "test_coil_install.py")


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list) -> None:
    rank = {name: k for k, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))   # stable: a file's order kept


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem):
    """Each test holds the venv shared (rosproc.venv_lock) unless it is a `venv_writer`: outermost,
    so that pytest-timeout's clock starts only once a writer on the other worker has finished."""
    if item.get_closest_marker("venv_writer"):
        yield
        return
    with contextlib.ExitStack() as held:
        if item.get_closest_marker("no_lab_driver"):    # always before venv_lock: no deadlock
            held.enter_context(lab_driver_lock(exclusive=False))
        held.enter_context(venv_lock(exclusive=False))
        yield


@pytest.fixture(scope="session", autouse=True)
def ros_domain_id() -> int:
    """The ROS domain of this test run (already in os.environ for children)."""
    return int(os.environ["ROS_DOMAIN_ID"])
