"""`./capsule topic|node|param|service|lifecycle` (capsule_inspect) against real nodes over DDS:
one real-time simulator for the module, a tiny rclpy LifecycleNode for the lifecycle verbs, and
the YAML conversion round-tripped on every capsule_msgs interface and common_interfaces types.

Each CLI run is a child process (the dispatcher tools/capsule_cli.py, in its own process group,
proven gone when it returns). No assertion here depends on wall time: `topic hz` is held to
the model-time rate of the stamps (exactly 1000 Hz); its wall-clock rate at RTF 1 (once asserted
as 1000 +- 20 Hz) is a figure of the machine as much as of the simulator and is printed by
bench/topic_hz.py, as a ratio to the model-time rate measured in the same run.
"""
from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import time

import pytest
import yaml

from rosproc import REPO_ROOT, ProcessTracker, group_members, project_env, ros_client  # noqa: F401

CLI = [sys.executable, str(REPO_ROOT / "tools" / "capsule_cli.py")]
START_TIMEOUT = 240  # a cold numba cache compiles the model for ~1 min


class Run:
    def __init__(self, argv: list[str]) -> None:
        self.argv = argv
        self.popen = subprocess.Popen([*CLI, *argv], cwd=REPO_ROOT, env=project_env(), text=True,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                                      stdin=subprocess.DEVNULL)

    def result(self, timeout: float = 60.0) -> "Run":
        try:
            self.out, self.err = self.popen.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.popen.pid, 9)
            self.out, self.err = self.popen.communicate()
            pytest.fail(f"capsule {' '.join(self.argv)}: no exit within {timeout} s\n{self.out}\n{self.err}")
        self.rc = self.popen.returncode
        deadline = time.monotonic() + 5
        while group_members(self.popen.pid) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not group_members(self.popen.pid), f"capsule {' '.join(self.argv)} left processes behind"
        return self

    def __str__(self) -> str:
        return f"capsule {' '.join(self.argv)} -> {self.rc}\nstdout:\n{self.out}\nstderr:\n{self.err}"


def capsule(*argv: str, timeout: float = 60.0) -> Run:
    return Run(list(argv)).result(timeout)


def parallel(*commands: list[str], timeout: float = 60.0) -> list[Run]:
    runs = [Run(list(c)) for c in commands]
    return [r.result(timeout) for r in runs]


def ok(run: Run) -> str:
    assert run.rc == 0, str(run)
    return run.out


def bad_input(run: Run, *expect: str) -> str:
    """Exit 2, one line on stderr, no traceback, nothing on stdout."""
    assert run.rc == 2, str(run)
    lines = run.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in run.err, str(run)
    for e in expect:
        assert e in lines[0], str(run)
    return lines[0]


# --- the simulator, once for the module ---------------------------------------------------------

@pytest.fixture(scope="module")
def sim():
    tracker = ProcessTracker()
    try:
        proc = tracker.start_python(["-m", "capsule_sim.sim_node", "--ros-args", "-p", "real_time_factor:=1.0",
                                     "-p", "fold:=case3"], name="sim")
        proc.wait_for_line(r"running \(real-time", timeout=START_TIMEOUT)
        yield proc
        assert proc.alive, proc.output()
    finally:
        tracker.close()  # stopped, every process proven gone


def yaml_docs(text: str) -> list:
    return [d for d in yaml.safe_load_all(text) if d is not None]


