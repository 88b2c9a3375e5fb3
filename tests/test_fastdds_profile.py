"""The suite's Fast DDS profile (config/fastdds/capsule.xml): every Python of the venv loads it
unless a profile is already chosen, Fast DDS parses it, and it keeps discovery and data on
loopback (it sets timing only; ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST still decides where
datagrams go). What it buys in time (a drain 0.4 s instead of 2.9 s, a 2 s demo 12.1 s instead
of 14.8 s of wall time) is measured outside the suite, not asserted here.
"""
from __future__ import annotations

import re
import shutil
import subprocess
import sys

import pytest

from rosproc import REPO_ROOT, project_env

PROFILE = REPO_ROOT / "config" / "fastdds" / "capsule.xml"
VENV_PYTHON = sys.executable   # the suite runs in the venv's Python (make test)

# a node that publishes RELIABLE to a subscription of its own for a second: discovery and data
NODE = """
import time, rclpy
from std_msgs.msg import String
rclpy.init(); n = rclpy.create_node('profile_probe')
got = []
n.create_subscription(String, 'profile_probe', got.append, 10)
pub = n.create_publisher(String, 'profile_probe', 10)
end = time.monotonic() + 1.0
while time.monotonic() < end:
    pub.publish(String(data='x')); rclpy.spin_once(n, timeout_sec=0.05)
print('received', len(got), flush=True)
n.destroy_node(); rclpy.shutdown()
"""


def _env_without_profile() -> dict[str, str]:
    env = project_env()
    env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    return env


def test_the_venvs_python_loads_the_suites_profile_unless_one_is_chosen(tmp_path):
    show = [VENV_PYTHON, "-c", "import os; print(os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE'))"]
    r = subprocess.run(show, env=_env_without_profile(), capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == str(PROFILE), r.stdout + r.stderr
    own = tmp_path / "lab.xml"
    r = subprocess.run(show, env={**_env_without_profile(), "FASTRTPS_DEFAULT_PROFILES_FILE": str(own)},
                       capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == str(own)   # a lab's own profile wins
    # the shell's environment (tools/env.sh) says the same
    r = subprocess.run(["bash", "-c", f"source {REPO_ROOT}/tools/env.sh && echo $FASTRTPS_DEFAULT_PROFILES_FILE"],
                       env=_env_without_profile(), capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == str(PROFILE), r.stdout + r.stderr


@pytest.mark.skipif(shutil.which("strace") is None, reason="strace is not installed (apt install strace)")
def test_with_the_profile_fast_dds_parses_it_and_sends_only_to_loopback(tmp_path):
    trace = tmp_path / "trace"
    r = subprocess.run(["strace", "-f", "-e", "trace=sendto,sendmsg", "-o", str(trace), VENV_PYTHON, "-c", NODE],
                       env={**_env_without_profile(), "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE)},
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "XMLPARSER" not in r.stdout + r.stderr, r.stdout + r.stderr   # Fast DDS's parse errors
    assert int(r.stdout.split()[-1]) > 0                                  # the node's data got through
    sends = re.findall(r'sin_addr=inet_addr\("([0-9.]+)"\)', trace.read_text())
    assert sends, "no UDP datagram traced (discovery sends at least its announcements)"
    assert set(sends) == {"127.0.0.1"}, sorted(set(sends))
