"""capsule_params: the one parameter system (spec, checker, error, declaration on a node)."""
from __future__ import annotations

import pytest

from capsule_params import ParameterError, Spec, check, check_table, declare

K = Spec(62.0, 0.0, 1e6, "N/m", "primary spring stiffness", lo_open=True)


@pytest.mark.parametrize("spec, value, message", [
    (K, -5.0, "invalid parameter capsule.k = -5.0: allowed (0, 1e+06] N/m"),
    (K, 0.0, "invalid parameter capsule.k = 0.0: allowed (0, 1e+06] N/m"),          # open end
    (K, float("nan"), "invalid parameter capsule.k = nan: allowed (0, 1e+06] N/m"),
    (K, True, "invalid parameter capsule.k = True: allowed a number in (0, 1e+06] N/m"),
    (Spec(3, 1, 100), 2.5, "invalid parameter capsule.k = 2.5: allowed an integer in [1, 100]"),
    (Spec(1.0, 0.0, 1.0, "s", hi_open=True), 1.0, "invalid parameter capsule.k = 1.0: allowed [0, 1) s"),
    (Spec(False), 1, "invalid parameter capsule.k = 1: allowed true or false"),
    (Spec("x", nonempty=True), "", "invalid parameter capsule.k = '': allowed a non-empty string"),
    (Spec("sim", meaning="which driver"), 3, "invalid parameter capsule.k = 3: allowed a string: which driver"),
    (Spec(["a"], choices=("a", "b")), ["a", "c"], "invalid parameter capsule.k = 'c': allowed some of a, b"),
])
def test_refusal_names_parameter_value_and_allowed_range(spec, value, message):
    with pytest.raises(ParameterError) as exc:
        check(spec, "capsule.k", value)
    assert str(exc.value) == message
    assert (exc.value.name, exc.value.allowed) == ("capsule.k", message.split(": allowed ", 1)[1])


@pytest.mark.parametrize("spec, value, expect", [
    (K, 1e6, 1e6), (K, 62, 62.0), (K, "1e6", 1e6),            # closed end; int -> float; YAML 1.1 text
    (Spec(3, 1, 100), 7.0, 7), (Spec(["a"]), "b", ["b"]), (Spec([""]), [""], []),
])
def test_accepted_values_come_back_in_the_spec_type(spec, value, expect):
    out = check(spec, "p", value)
    assert out == expect and type(out) is type(expect)


def test_check_table_fills_defaults_and_refuses_unknown_names():
    table = {"a": Spec(1.0, 0.0, 2.0), "b": Spec(True)}
    assert check_table(table, {"a": 2}) == {"a": 2.0, "b": True}
    with pytest.raises(ParameterError, match=r"invalid parameter c = 1: allowed a parameter of the thing"):
        check_table(table, {"c": 1}, what="the thing")


def test_declare_puts_the_table_on_a_real_node_with_ranges_and_read_only():
    import rclpy
    from rcl_interfaces.msg import ParameterType
    from rclpy.node import Node

    table = {"k": K, "n": Spec(3, 1, 100, dynamic=True), "topics": Spec(["a"]), "name": Spec("x")}
    rclpy.init()
    try:
        node = Node("params_probe")
        got = declare(node, table, {"k": 100, "topics": []})
        assert got == {"k": 100.0, "n": 3, "topics": [], "name": "x"}
        d = node.describe_parameter("k")
        assert d.type == ParameterType.PARAMETER_DOUBLE and d.read_only
        assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 1e6)
        assert "range (0, 1e+06] N/m" in d.description
        n = node.describe_parameter("n")
        assert not n.read_only and (n.integer_range[0].from_value, n.integer_range[0].to_value) == (1, 100)
        assert node.get_parameter("k").value == 100.0 and node.get_parameter("topics").value == [""]
        assert not node.set_parameters([rclpy.parameter.Parameter("n", value=200)])[0].successful  # ROS range
        node.destroy_node()
    finally:
        rclpy.shutdown()


@pytest.mark.parametrize("argv", [
    ["-m", "capsule_sim.sim_node"],                       # ros2 run capsule_sim sim_node
    ["-m", "capsule_coil.node"],                          # ros2 run capsule_coil coil_node
    ["-m", "capsule_control.node"],                       # ros2 run capsule_control controller_node
    ["tools/capsule_cli.py", "record", "--suite", "-o", "{out}"],
    ["tools/capsule_cli.py", "play", "{bag}"],
], ids=["sim_node", "coil_node", "controller_node", "record", "play"])
@pytest.mark.parametrize("how", ["-p", "params-file"])
def test_a_text_use_sim_time_is_refused_in_one_line_exit_2(argv, how, tmp_path):
    """rclpy declares use_sim_time itself (a bool) and raised InvalidParameterTypeException with a
    traceback, exit 1 (the recorder after creating its bag directory): one line naming it, exit
    2, no bag. (`yes` is YAML 1.1's true for rcl, so the text here is `maybe`.)"""
    import subprocess
    import sys

    from capsule_bag import synthetic
    from rosproc import REPO_ROOT
    synthetic.write_bag(tmp_path / "bag", 0.05)
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    use_sim_time: maybe\n")
    ros = ["--ros-args", "-p", "use_sim_time:=maybe"] if how == "-p" else ["--ros-args", "--params-file", str(params)]
    argv = [a.format(out=tmp_path / "rec", bag=tmp_path / "bag") for a in argv]
    r = subprocess.run([sys.executable, *argv, *ros], capture_output=True, text=True, cwd=REPO_ROOT, timeout=120)
    out = (r.stdout + r.stderr).strip().splitlines()
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    assert len(out) == 1 and "use_sim_time" in out[0] and "maybe" in out[0], out
    assert not (tmp_path / "rec").exists()


@pytest.mark.parametrize("rel", ["config/crossing_map.yaml", "config/fold_table.yaml", "config/controller.yaml"])
def test_load_data_reads_the_suites_yaml_files_as_yaml_safe_load_does(rel):
    """load_data (libyaml's parser when PyYAML has it) builds the same values, key order and
    types included, as PyYAML's pure-Python safe_load, on the data files the suite reads most."""
    import yaml

    from capsule_params import load_data, repo_root

    text = (repo_root() / rel).read_text()
    fast, slow = load_data(text), yaml.safe_load(text)
    assert yaml.__with_libyaml__            # the pinned PyYAML wheel has it: the fast path is the one tested
    assert fast == slow and repr(fast) == repr(slow)
