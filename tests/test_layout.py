"""The package layout's promises: what each package may import, checked in clean interpreters.

- capsule_model is pure: it imports with no ROS on sys.path at all;
- capsule_coil (contract, drivers, registry) imports without numba, scipy or the model, so a
  lab installs a hardware driver without the physics;
- capsule_analysis imports no ROS;
- drivers are found through the `capsule_coil.drivers` entry points, not a list in our code.
"""
from __future__ import annotations

import subprocess
import sys

import pytest

from rosproc import REPO_ROOT


def _run(code: str, env_extra: dict[str, str] | None = None, isolated: bool = False) -> subprocess.CompletedProcess:
    import os

    env = dict(os.environ, **(env_extra or {}))
    argv = [sys.executable, "-c", code]
    return subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=REPO_ROOT, env=env)


BLOCK_ROS = """
import importlib.abc, sys
class NoRos(importlib.abc.MetaPathFinder):
    # rclpy and every ROS Python package are not there for this interpreter
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('rclpy', 'rosidl_runtime_py', 'rpyutils', 'capsule_msgs', 'std_msgs',
                                  'builtin_interfaces', 'rosgraph_msgs', 'rcl_interfaces', 'lifecycle_msgs'):
            raise ModuleNotFoundError(f'No module named {name!r} (no ROS here)')
sys.meta_path.insert(0, NoRos())
"""


def test_capsule_model_imports_without_rclpy_on_the_path():
    code = BLOCK_ROS + (
        "try:\n    import rclpy\nexcept ModuleNotFoundError:\n    pass\nelse:\n    raise SystemExit('rclpy importable')\n"
        "import capsule_model\nm = capsule_model.Model.build(fold=capsule_model.load_fold('case3'))\n"
        "st, seg = capsule_model.advance(m, capsule_model.initial_state(m), 0.01, 0.2, 45.0)\n"
        "print(type(m).__name__, len(seg.t) > 0)")
    res = _run(code)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["Model", "True"]


def test_capsule_coil_imports_without_numba_scipy_or_the_model():
    res = _run("import sys, capsule_coil; from capsule_coil import registry; registry.drivers(); "
               "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
               "('numba', 'scipy', 'capsule_model', 'capsule_sim', 'rclpy')); print(bad)")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_capsule_coil_and_its_node_import_without_the_recorder():
    """A lab that installs capsule_coil for its driver gets the graph glue (capsule_graph), not
    the recorder: the driver node's module imports no capsule_bag."""
    res = _run("import sys, capsule_coil.node, capsule_coil.ros, capsule_coil.conformance.node; "
               "print(sorted({m.split('.')[0] for m in sys.modules if m.startswith('capsule_') and m != 'capsule_ws_env'}))")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "['capsule_coil', 'capsule_graph', 'capsule_msgs', 'capsule_params']"


