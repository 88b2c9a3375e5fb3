"""`./capsule sim`: start the simulator node with the repo's parameter files and a few flags.

Flags become ROS arguments (`--ros-args --params-file FILE -p name:=value`), so everything
here can also be done with `python -m capsule_sim.sim_node --ros-args ...`.
"""
from __future__ import annotations

import subprocess
import threading
import sys
from pathlib import Path

import yaml

from capsule_model.presets import repo_root
from capsule_params import Spec
from capsule_params.cli import Parser, option

from capsule_graph import exits

from .sim_config import PARAMETERS


def resolve_params(path: str) -> Path:
    """A params file as given, or under config/sim/ (with or without .yaml)."""
    p = Path(path)
    for cand in (p, repo_root() / "config" / "sim" / p, repo_root() / "config" / "sim" / f"{p}.yaml"):
        if cand.is_file():
            return cand
    if p.is_dir():
        raise _refuse(f"sim: --params {path}: a directory, not a parameter file")
    raise _refuse(f"sim: --params {path}: no such file (also looked in config/sim/)")


def _refuse(msg: str) -> SystemExit:
    print(msg, file=sys.stderr, flush=True)
    return SystemExit(exits.BAD_INPUT)  # bad input: the one exit-code convention (README)


def check_params_file(path: Path) -> None:
    """Refuse a file that is not ROS parameter YAML before rcl does, or that sets nothing for
    this node (e.g. a file keyed to another node, which rcl would ignore silently): one line
    with the reason, exit 2."""
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise _refuse(f"sim: {path}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise _refuse(f"sim: {path}: not valid YAML: {' '.join(str(exc).split())}") from None
    ok = isinstance(data, dict) and data and all(
        isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict) for v in data.values())
    if not ok:
        raise _refuse(f"sim: {path}: expected ROS parameter YAML: `capsule_sim:` (or `/**:`) "
                      "then `ros__parameters:` then name: value")
    mine = [k for k in data if str(k).lstrip("/") in ("capsule_sim", "**")]
    if not mine or not any(data[k]["ros__parameters"] for k in mine):
        raise _refuse(f"sim: {path}: sets no parameter of node capsule_sim (it holds "
                      f"{', '.join(map(str, data))}): refused")


def main(argv: list[str]) -> int:
    ap = Parser(prog=f"./capsule {argv[0]}", description=__doc__.splitlines()[0])
    ap.add_argument("--params", action="append", default=[], metavar="FILE",
                    help="ROS parameter file (repeatable; later files win); names under config/sim/ work too")
    ap.add_argument("--fold", help="fold preset (none, case1..case5, paper-fig2), preset@x_b, or a fold YAML file")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--rtf", type=option(PARAMETERS["real_time_factor"], "--rtf"),
                      help="real-time factor (model s per wall s)")
    mode.add_argument("--fast", action="store_true", help="as fast as lossless subscribers allow")
    ap.add_argument("--duration", type=option(PARAMETERS["duration"], "--duration"),
                    help="model time to run [s], then exit (default: until Ctrl-C)")
    ap.add_argument("--driver", help="coil driver: sim (ideal) or rl_coil")
    ap.add_argument("--required-subscribers", type=option(PARAMETERS["required_subscribers"], "--required-subscribers"),
                    metavar="N",
                    help="wait for N subscribers on the lossless topics before integrating")
    ap.add_argument("--paused", action="store_true", help="start paused")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="any parameter, ROS syntax (repeatable)")
    ap.add_argument("--view", action="store_true", help="also start the live Foxglove view "
                    "(./capsule view --live) and print the address to open")
    ap.add_argument("--view-port", type=option(Spec(8765, 1, 65535), "--view-port"), default=8765, metavar="N",
                    help="port of --view (default 8765)")
    a = ap.parse_args(argv[1:])
    ros = ["--ros-args"]
    for f in a.params:
        path = resolve_params(f)
        check_params_file(path)
        ros += ["--params-file", str(path)]
    sets = {"fold": a.fold, "real_time_factor": a.rtf, "fast": "true" if a.fast else None,
            "duration": a.duration, "coil.driver": a.driver, "required_subscribers": a.required_subscribers,
            "start_paused": "true" if a.paused else None}
    for name, v in sets.items():
        if v is not None:
            ros += ["-p", f"{name}:={v}"]
    for p in a.param:
        if ":=" not in p:
            raise _refuse(f"sim: -p {p}: expected NAME:=VALUE")
        ros += ["-p", p]
    from .sim_node import main as node_main  # ROS imports only when running
    if not a.view:
        return node_main(["capsule_sim", *ros])
    view = start_view(a.view_port, a.fold)
    try:
        return node_main(["capsule_sim", *ros])
    finally:
        view.terminate()
        try:
            view.wait(5)
        except subprocess.TimeoutExpired:
            view.kill()
            view.wait()


def start_view(port: int, fold: str | None) -> "subprocess.Popen[str]":
    """`./capsule view --live` beside this node (an observer: it never slows the simulator);
    prints its address once it serves. It dies with this process (parent-death signal)."""
    import ctypes
    import signal
    import sys

    def child_preexec() -> None:   # PR_SET_PDEATHSIG (1): SIGTERM when this process dies
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)

    argv = [sys.executable, str(repo_root() / "tools" / "capsule_cli.py"), "view", "--live", "--port", str(port),
            *(["--fold", fold] if fold else [])]
    view = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=child_preexec, bufsize=1)
    assert view.stdout is not None
    for line in view.stdout:
        print(f"[view] {line.rstrip()}", flush=True)
        if "READY" in line:
            break
    else:
        raise SystemExit(f"sim: the live view exited with {view.wait()} before serving (see above)")

    def drain() -> None:
        for line in view.stdout:  # type: ignore[union-attr]
            print(f"[view] {line.rstrip()}", flush=True)

    threading.Thread(target=drain, daemon=True).start()
    return view
