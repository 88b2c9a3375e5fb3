"""`./capsule coil-check`: the conformance suite's command line (arguments, the simulated
amplifier started for a serial driver without a port, the table or JSON, the exit code: 0 every
check passed, 1 one failed or the node did not answer, 2 bad usage).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from dataclasses import asdict
from typing import Iterable

from capsule_graph import exits
from capsule_params import Spec
from capsule_params.cli import NegativeValues, option

from ..contract import ParameterError
from .checks import run_checks
from .harness import Row
from .loading import resolve, split_set


def start_amplifier(args: Iterable[str] = ()) -> tuple[subprocess.Popen, str]:
    """The simulated amplifier (amplifier_sim.py) as a child process and the pty it serves."""
    p = subprocess.Popen([sys.executable, "-m", "capsule_coil.amplifier_sim", *args], stdout=subprocess.PIPE,
                         text=True)
    line = p.stdout.readline() if p.stdout else ""
    if not line.startswith("PORT "):
        p.kill()
        p.wait()
        raise RuntimeError(f"simulated amplifier did not start: {line!r}")
    return p, line.split()[1]


def table(rows: list[Row]) -> str:
    """The rows as aligned text, a failed row with its detail."""
    w = max(len(r.check) for r in rows)
    wm = max(len(r.measured) for r in rows)
    lines = [f"{'check'.ljust(w)}  {'measured'.ljust(wm)}  result  limit"]
    for r in rows:
        lines.append(f"{r.check.ljust(w)}  {r.measured.ljust(wm)}  {'pass' if r.passed else 'FAIL'}    {r.limit}"
                     + (f"  [{r.detail}]" if r.detail and not r.passed else ""))
    return "\n".join(lines)


class OneLineParser(NegativeValues, argparse.ArgumentParser):
    """Bad usage is one line naming what was wrong, exit 2 (argparse would print its usage block)."""

    def error(self, message: str):  # type: ignore[override]
        print(f"{self.prog}: {message}", file=sys.stderr)
        raise SystemExit(exits.BAD_INPUT)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "coil-check":
        argv = argv[1:]
    p = OneLineParser(prog="capsule coil-check",
                                description="Run the coil driver contract's conformance checks; one row per check.")
    p.add_argument("--driver", help="registry name (./capsule coil-check --list), module:Class or "
                   "path/to/file.py:Class")
    p.add_argument("--node", nargs="?", const="/coil", default=None, metavar="NAMESPACE",
                   help="check a running driver node over ROS instead (./capsule coil --driver NAME); "
                        "default namespace /coil")
    p.add_argument("--timeout", type=option(Spec(10.0, 0.0, 3600.0, "s", lo_open=True), "--timeout"), default=10.0, help="--node: seconds to wait for the node and "
                   "for each answer")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a driver setting (coil.<driver>.<setting> or <setting>, e.g. port=/dev/ttyUSB0) "
                        "or a limit (coil.<limit> or <limit>, e.g. calibration_tolerance=0.02)")
    p.add_argument("--amplifier-args", default="", help="serial drivers without a port: options for the "
                   "simulated amplifier started for the run (e.g. '--seed 3 --drop 0.02')")
    p.add_argument("--json", action="store_true", help="one JSON object instead of the table")
    p.add_argument("--list", action="store_true", help="list the registered drivers")
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or exits.OK)
    if args.list:
        from ..registry import drivers
        print("\n".join(drivers()))
        return exits.OK
    if args.node is not None:
        if args.driver or args.set:
            print("capsule coil-check: --node checks the node's own driver and settings: no --driver/--set",
                  file=sys.stderr)
            return exits.BAD_INPUT
        return _main_node(args)
    if not args.driver:
        print("capsule coil-check: give --driver NAME (or module:Class), or --node [NAMESPACE]", file=sys.stderr)
        return exits.BAD_INPUT
    try:
        cls = resolve(args.driver)
        limits, settings = split_set(cls, args.set)
    except ParameterError as exc:
        print(f"capsule coil-check: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    amp = None
    note = ""
    try:
        if "port" in getattr(cls, "STRING_PARAMETERS", {}) and not settings.get("port"):
            amp, settings["port"] = start_amplifier(args.amplifier_args.split())
            note = f"against the simulated amplifier on {settings['port']} ({args.amplifier_args or 'defaults'})"
        try:
            cls(limits, **settings)
        except (TypeError, ValueError) as exc:
            print(f"capsule coil-check: cannot create {args.driver}: {exc}", file=sys.stderr)
            return exits.BAD_INPUT
        rows = run_checks(cls, settings, limits)
    except KeyboardInterrupt:
        return exits.INTERRUPTED
    finally:
        if amp is not None:
            amp.terminate()
            try:
                amp.wait(5)
            except subprocess.TimeoutExpired:
                amp.kill()
                amp.wait()
    return report(rows, getattr(cls, "name", args.driver), "in process", note, args.json)


def report(rows: list[Row], name: str, mode: str, note: str, as_json: bool) -> int:
    ok = all(r.passed for r in rows)
    if as_json:
        print(json.dumps({"driver": name, "mode": mode, "note": note, "passed": ok,
                          "checks": [asdict(r) for r in rows]}, indent=1))
    else:
        print(f"coil-check: driver {name} {mode}{' ' + note if note else ''}")
        print(table(rows))
        failed = [r.check for r in rows if not r.passed]
        print(f"coil-check: {len(rows) - len(failed)}/{len(rows)} passed" +
              (f"; FAILED: {', '.join(failed)}" if failed else ""))
    return exits.OK if ok else exits.FAILED


def _main_node(args: argparse.Namespace) -> int:
    from .node import NodeError, run_node_checks   # ROS only here
    try:
        rows, name, settings = run_node_checks(args.node, args.timeout)
    except NodeError as exc:
        print(f"capsule coil-check: {exc}", file=sys.stderr)
        return exits.FAILED
    except KeyboardInterrupt:
        return exits.INTERRUPTED
    shown = ", ".join(f"{k}={v}" for k, v in settings.items())
    return report(rows, name, f"node {'/' + args.node.strip('/')}", f"({shown})" if shown else "", args.json)


if __name__ == "__main__":
    sys.exit(main())