def test_topic_list_node_list_service_list_show_the_simulator(sim):
    topics, plain, nodes, services, info, node_info = parallel(
        ["topic", "list", "-t"], ["topic", "list"], ["node", "list"], ["service", "list", "-t"],
        ["topic", "info", "/capsule/state", "-v"], ["node", "info", "/capsule_sim"])
    listed = dict(re.fullmatch(r"(\S+) \[(.+)\]", line).groups() for line in ok(topics).splitlines())
    for name, typ in {"/capsule/state": "capsule_msgs/msg/CapsuleState",
                      "/capsule/state_batch": "capsule_msgs/msg/CapsuleStateBatch",
                      "/capsule/events": "capsule_msgs/msg/HybridEventArray",
                      "/coil/status": "capsule_msgs/msg/CoilDriverStatus",
                      "/coil/command": "capsule_msgs/msg/ExcitationCommand",
                      "/clock": "rosgraph_msgs/msg/Clock"}.items():
        assert listed.get(name) == typ, str(topics)
    assert set(ok(plain).split()) >= set(listed) - {"/parameter_events", "/rosout"}
    assert ok(nodes).split() == ["/capsule_sim"], str(nodes)  # the inspector's own node is hidden
    assert "/sim/pause [std_srvs/srv/SetBool]" in ok(services).splitlines()
    assert "/capsule_sim/set_parameters [rcl_interfaces/srv/SetParameters]" in services.out.splitlines()
    text = ok(info)
    assert text.startswith("Type: capsule_msgs/msg/CapsuleState\n")
    assert "Publisher count: 1" in text and "Node name: capsule_sim" in text
    assert "Reliability: RELIABLE" in text and "Topic type hash: RIHS01_" in text
    text = ok(node_info)
    assert text.splitlines()[0] == "/capsule_sim"
    subs = text.split("  Subscribers:\n")[1].split("  Publishers:\n")[0]
    assert "    /coil/command: capsule_msgs/msg/ExcitationCommand" in subs
    assert "    /sim/pause: std_srvs/srv/SetBool" in text.split("  Service Servers:\n")[1]


def last_rate(run: Run) -> tuple[float, int]:
    m = re.findall(r"average rate: ([\d.]+)\n\tmin: \S+ max: \S+ std dev: \S+ window: (\d+)", ok(run))
    assert m, str(run)
    return float(m[-1][0]), int(m[-1][1])


def test_topic_hz_state_is_1000_hz_in_sim_time(sim):
    wall, simt, bw = parallel(["topic", "hz", "/capsule/state", "--window", "5000", "--duration", "7"],
                              ["topic", "hz", "/capsule/state", "--window", "5000", "--duration", "7", "--use-sim-time"],
                              ["topic", "bw", "/capsule/state_batch", "--duration", "3"])
    # on the wall clock: a rate over a window of received messages, reported as ros2cli does;
    # its value is the machine's as much as the simulator's (bench/topic_hz.py prints it)
    rate, window = last_rate(wall)
    assert rate > 0 and window > 0, str(wall)
    assert "sim time" not in wall.err, str(wall)
    rate, window = last_rate(simt)
    # stamps are model time: consecutive ones exactly 1 ms apart. hz subscribes BEST_EFFORT (as
    # ros2cli's does), so a sample may be lost under load: that is a 2 ms period and 0.2 Hz less
    # over 5000; the rate is allowed two such losses, the shortest period must be exact
    assert window >= 4000 and abs(rate - 1000.0) <= 0.4, str(simt)
    periods = re.findall(r"min: ([\d.]+)s max: ([\d.]+)s", simt.out)
    assert periods and periods[-1][0] == "0.001000", str(simt)
    assert "sim time (header.stamp)" in simt.err
    m = re.findall(r"([\d.]+) (B|KB|MB)/s from (\d+) messages", ok(bw))
    assert m and int(m[-1][2]) >= 50, str(bw)
    assert "Message size mean:" in bw.out


def test_topic_echo_once_prints_the_drivers_status_as_yaml(sim):
    full, field, csv = parallel(["topic", "echo", "/coil/status", "--once"],
                                ["topic", "echo", "/coil/status", "--once", "--field", "state_label"],
                                ["topic", "echo", "/capsule/state_batch", "--once", "--csv", "--full"])
    assert ok(full).rstrip().endswith("\n---")
    (doc,) = yaml_docs(full.out)
    assert doc["state"] == 2 and doc["state_label"] == "active" and doc["driver"] == "sim"
    assert isinstance(doc["applied_amplitude"], float) and doc["applied_amplitude"] >= 0.0
    assert set(doc["header"]) == {"stamp", "frame_id"} and set(doc["header"]["stamp"]) == {"sec", "nanosec"}
    assert yaml_docs(ok(field)) == ["active"]
    values = ok(csv).strip().split(",")
    assert len(values) > 16 * 50  # every sample of every array: nothing abbreviated with --full


