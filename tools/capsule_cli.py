"""The `./capsule` entry point: one table of subcommands, each a module with `main(argv)`.

Each package owns its subcommands; this file only dispatches, so adding a subcommand is one
line in SUBCOMMANDS. A subcommand module must expose `main(argv: list[str]) -> int`.
"""
from __future__ import annotations

import importlib
import os
import sys
from capsule_graph import exits

# name -> (module, one-line help). Modules are imported only when their subcommand runs.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "classify": ("capsule_model.cli", "classify the steady motion at (A, f): P-l-m-n, V_avg"),
    "simulate": ("capsule_model.cli", "integrate the hybrid model and write an .npz"),
    "fit-folds": ("capsule_model.cli", "compute F_x (Eq. 14), fit F_b (Eq. 15), write presets"),
    "sweep": ("capsule_analysis.cli", "bifurcation diagrams and crossing maps over (A, f), local pool or Dask"),
    "continue": ("capsule_analysis.cli", "path-following of periodic orbits in A: folds, period doubling, V_avg = 0"),
    "sim": ("capsule_sim.sim_cli", "run the simulator node: --params FILE --fold caseN --rtf R | --fast"),
    "coil": ("capsule_coil.node_cli", "run a coil driver as its own lifecycle node: --driver NAME [--params FILE] [-p NAME:=VALUE] [--use-sim-time] [--activate]"),
    "coil-check": ("capsule_coil.conformance", "conformance suite of a coil driver: --driver NAME|FILE.py:Class [--set KEY=VALUE] [--json]; one row per check, exit 1 if any fails"),
    "amplifier-sim": ("capsule_coil.amplifier_sim", "a simulated serial amplifier on a pseudo-terminal for serial_coil (prints PORT /dev/pts/N)"),
    "control": ("capsule_control.cli", "run the fold-crossing controller node: --params FILE, -p NAME:=VALUE, --check"),
    "replay-controller": ("capsule_bringup.replay_ros", "a recorded run's inputs through the controller logic (or, --over-ros, a player into a live controller node), commands compared with the recorded ones (exit 1 at the first divergence); --closed-loop [-p NAME:=VALUE]: the recorded scenario re-run without ROS, recorded and new outcome side by side"),
    "demo": ("capsule_bringup.demo", "whole suite: recorder, simulator, controller crossing a fold [--fold caseN|--fold-train FILE] [--fast] [--json]"),
    "trial": ("capsule_bringup.trial", "virtual trial: strategies through a seeded population of fold trains (--prior FILE --folds N --population M [--strategy NAME ...] [--replay SEED [--bag PATH]])"),
    "crossing-map": ("capsule_analysis.mapgen", "recompute the controller's crossing map from the model (config/crossing_map.yaml)"),
    "record": ("capsule_bag.cli", "record topics into a rosbag2-layout MCAP bag (prints READY)"),
    "play": ("capsule_bag.cli", "replay a bag with its recorded timing (pause/resume/set_rate)"),
    "info": ("capsule_bag.cli", "what `ros2 bag info` prints, plus sequence gaps"),
    "analyze": ("capsule_analysis.analyze", "summary of a recorded run (V_avg, crossing events, modes) + PNGs"),
    "bag": ("capsule_bag.cli", "bag maintenance: `bag recover FILE` rewrites a damaged bag"),
    "view": ("capsule_view.cli", "the run in Foxglove: `view --live` bridges the running suite, `view BAG` replays (WebSocket, port 8765)"),
    "topic": ("capsule_inspect.cli", "ros2 topic without ros2cli: list, info, hz, bw, echo, pub"),
    "node": ("capsule_inspect.cli", "ros2 node: list, info"),
    "param": ("capsule_inspect.cli", "ros2 param: list, get, set, dump, describe (through the node's parameter services)"),
    "service": ("capsule_inspect.cli", "ros2 service: list, type, call (request and response as YAML)"),
    "lifecycle": ("capsule_inspect.cli", "ros2 lifecycle: nodes, get, list, set (lifecycle_msgs)"),
}


# A subcommand option that hands the command to another package's module: capsule_control owns
# replay-controller but must not import the analyses, which own its --closed-loop re-run.
OPTION_ROUTES: dict[tuple[str, str], str] = {
    ("replay-controller", "--closed-loop"): "capsule_analysis.replay_closed_loop",
}


# Subcommands that run a ROS node until SIGINT (exit 0 when stopped that way, as ROS nodes do).
NODE_SUBCOMMANDS = {"sim", "control", "record", "play", "coil"}

