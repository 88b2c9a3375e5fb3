"""`./capsule demo`: the whole suite (recorder, simulator, controller, a capsule at rest before
a fold) as child processes.

The children are plan.demo_children, the same table demo.launch.py starts, each run as the
executable `ros2 run` would start; they come up in plan.demo_start's order (the simulator and
the controller first, the recorder last: each producer waits for the recorder by name before
its first message, so the bag starts when the run does; with --external-coil the recorder, the
driver node, then simulator and controller). The simulator integrates once the recorder and the
controller have subscribed to its lossless topics, runs a fixed budget of model time and exits
after its subscribers have caught up; the controller is stopped once it says stale (it has taken
every state), the recorder last. The run is judged by judge.judge from the children's exits,
their SUMMARY lines and the bag (runbag.read_bag), never from their log text; the bag also says
what happened: the crossing events of each fold (capsule_model.analysis.CROSSING_EVENTS: x_c past
each fold's far end, which the demo knows and the controller does not, when, how long after the
engagement) and the average speed.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import sys
import time
from pathlib import Path

from capsule_graph import exits
from capsule_graph.log import parse_summary
from capsule_params import Spec, repo_root
from capsule_params.cli import Parser, load_yaml, option

from . import plan
from .domains import run_domain
from .judge import Ended, judge
from .runbag import fold_extents, read_bag
from .supervisor import Child, Supervisor, describe_exit

CLI = str(repo_root() / "tools" / "capsule_cli.py")
# the demo's numeric options, checked before anything starts (the duration's upper end is the
# simulator's `duration` parameter's; ROS_DOMAIN_ID 0..232 as rmw allows on one machine)
DURATION = Spec(12.5, 0.0, 1e7, "s", lo_open=True)
PORT = Spec(8765, 1, 65535)
DOMAIN_ID = Spec(0, 0, 232)


def demo_main(argv: list[str]) -> int:
    ap = Parser(prog="./capsule demo", description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--fold", default="case3", help="fold preset (case2..case5, paper-fig2, preset@x_b)")
    g.add_argument("--fold-train", metavar="FILE", help="fold YAML file (`folds: [...]`), e.g. config/sim/fold_train.yaml")
    ap.add_argument("--fast", action="store_true", help="simulator fast mode (model time as fast as possible)")
    ap.add_argument("--external-coil", metavar="DRIVER", help="run the coil driver DRIVER as its own lifecycle "
                    "node (./capsule coil) and the simulator with coil.driver external (it integrates /coil/applied)")
    ap.add_argument("--coil-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="with --external-coil: a driver node parameter (repeatable), e.g. coil.serial_coil.port:=/dev/ttyUSB0")
    ap.add_argument("--amplifier-sim", action="store_true", help="with --external-coil serial_coil: start the "
                    "simulated amplifier (capsule_coil.amplifier_sim) as a child and point coil.serial_coil.port at its pty")
    ap.add_argument("--json", action="store_true", help="last line: the outcome as one JSON object")
    ap.add_argument("--duration", type=option(DURATION, "--duration"),
                    help="model time budget [s] (default 2.5 + 10 per fold)")
    ap.add_argument("-o", "--output", help="bag directory (default bags/demo-<time>)")
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="simulator parameter (repeatable), e.g. capsule.mu:=0.25")
    ap.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="controller parameter (repeatable), e.g. fixed_cruise:=true")
    ap.add_argument("--controller-params", metavar="FILE", help="controller parameter file")
    ap.add_argument("--verbose", action="store_true", help="echo the children's output on stderr")
    ap.add_argument("--view", action="store_true", help="also start the live Foxglove view "
                    "(./capsule view --live) and print the address to open")
    ap.add_argument("--view-port", type=option(PORT, "--view-port"), default=8765, metavar="N",
                    help="port of --view (default 8765)")
    ap.add_argument("--domain-id", type=option(DOMAIN_ID, "--domain-id"), metavar="N",
                    help="ROS_DOMAIN_ID of the run (default: a free one, held by a lock file, whatever "
                         "ROS_DOMAIN_ID says, so two runs never mix)")
    a = ap.parse_args(argv[1:])
    if a.external_coil is not None:
        from capsule_coil.registry import drivers
        if a.external_coil not in drivers():
            from capsule_coil.registry import INSTALL_HINT
            print(f"demo: --external-coil {a.external_coil!r}: allowed one of {', '.join(drivers())}; "
                  f"{INSTALL_HINT}", file=sys.stderr)
            return exits.BAD_INPUT

    sim_params = {}
    for opt, items in (("--sim-param", a.sim_param), ("--coil-param", a.coil_param)):
        for item in items:
            if not item.partition(":=")[1]:
                print(f"demo: {opt} {item!r}: expected NAME:=VALUE", file=sys.stderr)
                return exits.BAD_INPUT
    for k, v in _items(a.sim_param):
        sim_params[k] = load_yaml(v)
    try:
        extents = fold_extents(a.fold, a.fold_train, sim_params)
    except Exception as exc:  # noqa: BLE001 - refuse before starting anything
        print(f"demo: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    if not extents:
        print(f"demo: refused: {a.fold_train or a.fold!r} has no fold; the demo shows a capsule "
              "crossing folds (use --fold case2..case5, preset@x_b, or --fold-train FILE)", file=sys.stderr)
        return exits.BAD_INPUT
    far_ends = [fe for _, fe in extents]
    # a simulator told state_rate 0 publishes no per-sample /capsule/state (the batches hold
    # every sample): then it is not a topic of the run
    per_sample = sim_params.get("state_rate", 1.0) != 0
    # the controller's parameters are checked before anything starts
    ctl_args = (["--params", a.controller_params] if a.controller_params else [])
    for item in a.controller_param:
        ctl_args += ["-p", item]
    py = sys.executable
    # the controller's own check (`./capsule control --check`: its parameters, its map), in this
    # process: the same reading and the same refusal line, without an interpreter's start-up
    from capsule_control.node import checked, parse_args as control_args
    from capsule_control.params import state_topic
    try:
        values = checked(control_args(ctl_args)[0])[0]
    except SystemExit:    # the controller's option parser or its check said why, in one line
        return exits.BAD_INPUT
    a.control_state_topic = state_topic(values)
    a.coil_check = None
    if a.external_coil:   # the driver's conformance first (in process, its settings): said, recorded
        from .coil_check import CoilCheckRefused, precheck
        try:
            a.coil_check = precheck(py, CLI, a.external_coil, a.coil_param, str(repo_root()))
        except CoilCheckRefused as exc:
            print(f"demo: --external-coil {a.external_coil}: {exc}", file=sys.stderr)
            return exits.BAD_INPUT
    duration = a.duration or plan.default_duration(len(far_ends))
    bag = plan.new_bag_dir(a.output or "", "demo")
    say = (lambda s: print(s, file=sys.stderr, flush=True)) if a.json else (lambda s: print(s, flush=True))
    # a run of its own: a ROS domain no other run holds (lock file), unless the user chose one
    domain, lock = run_domain(a.domain_id, "demo")
    if domain is None:
        return exits.FAILED
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    say(f"demo: ROS_DOMAIN_ID={domain} ({'chosen with --domain-id' if lock is None else 'a domain of its own; --domain-id N to choose'})")
    if a.coil_check is not None:
        from .coil_check import describe
        say(describe(a.coil_check))
    o = plan.DemoOptions(fold=a.fold, fold_train=a.fold_train or "", fast=a.fast, duration=duration,
                         external_coil=a.external_coil or "", coil_params=tuple(_items(a.coil_param)),
                         sim_params=tuple((k, f"{v}") for k, v in sim_params.items()),
                         controller_params=tuple(_items(a.controller_param)),
                         controller_params_file=a.controller_params or "", view=a.view, view_port=a.view_port,
                         linger=0.0, amplifier_sim=a.amplifier_sim)
    kids = plan.demo_children(o, str(bag), duration, a.control_state_topic)
    # what judges the bag once the run ends (the analysis and the model: 1.8 s to import at load
    # 8), imported before the children start rather than after a stop (issue 23: the demo exits
    # within 5 s of a freeze; bench/freeze_exit.py)
    import capsule_analysis.analyze  # noqa: F401
    import capsule_bag.info  # noqa: F401
    import capsule_bag.loader  # noqa: F401
    sup = Supervisor(env=env, cwd=str(repo_root()), echo=a.verbose)
    sup.install_signals()
    from .liveness import LivenessWatch
    # the required parts that show they are alive (~/alive): a frozen one ends the run at once
    watch = LivenessWatch(domain, {c.name: c.node for c in kids if c.node}, sup.mark_frozen, sup.log)
    stuck: str | None = None
    try:
        stuck = _run(sup, kids, a, bag, duration, far_ends, say)
    finally:
        sup.stop_all()
        watch.close()
        if lock is not None:
            lock.close()
    spec = {c.name: c for c in kids}
    ends = [Ended(c.name, c.role, c.returncode, c.t_exit - sup.t0 if c.t_exit is not None else None, c.pid,
                  asked=not c.unasked, ends_run=spec[c.name].ends_run,
                  tail=c.tail() if c.unasked or c.returncode not in (0, None) else "") for c in sup.children]
    summaries = {c.name: f for c in sup.children for f in map(parse_summary, c.lines) if f is not None}
    res, check, said = read_bag(bag, extents, per_sample, bool(a.external_coil))
    verdict = judge(ends, summaries, check, frozen=sup.frozen, stuck=[stuck] if stuck else [],
                    interrupted=signal.Signals(sup.interrupted).name if sup.interrupted is not None else None,
                    lapsed=sup.lapsed, external_coil=bool(a.external_coil))
    ctl = next((c for c in sup.children if c.name == "control"), None)
    for line in ctl.lines if ctl is not None else []:
        if "phase " in line:
            say(f"  {line}")
    if "x_c_final" in res:
        if res["crossed"]:
            say(f"demo: CROSSED {len(far_ends)} fold(s): last crossed_at {res['crossed_at'][-1]:.3f} s "
                f"(model), average speed {res['v_avg'] * 1e3:.2f} mm/s, boost used {res['boost_time_used']:.2f} s")
        else:
            say(f"demo: NOT crossed (x_c reached {res['x_c_final'] * 1e3:.2f} mm; fold ends "
                f"{far_ends[-1] * 1e3:.2f} mm); average speed {res['v_avg'] * 1e3:.2f} mm/s")
        from capsule_model.analysis import FoldCrossing, format_crossing
        for c in res["crossings"]:   # the names of README "Crossing events"
            say("demo: " + format_crossing(FoldCrossing.from_json(c)))
    say(f"demo: {said}")    # the proof that nothing was lost: sequence numbers in the recorded file
    say(f"demo: bag {res['bag']}")
    if a.external_coil:
        res["zero_force_chunks"] = verdict.zero_force_chunks
    res["intruders"] = list(verdict.intruders)
    res["commands_refused_not_commander"] = verdict.commands_refused
    # an observer (the view) that died is told, not fatal: the run went on without it
    res["observers_ended"] = list(verdict.observers_ended)
    for text in res["observers_ended"]:
        say(f"demo: observer {text}; the run went on without it")
    if a.coil_check is not None:
        res["coil_check"] = a.coil_check
    res["domain_id"] = domain
    res["children"] = {c.name: {"pid": c.pid, "exit": describe_exit(c.returncode), "returncode": c.returncode}
                       for c in sup.children}
    res["summaries"] = summaries
    if verdict.error is not None:
        res["error"], res["problems"] = verdict.error, list(verdict.problems)
        print(f"demo: FAILED: {verdict.error}", file=sys.stderr, flush=True)
    if a.json:
        print(json.dumps(res), flush=True)
    if sup.interrupted is not None:
        return 128 + sup.interrupted
    return exits.OK if verdict.ok else exits.FAILED


def _items(items: list[str]) -> list[tuple[str, str]]:
    """NAME:=VALUE options (checked by their own node's check before this) as (NAME, VALUE)."""
    return [(k, v) for k, _, v in (item.partition(":=") for item in items)]


def command_line(c: plan.Child) -> list[str]:
    """A child's command line: the executable `ros2 run` would start (found the way it finds it,
    in the package's prefix), or a Python module that is not a ROS node."""
    if c.module:
        return [sys.executable, "-m", c.module, *c.arguments]
    from ament_index_python.packages import get_package_prefix

    exe = Path(get_package_prefix(c.package)) / "lib" / c.package / c.executable
    return [str(exe), *c.arguments, *(["--ros-args", *c.ros_arguments] if c.parameters else [])]


def _run(sup: Supervisor, kids: list[plan.Child], a: argparse.Namespace, bag: Path, duration: float,
         far_ends: list[float], say) -> str | None:
    """Start the children (plan.demo_start) and supervise them until the simulator has run its
    duration. Returns what the supervisor itself found wrong (a child that never said it was
    ready, a run over its wall budget), else None: how each child ended is the judge's to read."""
    started: dict[str, Child] = {}
    said: dict[str, str] = {}      # each child's ready line
    for group in plan.demo_start(kids):
        for k in group:
            if k.name == "coil" and "amplifier" in said:   # the amplifier's pty, known now: `PORT /dev/pts/N`
                port = said["amplifier"].split("PORT ", 1)[1].split()[0]
                k = dataclasses.replace(k, parameters=(*k.parameters, ("coil.serial_coil.port", port)))
                say(f"demo: simulated amplifier on {port}")
            started[k.name] = sup.start(k.name, command_line(k), role=k.role)
            if k.ends_run:
                sup.expect_exit(k.name)
        for k in group:
            c = started[k.name]
            line = c.wait_for(k.ready, 60) if k.ready else ""
            if sup.interrupted is not None or sup.frozen or sup.ended() is not None:
                return None
            if line is None:
                return f"{k.name} {'ended before it printed' if c.t_exit is not None else 'did not print'} " \
                       f"{k.ready!r}" + ("" if c.t_exit is not None else " in 60 s")
            said[k.name] = line
            if k.name == "view":
                say(f"demo: view: READY {line.split('READY', 1)[1].strip()} (open it in Foxglove, layout "
                    "config/foxglove/capsule.json: README 'Watching a run in Foxglove')")
            elif k.name == "record":
                say(f"demo: recorder ready -> {bag}")
            elif k.name == "coil":
                say(f"demo: coil driver node {a.external_coil} up (lifecycle active, ticking on /clock)")
    say(f"demo: simulator and controller up; {duration:g} s of model time "
        f"({'fast' if a.fast else 'real time'}), folds end at "
        + ", ".join(f"{x * 1e3:.1f} mm" for x in far_ends)
        + "; children: " + ", ".join(f"{c.name} pid {c.pid}" for c in sup.children))
    wall_budget = 120 + duration * (3 if a.fast else 2)
    t_budget = time.monotonic() + wall_budget
    end = next(k for k in kids if k.ends_run)
    if started[end.name].wait_for(end.done, wall_budget) is not None:
        # The simulator has published its last message and now waits for acknowledgements
        # (2-3 s: Fast DDS acknowledges on its heartbeat period) before it exits. The controller
        # has taken the last state once it says stale (no state for stale_timeout of wall time);
        # stopped then, and the driver node with it, their idle statuses do not run on in the
        # bag for those seconds (bench/demo_startup.py: the bag ended 3.5 s after the last state).
        waits = [(k, started[k.name], len(started[k.name].lines)) for k in kids if k.done and k is not end]
        if all(c.wait_for(k.done, 10.0, since=n) is not None for k, c, n in waits):
            for c in reversed(sup.children):
                if c.role == "producer" and c.name != end.name and c.t_exit is None:
                    c.stop()
    c = sup.wait_event(max(1.0, t_budget - time.monotonic()))
    if c is None and sup.interrupted is None and not sup.frozen:
        return f"simulator still running after {wall_budget:.0f} s wall"
    return None


def main(argv: list[str]) -> int:
    return demo_main(argv)