def test_topic_echo_abbreviates_arrays_unless_full(sim):
    run = capsule("topic", "echo", "/capsule/state_batch", "--once", "--truncate-length", "4")
    (doc,) = yaml_docs(ok(run))
    assert doc["x_c"][-1] == "..." and len(doc["x_c"]) == 5 and all(isinstance(v, float) for v in doc["x_c"][:4])


def test_param_get_list_dump_describe(sim):
    get, bare, names, dump, desc = parallel(
        ["param", "get", "/capsule_sim", "capsule.mu"], ["param", "get", "/capsule_sim", "capsule.mu", "--hide-type"],
        ["param", "list", "/capsule_sim"], ["param", "dump", "/capsule_sim"],
        ["param", "describe", "/capsule_sim", "real_time_factor"])
    assert ok(get).strip() == "Double value is: 0.2293"
    assert ok(bare).strip() == "0.2293"
    assert "  capsule.mu" in ok(names).splitlines() and "  real_time_factor" in names.out.splitlines()
    params = yaml.safe_load(ok(dump))["/capsule_sim"]["ros__parameters"]
    assert params["capsule"]["mu"] == 0.2293 and params["real_time_factor"] == 1.0 and params["fold"] == "case3"
    assert "Min value: 0.001" in ok(desc) and "Max value: 1000.0" in desc.out


def test_param_set_out_of_range_is_refused_with_the_nodes_reason(sim):
    run, ro = parallel(["param", "set", "/capsule_sim", "real_time_factor", "5000"],
                       ["param", "set", "/capsule_sim", "capsule.mu", "0.3"])
    assert run.rc == 1 and run.out == "", str(run)
    (line,) = run.err.strip().splitlines()
    assert "Set parameter failed" in line and "out of range" in line and "5000" in line, str(run)
    assert ro.rc == 1 and "read-only" in ro.err, str(ro)
    # an integer for a double parameter is taken as that double (ros2cli would refuse the type)
    assert ok(capsule("param", "set", "/capsule_sim", "real_time_factor", "1")).strip() == "Set parameter successful"
    assert ok(capsule("param", "get", "/capsule_sim", "real_time_factor", "--hide-type")).strip() == "1.0"


def test_topic_pub_over_limit_amplitude_is_one_more_refusal(sim, ros_client):
    from capsule_msgs.msg import CoilDriverStatus
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    got: list = []
    ros_client.create_subscription(CoilDriverStatus, "/coil/status", got.append,
                                   QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10))
    deadline = time.monotonic() + 20
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    assert got, "no /coil/status"
    before = got[-1].commands_refused
    run = capsule("topic", "pub", "/coil/command", "capsule_msgs/msg/ExcitationCommand",
                  "{amplitude: 0.5, frequency: 45.0, header: auto}", "--once")
    assert "publishing #1: capsule_msgs.msg.ExcitationCommand(" in ok(run), str(run)
    deadline = time.monotonic() + 20
    while got[-1].commands_refused == before and time.monotonic() < deadline:
        time.sleep(0.05)
    n = len(got)
    deadline = time.monotonic() + 20
    while len(got) < n + 10 and time.monotonic() < deadline:  # ten more statuses: no second refusal
        time.sleep(0.05)
    last = got[-1]
    assert last.commands_refused == before + 1, (before, last)
    assert "0.5" in last.last_refusal and "peak" in last.last_refusal, last.last_refusal
    assert last.state_label == "active" and last.applied_amplitude == 0.0


