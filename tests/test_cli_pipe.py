"""`./capsule ... | head -1`: a reader that stops reading is no error of the command's. The
dispatcher (tools/capsule_cli.py, QuietPipe) points a broken stdout/stderr at /dev/null, so the
command ends with its own exit code and prints no BrokenPipeError traceback."""
from __future__ import annotations

import subprocess
import sys

import pytest

from rosproc import REPO_ROOT

CLI = str(REPO_ROOT / "tools" / "capsule_cli.py")


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    from capsule_bag import synthetic
    out = tmp_path_factory.mktemp("pipe") / "bag"
    synthetic.write_bag(out, 0.05)
    return out


@pytest.mark.parametrize("argv, rc", [(["--help"], 0), (["info", "{bag}"], 0), (["coil-check", "--list"], 0),
                                      (["nosuch"], 2)])
def test_a_closed_reader_ends_the_command_quietly_with_its_own_exit_code(argv, rc, bag):
    """The read ends of both pipes closed before the command writes a byte: every write meets
    EPIPE (Python ignores SIGPIPE), stdout's and stderr's alike (`nosuch` says so on stderr)."""
    argv = [a.format(bag=bag) for a in argv]
    p = subprocess.Popen([sys.executable, CLI, *argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO_ROOT)
    p.stdout.close()
    p.stderr.close()
    assert p.wait(timeout=120) == rc

