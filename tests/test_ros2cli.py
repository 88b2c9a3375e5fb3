"""The suite as a ROS user meets it, through the upstream tools themselves: ros2cli 0.32.2,
launch 3.4.3 and launch_ros 0.26.6 from ../shared/peers/ros2-python-tools (installed once into
.cache/ros2-python-tools by tests/ros2_tools/install.sh; the tests skip, saying why, where that
folder is absent), against real nodes over DDS:

- `ros2 pkg executables` lists every node; `ros2 run` of each starts it, and a parameter given
  with `--ros-args -p` reads back with `ros2 param get`;
- `ros2 launch capsule_bringup demo.launch.py fold:=case3 duration:=6.0` runs the whole suite:
  the capsule crosses, the bag passes the suite's sequence check and holds every message the
  simulator says it sent, launch exits 0; with the controller SIGKILLed mid-run the launch
  ends, exits 1 naming the controller, and the bag is still whole;
- `ros2 topic echo /rosout` shows each node's lines under its node name; `--log-level debug` on
  one node adds that node's debug lines;
- `ros2 lifecycle set /coil/driver configure` then `activate` drives the driver node (and
  coil.launch.py activate:=true does it with launch_ros's lifecycle events); an out-of-range
  `ros2 param set` on the controller is refused with the node's reason.

The ROS 2 daemon is used (the tools' default: graph verbs see nodes at once) and stopped at the
end of the session (`ros2 daemon stop`).
"""
from __future__ import annotations

import fcntl
import os
import re
import signal
import subprocess

import pytest
import yaml

from rosproc import REPO_ROOT

pytestmark = pytest.mark.timeout(300)

INSTALL = REPO_ROOT / "tests" / "ros2_tools" / "install.sh"
TARGET = REPO_ROOT / ".cache" / "ros2-python-tools"
# every node of the suite: package -> executables
EXECUTABLES = {"capsule_sim": ["sim_node"], "capsule_control": ["controller_node"],
               "capsule_coil": ["coil_node"], "capsule_bag": ["player", "recorder"],
               "capsule_view": ["view"]}