def test_bad_input_is_one_line_and_exit_2(sim):
    runs = parallel(
        ["topic", "echo", "/no/such/topic", "--timeout", "1"],
        ["topic", "hz", "/no/such/topic", "--timeout", "1"],
        ["node", "info", "/nobody", "--timeout", "1"],
        ["param", "get", "/nobody", "x", "--timeout", "1"],
        ["topic", "echo", "/coil/status", "std_msgs/msg/String"],
        ["topic", "pub", "/coil/command", "std_msgs/msg/String", "{data: hi}", "--once"],
        ["service", "call", "/sim/pause", "std_srvs/srv/Trigger"],
        ["topic", "pub", "/coil/command", "nope_msgs/msg/Nope", "{}"],
        ["topic", "echo", "/coil/status", "capsule_msgs/msg/NoSuchType"],
        ["topic", "pub", "/coil/command", "capsule_msgs/msg/ExcitationCommand", "{amplitude: [0.1"],
        ["topic", "pub", "/coil/command", "capsule_msgs/msg/ExcitationCommand", "{amp: 0.1}"],
        ["topic", "pub", "/coil/command", "capsule_msgs/msg/ExcitationCommand", "{amplitude: fast}"],
        ["service", "call", "/sim/pause", "std_srvs/srv/SetBool", "{data: true"],
        ["param", "get", "/capsule_sim", "no.such.parameter"],
        ["param", "set", "/capsule_sim", "real_time_factor", "[1, a"],
        ["topic", "hz"],
        ["topic", "echo", "/coil/status", "--field", "no_such_field"],
        ["topic", "list", "--domain-id", "999"],
        ["service", "call", "/sim/pause", "std_srvs/srv/NoSuch", "{data: true}"],
        ["service", "call", "/sim/no_such_service", "std_srvs/srv/SetBool", "{data: true}", "--timeout", "1"],
    )
    expect = [("unknown topic /no/such/topic",), ("unknown topic /no/such/topic",), ("unknown node /nobody",),
              ("unknown node /nobody",), ("has type capsule_msgs/msg/CoilDriverStatus, not std_msgs/msg/String",),
              ("has type capsule_msgs/msg/ExcitationCommand, not std_msgs/msg/String",),
              ("has type std_srvs/srv/SetBool, not std_srvs/srv/Trigger",),
              ("unknown msg type 'nope_msgs/msg/Nope'",), ("unknown msg type 'capsule_msgs/msg/NoSuchType'",),
              ("malformed YAML",), ("has no field 'amp'",), ("amplitude: expected a number",),
              ("malformed YAML",), ("has no parameter 'no.such.parameter'",), ("malformed YAML",),
              ("required",), ("no field 'no_such_field'",), ("--domain-id 999: allowed 0..232",),
              ("unknown srv type 'std_srvs/srv/NoSuch'",), ("unknown service /sim/no_such_service",)]
    assert len(runs) == len(expect)
    for run, e in zip(runs, expect):
        bad_input(run, *e)


LIFECYCLE_NODE = r"""
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

class Probe(LifecycleNode):
    def __init__(self):
        super().__init__("lc_probe", namespace="/inspect")
        self.declare_parameter("refuse_activate", True)

    def on_activate(self, state):
        if self.get_parameter("refuse_activate").value:
            return TransitionCallbackReturn.FAILURE
        return super().on_activate(state)

def main():
    rclpy.init()
    try:
        node = Probe()
        print("READY", flush=True)
        rclpy.spin(node)
    except ExternalShutdownException:
        pass
    finally:
        rclpy.try_shutdown()

try:
    main()
except KeyboardInterrupt:
    pass
"""


def test_lifecycle_get_list_set_on_an_rclpy_lifecycle_node(ros_procs):
    node = ros_procs.start_python(["-c", LIFECYCLE_NODE], name="lc_probe")
    node.wait_for_line("READY", timeout=60)
    name = "/inspect/lc_probe"
    nodes, get, lst = parallel(["lifecycle", "nodes"], ["lifecycle", "get", name], ["lifecycle", "list", name])
    assert name in ok(nodes).split(), str(nodes)
    assert ok(get).strip() == "unconfigured [1]"
    assert "- configure [1]\n\tStart: unconfigured\n\tGoal: configuring" in ok(lst)
    assert ok(capsule("lifecycle", "set", name, "configure")).strip() == "Transitioning successful"
    # one service call at a time in the node's executor: get sees inactive before or after the refusal
    get, refused = parallel(["lifecycle", "get", name], ["lifecycle", "set", name, "activate"])
    assert ok(get).strip() == "inactive [2]"
    assert refused.rc == 1 and refused.err.strip().endswith("Transitioning failed"), str(refused)  # on_activate said no
    allow, unavailable, nobody = parallel(["param", "set", name, "refuse_activate", "false"],
                                          ["lifecycle", "set", name, "cleanup_typo"],
                                          ["lifecycle", "get", "/inspect/not_here", "--timeout", "1"])
    assert ok(allow).strip() == "Set parameter successful"
    bad_input(unavailable, "transition 'cleanup_typo' is not available in state inactive [2]", "activate [3]")
    bad_input(nobody, "unknown node /inspect/not_here")
    assert ok(capsule("lifecycle", "set", name, "3")).strip() == "Transitioning successful"  # activate, by id
    assert ok(capsule("lifecycle", "get", name)).strip() == "active [3]"
    assert node.stop() == 0, node.output()