def test_capsule_graph_imports_no_node_package():
    """The glue is imported by every node package and imports none of them."""
    import ast
    for f in (REPO_ROOT / "capsule_graph" / "capsule_graph").rglob("*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            mods = [a.name for a in n.names] if isinstance(n, ast.Import) else \
                [n.module] if isinstance(n, ast.ImportFrom) and n.module and n.level == 0 else []
            assert not [m for m in mods if m.startswith("capsule_")], f"{f.name} imports {mods}"


def test_capsule_analysis_imports_no_ros():
    res = _run("import sys, capsule_analysis.closed_loop, capsule_analysis.mapgen, capsule_analysis.sweeps, "
               "capsule_analysis.continuation, capsule_analysis.executor; "
               "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'capsule_msgs')))")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"


def test_drivers_come_from_the_entry_point_group():
    from importlib.metadata import entry_points

    from capsule_coil import registry

    eps = {ep.name: ep.value for ep in entry_points(group=registry.GROUP)}
    assert eps["sim"] == "capsule_coil.drivers.sim:SimulatedCoil"
    assert eps["rl_coil"] == "capsule_coil.drivers.rl:RLCoil"
    assert set(registry.drivers()) >= {"sim", "rl_coil"}
    with pytest.raises(ValueError, match="coil.driver"):
        registry.make_driver("no_such_driver", registry.CoilLimits())


# Which suite package each package may import (at the top or inside a function): the layering
# of docs/ros-graph.md. capsule_graph and capsule_params are the base; the node packages build on
# them; the analyses use only the simulator's pure modules; bring-up may use everything.
MAY_IMPORT = {
    "capsule_params": set(),
    "capsule_graph": set(),
    "capsule_model": {"capsule_params"},
    "capsule_coil": {"capsule_params", "capsule_graph", "capsule_msgs"},
    "capsule_bag": {"capsule_params", "capsule_graph", "capsule_msgs"},
    "capsule_inspect": {"capsule_params", "capsule_graph", "capsule_msgs"},
    "capsule_sim": {"capsule_params", "capsule_graph", "capsule_msgs", "capsule_model", "capsule_coil"},
    "capsule_control": {"capsule_params", "capsule_graph", "capsule_msgs", "capsule_coil", "capsule_bag"},
    # + the bag's offline core and the graph's pure names: `analyze` and `replay-controller
    # --closed-loop` read recorded runs (PURE_MODULES: no rclpy behind them)
    "capsule_analysis": {"capsule_params", "capsule_model", "capsule_coil", "capsule_sim", "capsule_control",
                         "capsule_bag", "capsule_graph"},
    "capsule_view": {"capsule_params", "capsule_graph", "capsule_msgs", "capsule_model", "capsule_bag"},
    "capsule_bringup": {"capsule_params", "capsule_graph", "capsule_msgs", "capsule_model", "capsule_coil",
                        "capsule_sim", "capsule_control", "capsule_bag", "capsule_analysis", "capsule_view",
                        "capsule_inspect"},
}
# modules of a node package that ROS-free packages (the analyses) may import: no rclpy behind them
PURE_MODULES = {"capsule_sim": {"capsule_sim.sim_runner", "capsule_sim.sim_config"},
                "capsule_control": {"capsule_control.logic", "capsule_control.params", "capsule_control.crossing_map",
                                    "capsule_control.feed"},
                "capsule_coil": {"capsule_coil.contract", "capsule_coil.registry"},
                "capsule_bag": {"capsule_bag.loader", "capsule_bag.reader", "capsule_bag.msgdefs",
                                "capsule_bag.rosbag2_format"},
                "capsule_graph": {"capsule_graph", "capsule_graph.topics", "capsule_graph.ros_time"}}


def _imports(pkg: str) -> dict[str, set[str]]:
    import ast
    out: dict[str, set[str]] = {}
    for f in (REPO_ROOT / pkg / pkg).rglob("*.py"):
        for n in ast.walk(ast.parse(f.read_text())):
            mods = [a.name for a in n.names] if isinstance(n, ast.Import) else \
                [n.module] if isinstance(n, ast.ImportFrom) and n.level == 0 and n.module else []
            for m in mods:
                if m.startswith("capsule_") and m.split(".")[0] != pkg:
                    out.setdefault(m, set()).add(f.name)
    return out


@pytest.mark.parametrize("pkg", sorted(MAY_IMPORT))
def test_each_package_imports_only_the_layers_below_it(pkg):
    bad = {m: sorted(files) for m, files in _imports(pkg).items() if m.split(".")[0] not in MAY_IMPORT[pkg]}
    assert not bad, f"{pkg} imports {bad}"


def test_the_analyses_use_only_the_pure_modules_of_node_packages():
    """capsule_analysis (no ROS) takes the simulator's runner and configuration, the controller's
    logic and the coil contract, never a node module."""
    bad = {m: sorted(f) for m, f in _imports("capsule_analysis").items()
           if m.split(".")[0] in PURE_MODULES and m not in PURE_MODULES[m.split(".")[0]]}
    assert not bad, bad
    res = _run("import sys, capsule_analysis.closed_loop, capsule_analysis.mapgen, capsule_analysis.probability, "
               "capsule_analysis.analyze, capsule_analysis.replay_closed_loop; "
               "print(sorted(m for m in sys.modules if m.endswith(('_node', '.node')) or m.startswith('rclpy')))")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]"
