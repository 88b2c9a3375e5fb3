"""`./capsule control` (the controller node alone), `./capsule demo` (the whole suite: recorder,
simulator, controller, a capsule at rest before a fold) and `./capsule crossing-map`.

The demo brings the suite up in the order of docs/ros-graph.md: the recorder first (waits for
its READY line), then the simulator (it waits until the recorder and the controller have
subscribed to its lossless topics before integrating), then the controller. The simulator
runs a fixed budget of model time and exits after its subscribers have caught up; then the
controller and the recorder are stopped with SIGINT and the bag is read back to say what
happened: crossed or not (x_c past each fold's far end, which the demo knows and the
controller does not), when, and the average speed.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from .params import repo_root

CLI = str(repo_root() / "tools" / "capsule_cli.py")
RECORD_TOPICS = ["/capsule/state_batch", "/capsule/events", "/coil/command", "/coil/status",
                 "/controller/status", "/clock"]


def control_main(argv: list[str]) -> int:
    from .node import main as node_main

    return node_main(argv[1:])


def crossing_map_main(argv: list[str]) -> int:
    from .mapgen import main as mapgen_main

    return mapgen_main(argv)


class Child:
    """A child process in its own process group, its output collected by a thread."""

    def __init__(self, name: str, argv: list[str], echo: bool) -> None:
        self.name = name
        self.lines: list[str] = []
        self.cond = threading.Condition()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  start_new_session=True, env=env, cwd=str(repo_root()), bufsize=1)
        self.echo = echo
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            line = line.rstrip("\n")
            with self.cond:
                self.lines.append(line)
                self.cond.notify_all()
            if self.echo:
                print(f"[{self.name}] {line}", file=sys.stderr, flush=True)
        with self.cond:
            self.cond.notify_all()

    def wait_for(self, prefix: str, timeout: float) -> str | None:
        end = time.monotonic() + timeout
        i = 0
        with self.cond:
            while True:
                while i < len(self.lines):
                    if prefix in self.lines[i]:
                        return self.lines[i]
                    i += 1
                if self.p.poll() is not None or time.monotonic() >= end:
                    return None
                self.cond.wait(0.2)

    def stop(self, timeout: float = 10.0) -> int:
        for sig, t in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.p.poll() is not None:
                break
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.p.wait(t)
            except subprocess.TimeoutExpired:
                continue
        return self.p.wait()


def fold_extents(fold: str, train: str | None, sim_params: dict) -> list[tuple[float, float]]:
    """(g_b, far_end) of each fold, in x_c, sorted: where contact starts and ends."""
    from capsule_sim.sim_config import build_config

    cfg = build_config({"fold": train or fold, **sim_params})
    return sorted((f.g_b, f.far_end) for f in cfg.folds)


def fold_far_ends(fold: str, train: str | None, sim_params: dict) -> list[float]:
    return [fe for _, fe in fold_extents(fold, train, sim_params)]


def outcome(bag: Path, far_ends: list[float], fold_starts: list[float] | None = None) -> dict:
    import numpy as np
    from capsule_bag.loader import load

    run = load(bag, topics=["/capsule/state_batch", "/controller/status"])
    st = run.get("/capsule/state_batch")
    if st is None or "x_c" not in st or len(st["x_c"]) < 2:
        raise RuntimeError(f"{bag}: no recorded state")
    t, x = np.asarray(st["t"]), np.asarray(st["x_c"])
    times = []
    for fe in far_ends:
        idx = np.nonzero(x > fe)[0]
        times.append(float(t[idx[0]]) if len(idx) else None)
    crossed = bool(far_ends) and all(v is not None for v in times)
    cs = run.get("/controller/status")
    boost = float(cs["boost_time_used"][-1]) if cs is not None and len(cs.get("boost_time_used", [])) else 0.0
    folds_ctrl = int(cs["folds_crossed"][-1]) if cs is not None and len(cs.get("folds_crossed", [])) else 0
    labels = cs["phase_label"].tolist() if cs is not None and "phase_label" in cs else []
    phases = sorted(set(labels))
    sequence = [p for i, p in enumerate(labels) if i == 0 or labels[i - 1] != p]   # phases in order
    t_end = float(t[-1])
    return {"crossed": crossed, "crossing_time": times[-1] if crossed else None,
            "crossing_times": times, "v_avg": float((x[-1] - x[0]) / (t[-1] - t[0])),
            "x_c_final": float(x[-1]), "x_c_max": float(x.max()), "model_time": t_end,
            "fold_starts": list(fold_starts or []), "fold_far_ends": far_ends,
            "folds_crossed_by_controller": folds_ctrl, "boost_time_used": boost, "phases": phases,
            "phase_sequence": sequence,
            "continued_forward": bool(crossed and x[-1] > far_ends[-1]), "bag": str(bag)}


def demo_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="./capsule demo", description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--fold", default="case3", help="fold preset (case2..case5, paper-fig2, preset@x_b)")
    g.add_argument("--fold-train", metavar="FILE", help="fold YAML file (`folds: [...]`), e.g. config/sim/fold_train.yaml")
    ap.add_argument("--fast", action="store_true", help="simulator fast mode (model time as fast as possible)")
    ap.add_argument("--json", action="store_true", help="last line: the outcome as one JSON object")
    ap.add_argument("--duration", type=float, help="model time budget [s] (default 2.5 + 10 per fold)")
    ap.add_argument("-o", "--output", help="bag directory (default bags/demo-<time>)")
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="simulator parameter (repeatable), e.g. capsule.mu:=0.25")
    ap.add_argument("--controller-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="controller parameter (repeatable), e.g. fixed_cruise:=true")
    ap.add_argument("--controller-params", metavar="FILE", help="controller parameter file")
    ap.add_argument("--verbose", action="store_true", help="echo the children's output on stderr")
    a = ap.parse_args(argv[1:])

    import yaml

    sim_params = {}
    for item in a.sim_param:
        k, sep, v = item.partition(":=")
        if not sep:
            print(f"demo: --sim-param {item!r}: expected NAME:=VALUE", file=sys.stderr)
            return 2
        sim_params[k] = yaml.safe_load(v)
    try:
        extents = fold_extents(a.fold, a.fold_train, sim_params)
    except Exception as exc:  # noqa: BLE001 - refuse before starting anything
        print(f"demo: {exc}", file=sys.stderr)
        return 2
    if not extents:
        print(f"demo: refused: {a.fold_train or a.fold!r} has no fold; the demo shows a capsule "
              "crossing folds (use --fold case2..case5, preset@x_b, or --fold-train FILE)", file=sys.stderr)
        return 2
    far_ends = [fe for _, fe in extents]
    fold_starts = [gb for gb, _ in extents]
    # the controller's parameters are checked before anything starts
    ctl_args = (["--params", a.controller_params] if a.controller_params else [])
    for item in a.controller_param:
        ctl_args += ["-p", item]
    py = sys.executable
    chk = subprocess.run([py, CLI, "control", *ctl_args, "--check"], capture_output=True, text=True,
                         cwd=str(repo_root()))
    if chk.returncode != 0:
        print((chk.stderr or chk.stdout).strip(), file=sys.stderr)
        return 2
    duration = a.duration or 2.5 + 10.0 * max(1, len(far_ends))
    bag = Path(a.output) if a.output else repo_root() / "bags" / time.strftime("demo-%Y%m%d-%H%M%S")
    if not bag.is_absolute():
        bag = repo_root() / bag
    children: list[Child] = []
    say = (lambda s: print(s, file=sys.stderr, flush=True)) if a.json else (lambda s: print(s, flush=True))
    try:
        rec = Child("record", [py, CLI, "record", "-o", str(bag), *RECORD_TOPICS], a.verbose)
        children.append(rec)
        if rec.wait_for("READY", 60) is None:
            raise RuntimeError("recorder did not print READY:\n" + "\n".join(rec.lines[-20:]))
        say(f"demo: recorder ready -> {bag}")
        sim_argv = [py, CLI, "sim", "--fold", a.fold_train or a.fold, "--duration", f"{duration:g}",
                    "--required-subscribers", "1",
                    "-p", "required_topics:=[capsule/state, capsule/state_batch, capsule/events]"]
        if a.fast:
            sim_argv += ["--fast", "-p", "fast_max_lead:=0.01"]
        for k, v in sim_params.items():
            sim_argv += ["-p", f"{k}:={v}"]
        sim = Child("sim", sim_argv, a.verbose)
        children.append(sim)
        ctl = Child("control", [py, CLI, "control", *ctl_args], a.verbose)
        children.append(ctl)
        if ctl.wait_for("controller ready", 60) is None:
            raise RuntimeError("controller did not start:\n" + "\n".join(ctl.lines[-20:]))
        say(f"demo: simulator and controller up; {duration:g} s of model time "
            f"({'fast' if a.fast else 'real time'}), folds end at "
            + ", ".join(f"{x * 1e3:.1f} mm" for x in far_ends))
        wall_budget = 120 + duration * (3 if a.fast else 2)
        try:
            rc = sim.p.wait(wall_budget)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"simulator still running after {wall_budget:.0f} s wall") from None
        if rc != 0:
            raise RuntimeError(f"simulator exited with {rc}:\n" + "\n".join(sim.lines[-20:]))
        ctl.stop()
        rec.stop()
    except RuntimeError as exc:
        for c in reversed(children):
            c.stop()
        print(f"demo: FAILED: {exc}", file=sys.stderr)
        return 1
    finally:
        for c in reversed(children):
            if c.p.poll() is None:
                c.stop()
    mcap = sorted(bag.glob("*.mcap"))
    res = outcome(mcap[0] if mcap else bag, far_ends, fold_starts)
    res["bag"] = str(mcap[0] if mcap else bag)
    for line in ctl.lines:
        if "phase " in line:
            say(f"  {line}")
    if res["crossed"]:
        say(f"demo: CROSSED {len(far_ends)} fold(s); last fold passed at t = {res['crossing_time']:.3f} s "
            f"(model), average speed {res['v_avg'] * 1e3:.2f} mm/s, boost used {res['boost_time_used']:.2f} s")
    else:
        say(f"demo: NOT crossed (x_c reached {res['x_c_final'] * 1e3:.2f} mm; fold ends "
            f"{far_ends[-1] * 1e3:.2f} mm); average speed {res['v_avg'] * 1e3:.2f} mm/s")
    # the proof that nothing was lost: sequence numbers in the recorded file (capsule_bag.info)
    from capsule_bag.info import bag_info

    info = bag_info(bag)
    res["messages_recorded"] = sum(s["count"] for s in info.seq.values()) if info.seq else 0
    res["sequence_gaps"] = {t: len(g) for t, g in info.gaps.items()}
    res["lossless"] = bool(info.seq) and not info.gaps and not info.problems
    checked = ", ".join(f"{t} {s['count']} msgs" + (f" / {s['samples']} samples" if s["samples"] else "")
                        for t, s in info.seq.items())
    say(f"demo: sequence check {'complete, no message lost' if res['lossless'] else 'FAILED: ' + str(res['sequence_gaps']) + ' ' + '; '.join(info.problems)} ({checked})")
    say(f"demo: bag {res['bag']}")
    if a.json:
        print(json.dumps(res), flush=True)
    return 0


def main(argv: list[str]) -> int:
    name = argv[0] if argv else "demo"
    if name == "control":
        return control_main(argv)
    if name == "crossing-map":
        return crossing_map_main(argv)
    return demo_main(argv)