def test_service_call_pause_stops_the_state_stream(sim, ros_client):
    from capsule_msgs.msg import CapsuleState
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    got: list[float] = []
    ros_client.create_subscription(CapsuleState, "/capsule/state", lambda m: got.append(time.monotonic()),
                                   QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100))
    deadline = time.monotonic() + 20
    while len(got) < 100 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(got) >= 100, "state stream not flowing before the pause"
    run = capsule("service", "call", "/sim/pause", "std_srvs/srv/SetBool", "{data: true}")
    out = ok(run)
    assert out.startswith("requester: making request: std_srvs.srv.SetBool_Request(data=True)")
    resp = yaml.safe_load(out.split("response:\n", 1)[1])
    assert resp["success"] is True and resp["message"].startswith("paused"), str(run)
    try:
        t_paused = time.monotonic()
        hz = capsule("topic", "hz", "/capsule/state", "--duration", "2")
        reports = ok(hz).strip().splitlines()
        assert reports and all(r == "no new messages" for r in reports), str(hz)
        assert not [t for t in got if t > t_paused + 0.5], "state kept arriving while paused"
    finally:
        run = capsule("service", "call", "/sim/pause", "std_srvs/SetBool", "{data: false}")
    assert yaml.safe_load(ok(run).split("response:\n", 1)[1])["success"] is True
    n = len(got)
    deadline = time.monotonic() + 20
    while len(got) < n + 100 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(got) >= n + 100, "state stream did not resume"


# --- YAML conversion round trip (no ROS graph needed) --------------------------------------------

def _interface_names() -> list[str]:
    root = REPO_ROOT / "capsule_msgs"
    names = [f"capsule_msgs/msg/{p.stem}" for p in sorted((root / "msg").glob("*.msg"))]
    names += [f"capsule_msgs/srv/{p.stem}" for p in sorted((root / "srv").glob("*.srv"))]
    return names + [
        "std_msgs/msg/Header", "std_msgs/msg/String", "std_msgs/msg/Char", "std_msgs/msg/Byte",
        "std_msgs/msg/ByteMultiArray", "std_msgs/msg/Float64MultiArray", "std_msgs/msg/UInt8MultiArray",
        "builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration", "rosgraph_msgs/msg/Clock",
        "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistWithCovarianceStamped", "nav_msgs/msg/Odometry",
        "sensor_msgs/msg/JointState", "sensor_msgs/msg/Image", "sensor_msgs/msg/PointCloud2",
        "trajectory_msgs/msg/JointTrajectory", "diagnostic_msgs/msg/DiagnosticArray",
        "rcl_interfaces/msg/ParameterEvent", "rcl_interfaces/msg/ParameterDescriptor",
        "std_srvs/srv/SetBool", "std_srvs/srv/Trigger", "rcl_interfaces/srv/SetParameters",
        "lifecycle_msgs/srv/ChangeState", "lifecycle_msgs/srv/GetAvailableTransitions",
    ]


