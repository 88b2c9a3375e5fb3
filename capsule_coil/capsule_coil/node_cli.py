"""`./capsule coil`: start the coil driver lifecycle node (capsule_coil.node) with a few flags;
`./capsule coil install PATH` / `uninstall PATH` / `installed`: a lab's driver package
(capsule_coil.install).

Flags become ROS arguments (`--ros-args --params-file FILE -p name:=value`), so everything here
can also be done with `coil_node --ros-args ...` (the console script).
"""
from __future__ import annotations

import sys
from pathlib import Path

from capsule_params.cli import Parser
from capsule_graph import exits


def main(argv: list[str]) -> int:
    if len(argv) > 1 and argv[1] in ("install", "uninstall", "installed"):   # a lab's driver package
        from .install import main as install_main
        return install_main(argv[1:])
    ap = Parser(prog=f"./capsule {argv[0]}", description=__doc__.splitlines()[0])
    ap.add_argument("--driver", default="sim", help="driver name from the registry (entry points "
                    "`capsule_coil.drivers`: ./capsule coil-check --list); a lab's package: ./capsule coil "
                    "install PATH")
    ap.add_argument("--params", action="append", default=[], metavar="FILE",
                    help="ROS parameter file (repeatable; node name `driver`, or `/**`)")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter, ROS syntax (repeatable): coil.<limit>, coil.<driver>.<setting>, "
                         "update_rate, status_rate")
    ap.add_argument("--namespace", default="/coil", help="namespace of the node and its topics (default /coil)")
    ap.add_argument("--use-sim-time", action="store_true", help="tick on /clock (model time) instead of "
                    "the monotonic clock")
    ap.add_argument("--activate", action="store_true", help="configure and activate at start")
    ap.add_argument("--wait-for-recorder", nargs="?", const="capsule_recorder", default=None, metavar="NODE",
                    help="publish nothing until the recorder NODE is matched on /coil/status and /coil/applied")
    a = ap.parse_args(argv[1:])
    from .registry import INSTALL_HINT, drivers
    if a.driver not in drivers():
        print(f"coil: --driver {a.driver}: no such driver installed (installed: {', '.join(drivers())}); "
              f"{INSTALL_HINT}", flush=True)
        return exits.BAD_INPUT
    ros = ["--ros-args", "-p", f"driver:={a.driver}"]
    for f in a.params:
        if not Path(f).is_file():   # before rcl, whose refusal is a parser location, not a reason
            why = "a directory, not a parameter file" if Path(f).is_dir() else "no such file"
            print(f"coil: --params {f}: {why}", file=sys.stderr, flush=True)
            return exits.BAD_INPUT
        ros += ["--params-file", f]
    if a.use_sim_time:
        ros += ["-p", "use_sim_time:=true"]
    for p in a.param:
        if ":=" not in p:
            print(f"coil: -p {p}: expected NAME:=VALUE", flush=True)
            return exits.BAD_INPUT
        ros += ["-p", p]
    from .node import main as node_main  # ROS imports only when running
    return node_main(["coil_node", "--namespace", a.namespace, *(["--activate"] if a.activate else []),
                      *(["--wait-for-recorder", a.wait_for_recorder] if a.wait_for_recorder else []), *ros])