@pytest.fixture(scope="session")
def ros2_env():
    """The environment in which `ros2` is the upstream tool, installed once (a lock file keeps two
    sessions from installing at the same time); the daemon stopped after the session."""
    TARGET.parent.mkdir(parents=True, exist_ok=True)
    with open(TARGET.parent / "ros2-python-tools.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        r = subprocess.run([str(INSTALL), str(TARGET)], capture_output=True, text=True, timeout=1500)
    if r.returncode == 3:
        pytest.skip(f"upstream ROS 2 tools not here: {r.stderr.strip()}")
    assert r.returncode == 0, f"tests/ros2_tools/install.sh failed:\n{r.stdout}\n{r.stderr}"
    dump = subprocess.run(["bash", "-c", f'. "{TARGET}/env.sh" && env -0'], capture_output=True,
                          check=True, env=dict(os.environ))
    env = dict(kv.split("=", 1) for kv in dump.stdout.decode().split("\0") if "=" in kv)
    env["PYTHONUNBUFFERED"] = "1"
    # started here, not by a verb run under ros_procs (which would count it as a child that
    # outlived its test; the echo there runs --no-daemon). `ros2 daemon start` kills the daemon
    # when it is not ready within 10 s, which a loaded machine exceeds: tried three times, and
    # if it never starts the verbs below use a node of their own (ros2cli's fallback), whose
    # late discovery ros2_on_node waits out
    for _ in range(3):
        if subprocess.run(["ros2", "daemon", "start"], env=env, capture_output=True, timeout=120).returncode == 0:
            break
    yield env
    subprocess.run(["ros2", "daemon", "stop"], env=env, capture_output=True, timeout=60)


def ros2(env, *args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    return subprocess.run(["ros2", *args], env=env, capture_output=True, text=True, timeout=timeout,
                          cwd=str(REPO_ROOT))


def ros2_on_node(env, *args: str, timeout: float = 90) -> subprocess.CompletedProcess:
    """A verb on a node that has just started: again while it says "Node not found" (the
    daemon, or a verb that does not spin first, has not discovered the node yet), until timeout."""
    import time
    end = time.monotonic() + timeout
    while True:
        r = ros2(env, *args)
        if "Node not found" not in r.stdout + r.stderr:
            return r
        assert time.monotonic() < end, f"ros2 {' '.join(args)}: Node not found for {timeout} s"
        time.sleep(0.5)


def test_ros2_pkg_executables_lists_every_node_of_every_package(ros2_env):
    r = ros2(ros2_env, "pkg", "executables")
    assert r.returncode == 0, r.stderr
    listed = {tuple(line.split()) for line in r.stdout.splitlines()}
    expected = {(pkg, exe) for pkg, exes in EXECUTABLES.items() for exe in exes}
    assert expected <= listed, sorted(expected - listed)


def test_demo_launch_shows_the_arguments_capsule_demo_offers(ros2_env):
    r = ros2(ros2_env, "launch", "capsule_bringup", "demo.launch.py", "--show-args")
    assert r.returncode == 0, r.stderr
    shown = set(re.findall(r"^\s+'(\w+)':", r.stdout, re.M))
    assert {"fold", "fold_train", "fast", "duration", "external_coil", "coil_params", "output",
            "view", "view_port"} <= shown, r.stdout


# (package, executable, its own arguments, ready line, node, parameter, value, `ros2 param get` says)
RUNS = [
    ("capsule_sim", "sim_node", [], r"\[capsule_sim\]: running \(", "/capsule_sim",
     "capsule.mu", "0.3", "Double value is: 0.3"),
    ("capsule_control", "controller_node", [], r"\[capsule_controller\]: controller ready",
     "/capsule_controller", "stall_speed", "0.003", "Double value is: 0.003"),
    ("capsule_coil", "coil_node", [], r"\[coil\.driver\]: ready: driver sim", "/coil/driver",
     "coil.continuous_amplitude", "0.15", "Double value is: 0.15"),
    ("capsule_bag", "recorder", ["--suite", "-o", "{tmp}/rec"], r"^READY ", "/capsule_recorder",
     "use_sim_time", "true", "Boolean value is: True"),
    ("capsule_bag", "player", ["{tmp}/bag", "--loop"], r"^PLAYING ", "/capsule_player",
     "use_sim_time", "true", "Boolean value is: True"),
    ("capsule_view", "view", ["--live", "--port", "0"], r"view: READY ", "/capsule_view",
     "use_sim_time", "true", "Boolean value is: True"),
]


@pytest.mark.parametrize("pkg,exe,own,ready,node,name,value,says", RUNS, ids=[r[1] for r in RUNS])
def test_ros2_run_starts_the_node_and_its_ros_args_parameter_reads_back(
        ros2_env, ros_procs, tmp_path, pkg, exe, own, ready, node, name, value, says):
    if exe == "player":
        from capsule_bag import synthetic
        synthetic.write_bag(tmp_path / "bag", 0.5)
    args = [a.format(tmp=tmp_path) for a in own]
    p = ros_procs.start(["ros2", "run", pkg, exe, *args, "--ros-args", "-p", f"{name}:={value}"],
                        env=ros2_env, name=exe)
    p.wait_for_line(ready, timeout=120)
    r = ros2_on_node(ros2_env, "param", "get", node, name)
    assert r.stdout.strip() == says, (r.stdout, r.stderr)
    assert p.stop(sigint_timeout=30) == 0, p.output(tail=30)


def rosout(lines: list[str]) -> list[dict]:
    """The messages of `ros2 topic echo /rosout` (YAML documents), the last one possibly cut."""
    out = []
    for doc in "\n".join(lines).split("\n---"):
        try:
            m = yaml.safe_load(doc)
        except yaml.YAMLError:
            continue
        if isinstance(m, dict) and "name" in m:
            out.append(m)
    return out


def echo_rosout(ros_procs, env):
    """`ros2 topic echo /rosout`, reliable + transient local + keep all (rosout's QoS: every line
    from the nodes' start, also those before the echo matched)."""
    return ros_procs.start(["ros2", "topic", "echo", "--no-daemon", "/rosout", "rcl_interfaces/msg/Log",
                            "--qos-reliability", "reliable", "--qos-durability", "transient_local",
                            # a node's start is a burst of lines: a short history would drop some
                            "--qos-history", "keep_all"],
                           env=env, name="echo")


def fold_extent_of(fold: str) -> tuple[float, float]:
    """(g_b, far end) of the fold, in x_c (the demo's own reading of the preset)."""
    from capsule_bringup.runbag import fold_extents
    return fold_extents(fold, None, {})[-1]


def far_end_of(fold: str) -> float:
    return fold_extent_of(fold)[1]


def sim_sent(output: str) -> dict[str, int]:
    """What the simulator's SUMMARY line (on the launch's output as `[sim-N] SUMMARY {...}`) says it sent."""
    from capsule_graph.log import parse_summary
    s = [f for line in output.splitlines() if (f := parse_summary(line)) and f["node"] == "capsule_sim"]
    assert len(s) == 1, output[-3000:]
    return {"/capsule/state": s[0]["state"], "/capsule/state_batch": s[0]["batches"],
            "/capsule/events": s[0]["batches"]}


@pytest.mark.timeout(420)
def test_demo_launch_runs_the_suite_the_capsule_crosses_and_the_bag_is_whole(ros2_env, ros_procs, tmp_path):
    from capsule_bag.info import bag_info
    from capsule_bag.loader import load
    from capsule_bringup.runbag import outcome
    from capsule_graph.topics import required_topics

    echo = echo_rosout(ros_procs, ros2_env)
    bag = tmp_path / "bag"
    launch = ros_procs.start(["ros2", "launch", "capsule_bringup", "demo.launch.py", "fold:=case3",
                              "duration:=6.0", f"output:={bag}"], env=ros2_env, name="launch")
    assert launch.wait(timeout=360) == 0, launch.output(tail=60)
    out = launch.output()
    assert "[capsule_bringup]: run OK: sim ran its duration" in out, out[-3000:]
    assert "[capsule_bringup]: the bag holds every message the run's nodes sent" in out

    info = bag_info(bag)
    assert info.lossless(required_topics()) == (True, [])
    # the recorder stopped last: the bag holds every message the simulator says it sent
    run = load(bag)
    assert {t: run[t].count for t in ("/capsule/state", "/capsule/state_batch", "/capsule/events")} == sim_sent(out)
    res = outcome(next(bag.glob("*.mcap")), [fold_extent_of("case3")])
    # on a failure, what the nodes said of the run: the controller's phases (a STALE?), the
    # simulator's schedule and back-pressure (did it stall, or a reader?)
    said = [ln for ln in out.splitlines() if any(k in ln for k in ("SUMMARY", "phase ", "real-time schedule"))]
    assert res["crossed"] and res["x_c_max"] > far_end_of("case3") and res["model_time"] == pytest.approx(6.0), \
        "\n".join(said)[-6000:]

    # every node's own lines reached /rosout under the node's name
    assert echo.stop(sigint_timeout=10) in (0, signal.SIGINT)   # ros2cli exits 2 when interrupted
    msgs = rosout(echo.lines)
    by_node: dict[str, list[str]] = {}
    for m in msgs:
        by_node.setdefault(m["name"], []).append(m["msg"])
    for node in ("capsule_sim", "capsule_controller", "capsule_recorder"):
        assert by_node.get(node), f"no /rosout line of {node}; names seen: {sorted(by_node)}"
    assert any(m.startswith("stopped at t = 6.0") for m in by_node["capsule_sim"]), by_node["capsule_sim"]
    assert any("controller ready" in m for m in by_node["capsule_controller"])


@pytest.mark.timeout(420)
def test_demo_launch_with_the_controller_killed_ends_names_it_and_keeps_the_bag_whole(
        ros2_env, ros_procs, tmp_path):
    from capsule_bag.info import bag_info
    from capsule_graph.topics import required_topics

    bag = tmp_path / "bag"
    # 30 s of model time: the run must still be on when the (slow, on a loaded machine) echo below
    # has seen the controller's status; the kill ends it long before
    launch = ros_procs.start(["ros2", "launch", "capsule_bringup", "demo.launch.py", "fold:=case3",
                              "duration:=30.0", f"output:={bag}"], env=ros2_env, name="launch")
    pid = int(launch.wait_for_line(r"\[control-\d+\]: process started with pid \[(\d+)\]", timeout=120).group(1))
    launch.wait_for_line(r"\[capsule_sim\]: running \(", timeout=120)
    # mid-run: the controller has published its status, so it is in the bag's record
    r = ros2(ros2_env, "topic", "echo", "--once", "/controller/status",
             "capsule_msgs/msg/ControllerStatus", "--field", "seq", timeout=120)
    assert r.returncode == 0, r.stderr
    os.kill(pid, signal.SIGKILL)
    assert launch.wait(timeout=240) == 1, launch.output(tail=60)
    failed = [ln for ln in launch.lines if "run FAILED: " in ln]
    assert failed and f"control (pid {pid}) killed by SIGKILL" in failed[-1], launch.output(tail=40)
    info = bag_info(bag)
    assert info.lossless(required_topics()) == (True, [])
    assert info.seq["/controller/status"]["count"] > 0


def test_debug_log_level_on_one_node_adds_its_debug_lines_to_rosout(ros2_env, ros_procs, tmp_path):
    """Two recorders, one with `--ros-args --log-level debug`. Each is asked for a topic whose
    type does not exist, so each logs an error while it runs (proof that the echo hears both; a
    node's last lines before exit may never reach a subscriber); only the one at debug level
    adds its debug lines (each subscription with its QoS)."""
    echo = echo_rosout(ros_procs, ros2_env)
    procs = {}
    for name, extra in (("rec_quiet", []), ("rec_debug", ["--ros-args", "--log-level", "debug"])):
        procs[name] = ros_procs.start(["ros2", "run", "capsule_bag", "recorder", "--suite",
                                       "/nowhere:no_pkg/msg/Nothing", "-o", str(tmp_path / name),
                                       "--node-name", name, *extra], env=ros2_env, name=name)
    for p in procs.values():
        p.wait_for_line(r"cannot record /nowhere", timeout=120)
    for name in procs:     # both on the graph (their rosout publishers match the echo's)
        assert ros2_on_node(ros2_env, "param", "get", f"/{name}", "use_sim_time").returncode == 0
    for p in procs.values():
        assert p.stop(sigint_timeout=30) == 0, p.output(tail=20)
    assert echo.stop(sigint_timeout=10) in (0, signal.SIGINT)
    msgs = rosout(echo.lines)

    def lines(node, level):
        return [m["msg"] for m in msgs if m["name"] == node and m["level"] == level]
    for node in procs:     # ERROR (40): heard from both
        assert any(m.startswith("cannot record /nowhere") for m in lines(node, 40)), (node, msgs[-5:])
    assert any(m.startswith("subscribed to /capsule/state ") for m in lines("rec_debug", 10))
    assert lines("rec_quiet", 10) == []


def test_ros2_lifecycle_set_configure_then_activate_drives_the_driver_node(ros2_env, ros_procs):
    p = ros_procs.start(["ros2", "run", "capsule_coil", "coil_node"], env=ros2_env, name="coil")
    p.wait_for_line(r"ready: driver sim", timeout=120)
    assert ros2_on_node(ros2_env, "lifecycle", "get", "/coil/driver").stdout.strip() == "unconfigured [1]"
    for transition, state in (("configure", "inactive [2]"), ("activate", "active [3]")):
        r = ros2(ros2_env, "lifecycle", "set", "/coil/driver", transition)
        assert "Transitioning successful" in r.stdout, (r.stdout, r.stderr)
        assert ros2(ros2_env, "lifecycle", "get", "/coil/driver").stdout.strip() == state
    # the driver itself says so on its status topic
    r = ros2(ros2_env, "topic", "echo", "--once", "/coil/status", "capsule_msgs/msg/CoilDriverStatus",
             "--field", "state_label")
    assert r.stdout.split()[0] == "active", r.stdout
    assert p.stop(sigint_timeout=30) == 0, p.output(tail=20)


def test_coil_launch_activate_configures_and_activates_by_lifecycle_events(ros2_env, ros_procs):
    launch = ros_procs.start(["ros2", "launch", "capsule_bringup", "coil.launch.py", "activate:=true",
                              "driver:=rl_coil"], env=ros2_env, name="launch")
    launch.wait_for_line(r"\[coil\.driver\]: activate: .*now active", timeout=120)
    assert ros2_on_node(ros2_env, "lifecycle", "get", "/coil/driver").stdout.strip() == "active [3]"
    assert ros2(ros2_env, "param", "get", "/coil/driver", "driver").stdout.strip() == "String value is: rl_coil"
    assert launch.stop(sigint_timeout=30) == 0, launch.output(tail=20)


def test_sim_launch_runs_the_simulator_alone_for_its_duration(ros2_env, ros_procs):
    launch = ros_procs.start(["ros2", "launch", "capsule_bringup", "sim.launch.py", "fold:=case3",
                              "duration:=1.0"], env=ros2_env, name="launch")
    assert launch.wait(timeout=180) == 0, launch.output(tail=30)
    assert re.search(r"\[capsule_sim\]: stopped at t = 1\.000000 s model time", launch.output())


def test_out_of_range_ros2_param_set_on_the_controller_is_refused_with_the_nodes_reason(ros2_env, ros_procs):
    p = ros_procs.start(["ros2", "run", "capsule_control", "controller_node"], env=ros2_env, name="ctl")
    p.wait_for_line(r"controller ready", timeout=120)
    assert ros2_on_node(ros2_env, "param", "get", "/capsule_controller", "amplitude_limit").stdout.strip() == \
        "Double value is: 0.2"
    # outside the declared range (the node's descriptor, from capsule_control.params: [0, 10] N):
    # rclpy refuses before the node's callback, naming the node's bounds
    r = ros2(ros2_env, "param", "set", "/capsule_controller", "amplitude_limit", "20.0")
    assert "Setting parameter failed: Parameter amplitude_limit out of range Min: 0.0, Max: 10.0, " \
        "value: 20.0" in r.stdout + r.stderr, (r.stdout, r.stderr)
    # inside it but outside the node's own rule (the peak not below the continuous limit): the
    # node's callback refuses, with capsule_params' reason
    r = ros2(ros2_env, "param", "set", "/capsule_controller", "peak_amplitude_limit", "0.1")
    assert "Setting parameter failed: invalid parameter peak_amplitude_limit = 0.1: allowed " \
        "[amplitude_limit = 0.2, 10] N" in r.stdout + r.stderr, (r.stdout, r.stderr)
    for name, value in (("amplitude_limit", "0.2"), ("peak_amplitude_limit", "0.25")):
        assert ros2(ros2_env, "param", "get", "/capsule_controller", name).stdout.strip() == \
            f"Double value is: {value}"
    r = ros2(ros2_env, "param", "set", "/capsule_controller", "amplitude_limit", "0.15")
    assert r.stdout.strip() == "Set parameter successful", (r.stdout, r.stderr)
    assert p.stop(sigint_timeout=30) == 0, p.output(tail=20)