def _sample(t, k: int):
    """A distinctive value of rosidl type t (k varies it between fields and items)."""
    from rosidl_parser.definition import (AbstractNestedType, AbstractString,
                                          AbstractWString, Array, BasicType, BoundedSequence,
                                          NamespacedType)

    from capsule_inspect.convert import INT_RANGES, _nested_class
    if isinstance(t, NamespacedType):
        return _fill_sample(_nested_class(t)(), k)
    if isinstance(t, (AbstractString, AbstractWString)):
        return f"s{k}: 'quoted' \"x\", ümlaut\n2nd line"
    if isinstance(t, BasicType):
        tn = t.typename
        if tn == "boolean":
            return k % 2 == 0
        if tn in ("float", "double"):
            return 0.25 * k - 3.5 if k % 5 else -1.0e-7 * k  # exact in float32 except the tiny ones
        if tn == "octet":
            return bytes([(37 * k + 200) % 256])
        lo, hi = INT_RANGES[tn]
        return hi - k if k % 2 else max(lo, -k - 1) if lo < 0 else (5 * k) % (hi + 1)
    if isinstance(t, AbstractNestedType):
        n = t.size if isinstance(t, Array) else min(3, t.maximum_size) if isinstance(t, BoundedSequence) else 3
        return [_sample(t.value_type, k + i + 1) for i in range(n)]
    raise AssertionError(t)


def _fill_sample(msg, k: int = 1):
    for i, (name, t) in enumerate(zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES)):
        setattr(msg, name, _sample(t, k + 3 * i))
    return msg


def _message_classes(name: str):
    from capsule_inspect.convert import get_interface
    if "/srv/" in name:
        srv = get_interface(name, "srv")
        return [srv.Request, srv.Response]
    return [get_interface(name, "msg")]


@pytest.mark.parametrize("name", _interface_names())
def test_yaml_round_trip(name):
    from rclpy.serialization import deserialize_message, serialize_message

    from capsule_inspect.convert import from_dict, parse_yaml, to_dict, to_yaml, type_name
    for cls in _message_classes(name):
        msg = _fill_sample(cls())
        text = to_yaml(to_dict(msg))
        back = from_dict(cls, parse_yaml(text))
        assert back == msg, f"{type_name(cls)}:\n{text}"
        # and it is a valid wire message (CDR padding bytes are not initialised: no byte compare)
        assert deserialize_message(serialize_message(back), cls) == msg
        flow = to_yaml(to_dict(msg), flow=True)  # the one-line form a user types for pub/call
        assert from_dict(cls, yaml.safe_load(flow)) == msg
        assert from_dict(cls, {}) == cls()  # fields not named keep their defaults


def test_conversion_details():
    from builtin_interfaces.msg import Time
    from capsule_msgs.msg import CapsuleStateBatch, ExcitationCommand
    from std_msgs.msg import Header

    from capsule_inspect.convert import (ConversionError, TypeLookupError, from_dict, get_interface,
                                         parse_yaml, to_dict, to_yaml)
    assert get_interface("capsule_msgs/ExcitationCommand") is ExcitationCommand
    assert get_interface("capsule_msgs/msg/ExcitationCommand") is ExcitationCommand
    with pytest.raises(TypeLookupError, match="no interface package 'nope'"):
        get_interface("nope/msg/X")
    with pytest.raises(TypeLookupError, match="malformed type name"):
        get_interface("capsule_msgs")
    # NaN and infinities survive YAML
    m = from_dict(CapsuleStateBatch, parse_yaml(to_yaml(to_dict(CapsuleStateBatch(t=[math.nan, math.inf, -math.inf])))))
    assert math.isnan(m.t[0]) and m.t[1] == math.inf and m.t[2] == -math.inf
    # an abbreviated list is refused, not silently shortened
    d = to_dict(CapsuleStateBatch(t=[0.0] * 20), truncate=4)
    assert d["t"] == [0.0] * 4 + ["..."]
    with pytest.raises(ConversionError, match="abbreviated"):
        from_dict(CapsuleStateBatch, d)
    # 'now' / 'auto' stamps from the given clock, as ros2 topic pub does
    stamp = Time(sec=12, nanosec=34)
    cmd = from_dict(ExcitationCommand, {"header": "auto", "amplitude": 1}, now=lambda: stamp)
    assert cmd.header.stamp == stamp and cmd.amplitude == 1.0
    assert from_dict(Header, {"stamp": "now"}, now=lambda: stamp).stamp == stamp
    with pytest.raises(ConversionError, match="state: 300 is out of range for uint8"):
        from_dict(get_interface("capsule_msgs/CoilDriverStatus"), {"state": 300})
    with pytest.raises(ConversionError, match="header.stamp.sec: expected an integer"):
        from_dict(ExcitationCommand, {"header": {"stamp": {"sec": "x"}}})
