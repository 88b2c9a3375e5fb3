"""`./capsule demo`: the whole suite (recorder, simulator, controller, a capsule at rest before
a fold) as child processes.

Bring-up (docs/ros-graph.md): the simulator and the controller first, the recorder last (each
producer waits for the recorder by name before its first message, so the bag starts when the
run does); with --external-coil the recorder, the driver node, then simulator and controller
(see _run). The simulator integrates once the recorder and the controller have subscribed to
its lossless topics, runs a fixed budget of model time and exits after its subscribers have
caught up; the controller is stopped once it says stale (it has taken every state), the
recorder last, and the bag is read back to say what happened: the crossing events of each fold
(capsule_model.analysis.CROSSING_EVENTS: x_c past each fold's far end, which the demo knows and
the controller does not, when, how long after the engagement) and the average speed.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from capsule_graph import exits, topics as T
from capsule_graph.topics import required_topics
from capsule_params import Spec, repo_root
from capsule_params.cli import Parser, load_yaml, option

from .domains import allocate_domain_id
from .plan import RECORD_ARGS, default_duration
from .supervisor import Child, Supervisor, describe_exit

CLI = str(repo_root() / "tools" / "capsule_cli.py")
# the demo's numeric options, checked before anything starts (the duration's upper end is the
# simulator's `duration` parameter's; ROS_DOMAIN_ID 0..232 as rmw allows on one machine)
DURATION = Spec(12.5, 0.0, 1e7, "s", lo_open=True)
PORT = Spec(8765, 1, 65535)
DOMAIN_ID = Spec(0, 0, 232)


def fold_extents(fold: str, train: str | None, sim_params: dict) -> list[tuple[float, float]]:
    """(g_b, far_end) of each fold, in x_c, sorted: where contact starts and ends."""
    from capsule_analysis.analyze import fold_extents as of_parameters

    return of_parameters({"fold": train or fold, **sim_params})


def outcome(bag: Path, extents: list[tuple[float, float]]) -> dict:
    """What the run did, from its bag: the crossing events of each fold (extents: (g_b, far end)
    in x order, which the demo knows and the controller does not) under their one set of names
    (capsule_model.analysis.CROSSING_EVENTS, by `./capsule analyze`'s own reading of the bag), the
    average speed, the controller's phases."""
    import numpy as np
    from capsule_analysis.analyze import state_columns, summarize
    from capsule_bag.loader import load

    run = load(bag, topics=[T.STATE_BATCH.name, T.CONTROLLER_STATUS.name])
    st = run.get("/capsule/state_batch")
    if st is None or "x_c" not in st or len(st["x_c"]) < 2:
        raise RuntimeError(f"{bag}: no recorded state")
    sm = summarize(run, folds=extents)
    s = state_columns(run, "/capsule/state_batch")
    t, x = s["t"], s["x_c"]
    crossed_at = [c.crossed_at for c in sm.crossings]
    crossed = bool(extents) and all(v is not None for v in crossed_at)
    cs = run.get("/controller/status")
    boost = float(cs["boost_time_used"][-1]) if cs is not None and len(cs.get("boost_time_used", [])) else 0.0
    folds_ctrl = int(cs["folds_crossed"][-1]) if cs is not None and len(cs.get("folds_crossed", [])) else 0
    labels = cs["phase_label"].tolist() if cs is not None and "phase_label" in cs else []
    phases = sorted(set(labels))
    sequence = [p for i, p in enumerate(labels) if i == 0 or labels[i - 1] != p]   # phases in order
    far_ends = [fe for _, fe in extents]
    return {"crossed": crossed, "crossed_at": crossed_at,
            "crossings": [c.to_json() for c in sm.crossings],
            "v_avg": float((x[-1] - x[0]) / (t[-1] - t[0])),
            "x_c_final": float(x[-1]), "x_c_max": float(np.max(x)), "model_time": float(t[-1]),
            "fold_starts": [gb for gb, _ in extents], "fold_far_ends": far_ends,
            "folds_crossed_by_controller": folds_ctrl, "boost_time_used": boost, "phases": phases,
            "phase_sequence": sequence,
            "continued_forward": bool(crossed and x[-1] > far_ends[-1]), "bag": str(bag)}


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
    for item in a.sim_param:
        k, sep, v = item.partition(":=")
        if not sep:
            print(f"demo: --sim-param {item!r}: expected NAME:=VALUE", file=sys.stderr)
            return exits.BAD_INPUT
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
    a.sim_params = sim_params
    far_ends = [fe for _, fe in extents]
    # the controller's parameters are checked before anything starts
    ctl_args = (["--params", a.controller_params] if a.controller_params else [])
    for item in a.controller_param:
        ctl_args += ["-p", item]
    py = sys.executable
    chk = subprocess.run([py, CLI, "control", *ctl_args, "--check"], capture_output=True, text=True,
                         cwd=str(repo_root()))
    if chk.returncode != exits.OK:
        print((chk.stderr or chk.stdout).strip(), file=sys.stderr)
        return exits.BAD_INPUT
    from capsule_control.node import load_values, parse_args as control_args
    from capsule_control.params import state_topic
    a.control_state_topic = state_topic(load_values(control_args(ctl_args)[0]))   # checked just above
    a.coil_check = None
    if a.external_coil:   # the driver's conformance first (in process, its settings): said, recorded
        from .coil_check import CoilCheckRefused, precheck
        try:
            a.coil_check = precheck(py, CLI, a.external_coil, a.coil_param, str(repo_root()))
        except CoilCheckRefused as exc:
            print(f"demo: --external-coil {a.external_coil}: {exc}", file=sys.stderr)
            return exits.BAD_INPUT
    duration = a.duration or default_duration(len(far_ends))
    if a.output:
        bag = Path(a.output)
        if not bag.is_absolute():
            bag = repo_root() / bag
    else:  # reserved by mkdir, so two demos started in the same second never share a bag
        stem = repo_root() / "bags" / time.strftime("demo-%Y%m%d-%H%M%S")
        stem.parent.mkdir(parents=True, exist_ok=True)
        for k in range(1, 1000):
            bag = stem if k == 1 else stem.with_name(f"{stem.name}-{k}")
            try:
                bag.mkdir()
                break
            except FileExistsError:
                continue
    say = (lambda s: print(s, file=sys.stderr, flush=True)) if a.json else (lambda s: print(s, flush=True))
    # a run of its own: a ROS domain no other run holds (lock file), unless the user chose one
    lock = None
    if a.domain_id is None:
        try:
            domain, lock = allocate_domain_id()
        except RuntimeError as exc:
            print(f"demo: {exc}", file=sys.stderr)
            return exits.FAILED
    else:
        domain = a.domain_id
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    say(f"demo: ROS_DOMAIN_ID={domain} ({'chosen with --domain-id' if lock is None else 'a domain of its own; --domain-id N to choose'})")
    if a.coil_check is not None:
        from .coil_check import describe
        say(describe(a.coil_check))
    # what judges the bag once the run ends (the analysis and the model: 1.8 s to import at load
    # 8), imported before the children start rather than after a stop (issue 23: the demo exits
    # within 5 s of a freeze; bench/freeze_exit.py)
    import capsule_analysis.analyze  # noqa: F401
    import capsule_bag.info  # noqa: F401
    sup = Supervisor(env=env, cwd=str(repo_root()), echo=a.verbose)
    sup.install_signals()
    error: str | None = None
    ctl: Child | None = None
    from .liveness import LivenessWatch
    # the required parts that show they are alive (~/alive): a frozen one ends the run at once
    parts = {"record": "/capsule_recorder", "control": "/capsule_controller",
             **({"coil": "/coil/driver"} if a.external_coil else {})}
    watch = LivenessWatch(domain, parts, sup.mark_frozen)
    try:
        error = _run(sup, a, py, ctl_args, bag, duration, far_ends, say)
    finally:
        sup.stop_all()
        watch.close()
        if sup.frozen:   # the frozen part first, whatever else followed from it
            first = sup.frozen[0][1]
            error = first + (f"; then: {error}" if error and error != first else "")
        if error is None and sup.interrupted is None:
            late = [c for c in sup.children if c.returncode not in (0, None) and c.name != "sim"
                    and c not in sup.observers_ended()]
            if late:  # a child that failed while being stopped (e.g. the recorder could not close)
                error = "; ".join(f"{c.exit_text()} when stopped" for c in late)
        if lock is not None:
            lock.close()
    ctl = next((c for c in sup.children if c.name == "control"), None)
    if sup.interrupted is not None and error is None:
        error = f"interrupted by {signal.Signals(sup.interrupted).name}"
    res: dict = {}
    mcap = sorted(bag.glob("*.mcap")) if bag.is_dir() else []
    try:
        res = outcome(mcap[0] if mcap else bag, extents)
        res["bag"] = str(mcap[0] if mcap else bag)
    except Exception as exc:  # noqa: BLE001 - a failed run may leave no readable state
        res = {"crossed": False, "bag": str(mcap[0] if mcap else bag)}
        if error is None:
            error = f"bag {bag}: {exc}"
    if ctl is not None:
        for line in ctl.lines:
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
    # the proof that nothing was lost: sequence numbers in the recorded file (capsule_bag.info)
    try:
        from capsule_bag.info import bag_info

        info = bag_info(bag)
        res["messages_recorded"] = sum(s["count"] for s in info.seq.values()) if info.seq else 0
        res["sequence_gaps"] = {t: len(g) for t, g in info.gaps.items()}
        # a simulator told state_rate 0 publishes no per-sample /capsule/state (the batches hold
        # every sample): then it is not a topic of the run
        required = required_topics(per_sample_state=a.sim_params.get("state_rate", 1.0) != 0)
        res["lossless"], res["lossless_problems"] = info.lossless(required)
        res["late_start"] = sorted(info.late_starts)     # topics the recorder joined late
        res["sequence_checked"] = sorted(info.seq)
        checked = ", ".join(f"{t} {s['count']} msgs" + (f" / {s['samples']} samples" if s["samples"] else "")
                            for t, s in info.seq.items())
        say(f"demo: sequence check {'complete, no message lost' if res['lossless'] else 'FAILED: ' + '; '.join(res['lossless_problems'])} ({checked})")
    except Exception as exc:  # noqa: BLE001
        res["lossless"] = False
        say(f"demo: sequence check impossible: {exc}")
    say(f"demo: bag {res['bag']}")
    if error is None and not res["lossless"]:
        error = "the recorded bag fails its sequence check: the run is not the whole record"
    if a.external_coil:
        # the simulator integrates only what the driver node applied: chunks it integrated at
        # zero force (no pieces within the driver's horizon), or pieces on record that stop
        # short of the run's end, mean the run is not what the driver applied
        sim = next((c for c in sup.children if c.name == "sim"), None)
        lines = sim.lines if sim is not None else []
        m = next((m for ln in lines if (m := re.search(r"coil external: (\d+) chunk\(s\) at zero force", ln))), None)
        res["zero_force_chunks"] = int(m.group(1)) if m else None
        res["applied_until"] = _applied_until(bag)
        if error is None and res["zero_force_chunks"]:
            first = next((ln.strip() for ln in lines if "no /coil/applied up to" in ln), "")
            error = (f"the simulator integrated {res['zero_force_chunks']} chunk(s) at zero force, the "
                     f"driver node's pieces not in within its watchdog horizon ({first})")
        end = res.get("model_time")
        if error is None and end is not None and (res["applied_until"] is None or res["applied_until"] < end - 1e-9):
            error = (f"/coil/applied on record ends at t = {res['applied_until']} s, the run at {end:g} s: "
                     "the driver's last pieces are not in the bag")
    driver = next((c for c in sup.children if c.name == ("coil" if a.external_coil else "sim")), None)
    lines = driver.lines if driver is not None else []
    res["intruders"] = sorted({m.group(1) for ln in lines if (m := re.search(r"INTRUDER: (\S+) publishes", ln))})
    m = next((m for ln in lines if (m := re.search(r"(\d+) command\(s\) refused as not the commander's", ln))), None)
    res["commands_refused_not_commander"] = int(m.group(1)) if m else None
    # an observer (the view) that died is told, not fatal: the run went on without it
    res["observers_ended"] = [c.exit_text() for c in sup.observers_ended()]
    for text in res["observers_ended"]:
        say(f"demo: observer {text}; the run went on without it")
    if a.coil_check is not None:
        res["coil_check"] = a.coil_check
    res["domain_id"] = domain
    res["children"] = {c.name: {"pid": c.pid, "exit": describe_exit(c.returncode), "returncode": c.returncode}
                       for c in sup.children}
    if error is not None:
        res["error"] = error
        print(f"demo: FAILED: {error}", file=sys.stderr, flush=True)
    if a.json:
        print(json.dumps(res), flush=True)
    if sup.interrupted is not None:
        return 128 + sup.interrupted
    return exits.FAILED if error is not None else exits.OK


def _applied_until(bag: Path) -> float | None:
    """The end t1 of the last piece of /coil/applied in the bag (None: none recorded)."""
    from capsule_msgs.msg import CoilApplied
    from rclpy.serialization import deserialize_message

    from capsule_bag.reader import BagReader
    last = None
    for m in BagReader(bag).messages_by_time(topics={"/coil/applied"}):
        last = m.data
    if last is None:
        return None
    msg = deserialize_message(bytes(last), CoilApplied)
    return float(msg.pieces[-1].t1) if msg.pieces else None


def _run(sup: Supervisor, a: argparse.Namespace, py: str, ctl_args: list[str], bag: Path,
         duration: float, far_ends: list[float], say) -> str | None:
    """Start the children in order and supervise them until the simulator has run its
    duration. Returns None on success, else the error (which child ended, how, when)."""
    def died(c: Child) -> str:
        return f"{c.exit_text()} (last output:\n{c.tail()})"

    def not_up(c: Child, what: str, timeout: float) -> str | None:
        """None once `c` printed `what`; else why not (None too when interrupted)."""
        if c.wait_for(what, timeout) is not None or sup.interrupted is not None:
            return None
        e = sup.ended()
        return died(e) if e is not None else f"{c.name} did not print {what!r} in {timeout:g} s"

    def start_recorder() -> str | None:
        if a.view:   # an observer (BEST_EFFORT, only topics that have a publisher)
            view = sup.start("view", [py, CLI, "view", "--live", "--port", str(a.view_port),
                                      *(["--fold-train", a.fold_train] if a.fold_train else ["--fold", a.fold])],
                             role="observer")
            why = not_up(view, "READY", 60)
            if why is not None or sup.interrupted is not None:
                return why
            line = next(ln for ln in view.lines if "READY" in ln)
            say(f"demo: view: READY {line.split('READY', 1)[1].strip()} (open it in Foxglove, layout "
                "config/foxglove/capsule.json: README 'Watching a run in Foxglove')")
        rec = sup.start("record", [py, CLI, "record", "-o", str(bag), *RECORD_ARGS], role="recorder")
        why = not_up(rec, "READY", 60)
        if why is None and sup.interrupted is None:
            say(f"demo: recorder ready -> {bag}")
        return why

    sim_argv = [py, CLI, "sim", "--fold", a.fold_train or a.fold, "--duration", f"{duration:g}",
                # the recorder (wait_for_recorder, every topic) and the controller on the state stream
                # (state_input) and driver status it follows (every status it misses is one the
                # bag's replay would feed it)
                "--required-subscribers", "2", "-p", f"required_topics:=[{a.control_state_topic}, coil/status]",
                "-p", "wait_for_recorder:=capsule_recorder"]
    if a.fast:
        sim_argv += ["--fast", "-p", "fast_max_lead:=0.01"]
    for k, v in a.sim_params.items():
        sim_argv += ["-p", f"{k}:={v}"]
    if a.external_coil:
        # Recorder, driver node, then simulator and controller, as before: with the recorder
        # last (below) the driver node's pieces for 1-2 chunks at the run's start came too late
        # in 3 of 12 fast demos run 4 at a time (0 of 12 this way; 0 of 8 with the recorder last
        # but without --node-params: the recorder fetching the simulator's parameters at the
        # run's first chunks stalls the pieces' delivery), 6 of 8 with the driver node started
        # after the recorder. So an external-coil bag still begins with the driver's statuses
        # for the simulator's start-up (bench/demo_startup.py: 4.8 s).
        why = start_recorder()
        if why is not None or sup.interrupted is not None:
            return why
        coil_argv = [py, CLI, "coil", "--driver", a.external_coil, "--use-sim-time", "--activate",
                     "--wait-for-recorder", *(x for p in a.coil_param for x in ("-p", p))]
        if a.amplifier_sim:   # the far end of serial_coil's line, before the driver opens it
            amp = sup.start("amplifier", [py, "-m", "capsule_coil.amplifier_sim"])
            why = not_up(amp, "PORT ", 30)
            if why is not None or sup.interrupted is not None:
                return why
            line = next(ln for ln in amp.lines if "PORT " in ln)
            coil_argv += ["-p", f"coil.serial_coil.port:={line.split()[1]}"]
            say(f"demo: simulated amplifier on {line.split()[1]}")
        coil = sup.start("coil", coil_argv)
        why = not_up(coil, "ready:", 60)
        if why is not None or sup.interrupted is not None:
            return why
        say(f"demo: coil driver node {a.external_coil} up (lifecycle active, ticking on /clock)")
        sim_argv += ["-p", "coil.driver:=external"]
    else:
        coil = None
    sim = sup.start("sim", sim_argv)
    sup.expect_exit("sim")
    ctl = sup.start("control", [py, CLI, "control", *ctl_args, "--wait-for-recorder", "--recorder-timeout", "120"])
    # In-process coil: the producers first, the recorder last. Each producer waits for the
    # recorder by name before its first message, so their start-up (imports, the kernel's cache,
    # the map: 3-4 s for the simulator on 2 cores) passes while nothing can be recorded; started
    # after the recorder, the controller's idle statuses were on record 1.5 s before the first
    # state (bench/demo_startup.py).
    for c, what in ((sim, "waiting for the recorder"), (ctl, "controller ready")):
        if c is sim and a.external_coil:
            continue     # the recorder is up: the simulator goes on to wait for the controller
        why = not_up(c, what, 60)
        if why is not None or sup.interrupted is not None:
            return why
    if not a.external_coil:
        why = start_recorder()
        if why is not None or sup.interrupted is not None:
            return why
    say(f"demo: simulator and controller up; {duration:g} s of model time "
        f"({'fast' if a.fast else 'real time'}), folds end at "
        + ", ".join(f"{x * 1e3:.1f} mm" for x in far_ends)
        + "; children: " + ", ".join(f"{c.name} pid {c.pid}" for c in sup.children))
    wall_budget = 120 + duration * (3 if a.fast else 2)
    t_budget = time.monotonic() + wall_budget
    if sim.wait_for("of model time reached", wall_budget) is not None:
        # The simulator has published its last message and now waits for acknowledgements
        # (2-3 s: Fast DDS acknowledges on its heartbeat period) before it exits. The controller
        # has taken the last state once it says stale (no state for stale_timeout of wall time);
        # stopped then, and the driver node with it, their idle statuses do not run on in the
        # bag for those seconds (bench/demo_startup.py: the bag ended 3.5 s after the last state).
        n = len(ctl.lines)
        if ctl.wait_for("phase stale", 10.0, since=n) is not None:
            for c in (ctl, coil):
                if c is not None and c.t_exit is None:
                    c.stop()
    c = sup.wait_event(max(1.0, t_budget - time.monotonic()))
    if sup.interrupted is not None:
        return None
    if sup.frozen:
        return sup.frozen[0][1]
    if c is None:
        return f"simulator still running after {wall_budget:.0f} s wall"
    if sup.unexpected(c):
        return died(c)
    # the simulator ran its duration: a controller or recorder that died meanwhile still fails the run
    others = [o for o in sup.children if o is not c and o.t_exit is not None and not o.stopping
              and o.role != "observer"]
    stopped = [o for o in sup.children if o.stopping and o.returncode not in (0, None)]
    if stopped:    # stopped at the run's end (above) and failed doing so, e.g. a driver node's drain
        return f"{stopped[0].exit_text()} when stopped at the run's end (last output:\n{stopped[0].tail()})"
    if others:
        return died(others[0])
    # a second simulator, coil driver or suite publisher on the domain (simulator, driver node,
    # recorder say so): the recorded run is not this run alone
    conflict = [ln for c in sup.children if c.name in ("sim", "record", "coil") for ln in c.lines if "CONFLICT" in ln]
    if conflict:
        return conflict[0]
    # another process commanded the coil: refused by the driver (capsule_coil.commander), but the
    # run was not the controller's alone, and the bag's /coil/command holds the intruder's messages
    intruder = next((ln for c in sup.children if c.name in ("sim", "coil") for ln in c.lines if "INTRUDER:" in ln), None)
    if intruder is not None:
        return "a second commander on /coil/command: " + intruder.split("INTRUDER:", 1)[1].strip()
    return None


def main(argv: list[str]) -> int:
    return demo_main(argv)