# `--domain-id N` on every subcommand that joins a ROS graph, defined once here. For these the
# option is taken out of the arguments and becomes ROS_DOMAIN_ID of the process (and of every
# child it starts) before the subcommand runs: rclpy reads it at init. (coil-check joins the
# graph with --node, view with --live; elsewhere they accept it and join nothing.)
DOMAIN_SUBCOMMANDS = {"sim", "control", "record", "play", "coil", "coil-check", "view"}
# These parse --domain-id themselves (the demo allocates a free domain when it is not given;
# the inspection verbs pass it to rclpy.init): the same check here, the option left to them.
OWN_DOMAIN_OPTION = {"demo", "topic", "node", "param", "service", "lifecycle"}
DOMAIN_RANGE = (0, 232)     # what Fast DDS accepts on Linux (the port formula's limit)
DOMAIN_HELP = ("  --domain-id N         ROS_DOMAIN_ID of the graph to join (default: $ROS_DOMAIN_ID, "
               "else 0; a demo prints its domain)")


class BadDomain(ValueError):
    pass


def domain_id(text: str) -> int:
    """The one check of a ROS domain id given on a command line."""
    try:
        v = int(text)
    except ValueError:
        raise BadDomain(f"--domain-id {text!r}: not an integer") from None
    if not DOMAIN_RANGE[0] <= v <= DOMAIN_RANGE[1]:
        raise BadDomain(f"--domain-id {v}: allowed {DOMAIN_RANGE[0]}..{DOMAIN_RANGE[1]}")
    return v


def take_domain_id(argv: list[str], keep: bool = False) -> tuple[list[str], int | None]:
    """argv without `--domain-id N` / `--domain-id=N` (unless keep), and N (checked; the last
    one given wins, as argparse would); BadDomain naming what was wrong."""
    out: list[str] = []
    found: int | None = None
    i = 0
    while i < len(argv):
        a = argv[i]
        if a == "--":                      # everything after it belongs to the subcommand
            out += argv[i:]
            break
        if a == "--domain-id" or a.startswith("--domain-id="):
            if a == "--domain-id":
                if i + 1 >= len(argv):
                    raise BadDomain("--domain-id: expected a number N")
                text, step = argv[i + 1], 2
            else:
                text, step = a.split("=", 1)[1], 1
            found = domain_id(text)
            if keep:
                out += argv[i:i + step]
            i += step
            continue
        out.append(a)
        i += 1
    return out, found


class QuietPipe:
    """stdout or stderr that a reader may stop reading (`./capsule info BAG | head -1`): at the
    first broken pipe the stream's descriptor is pointed at /dev/null, so the command goes on
    and ends as it would have (a demo still stops its children and closes its bag) with its own
    exit code, and neither it nor the interpreter's last flush prints a BrokenPipeError."""

    def __init__(self, stream) -> None:
        self._stream = stream

    def _broken(self) -> None:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self._stream.fileno())
        os.close(devnull)

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._broken()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._broken()
            self._stream.flush()     # what was buffered goes to /dev/null, not to the next flush

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def usage() -> str:
    width = max(len(n) for n in SUBCOMMANDS)
    lines = ["usage: ./capsule SUBCOMMAND [options]   (./capsule SUBCOMMAND --help for its options)",
             "", "subcommands:"]
    lines += [f"  {n.ljust(width)}  {h}" for n, (_, h) in SUBCOMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return exits.OK
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"capsule: unknown subcommand {name!r}\n\n{usage()}", file=sys.stderr)
        return exits.BAD_INPUT
    if name in DOMAIN_SUBCOMMANDS or name in OWN_DOMAIN_OPTION:
        try:
            rest, domain = take_domain_id(rest, keep=name in OWN_DOMAIN_OPTION)
        except BadDomain as exc:
            print(f"capsule {name}: {exc}", file=sys.stderr)
            return exits.BAD_INPUT
        if domain is not None and name in DOMAIN_SUBCOMMANDS:
            os.environ["ROS_DOMAIN_ID"] = str(domain)
    target = next((m for (n, opt), m in OPTION_ROUTES.items() if n == name and opt in rest), SUBCOMMANDS[name][0])
    module = importlib.import_module(target)
    try:
        try:
            return int(module.main([name, *rest]) or 0)
        finally:
            if name in DOMAIN_SUBCOMMANDS and ("-h" in rest or "--help" in rest):
                print(f"\noption of every subcommand that joins a ROS graph (./capsule):\n{DOMAIN_HELP}")
    except KeyboardInterrupt:
        # SIGINT is how a ROS node is asked to stop: a node that got it late (inside its own
        # shutdown) has still stopped cleanly. Any other command was interrupted.
        return exits.OK if name in NODE_SUBCOMMANDS else exits.INTERRUPTED


if __name__ == "__main__":
    sys.stdout, sys.stderr = QuietPipe(sys.stdout), QuietPipe(sys.stderr)
    sys.exit(main(sys.argv[1:]))
