"""`./capsule replay-controller BAG --closed-loop [-p NAME:=VALUE]`: the recorded scenario re-run
without ROS with a changed controller, the recorded and the new outcome side by side.

The scenario is the bag's: the simulator's parameters (capsule_parameters /capsule_sim: folds,
Table 1, initial state x_c0.., coil driver and its limits, chunk, state and status rates) build
the same SimRunner (model + driver) the node ran; the controller's recorded parameters, with
the -p overrides, build the logic. The loop is the node's (capsule_control.feed: the driver
status gate and the send rule; the samples at state_rate, stamps to the nanosecond).

Until the re-run controller's first command that differs from the recorded one, the run IS the
recording: each chunk is integrated from the recorded /coil/applied pieces (what the driver
applied; the model's `advance` gives the recorded samples bit for bit, checked), the recorded
driver statuses are fed, and a shadow driver is given the recorded commands at the chunk
boundary where the recording applied each (the earliest boundary whose driver pieces then equal
the recorded ones: over ROS a command reached the driver one or two chunks after its stamp).
From the first different command on, the shadow driver drives the model: the new commands reach
it `latency` chunks after the chunk of their stamp (the recording's most common latency), and
the controller gets its status at the end of every 1/status_rate of model time, as the
simulator publishes it (the simulator's status was one integrated chunk ahead; here it is the
driver at the chunk's end: an approximation only after a change).

The shadow driver is inferred, not recorded: where no number of the pending recorded commands
makes its pieces the recorded ones (seen once in 3 demo bags, at the kick), it is given them all
at once and the report says from when (`shadow_driver_mismatch_at`); the re-run up to the first
different command is the recording regardless, after it the driver's state is then approximate.

So with nothing changed the re-run's outcome is the recording's, exactly; the outcome is:
crossed (every fold), the crossing events (capsule_model.analysis: crossed_at, engaged_at,
time_to_cross, cleared_at), boost (time the applied amplitude was above the continuous limit, as
the controller counts it), excitation energy (the integral of A^2 dt over the applied pieces,
[N^2 s]) and the number of commands. Deterministic: no clock, no randomness.

Exit 0 when the re-run ran; 2 on bad input (no bag, no simulator or controller parameters in
it, a bad -p).
"""
from __future__ import annotations

import copy
import json
import math
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from capsule_graph import exits
from capsule_params.cli import Parser

COMMAND_FIELDS = ("amplitude", "frequency", "ramp_time", "start_phase", "burst_time")


class ScenarioError(Exception):
    """Bad input: the message names what is wrong (exit 2)."""


def piece_energy(t0: float, t1: float, a0: float, a1: float) -> float:
    """The integral of A(t)^2 over one piece, A linear from a0 to a1: (t1 - t0)(a0^2 + a0 a1 + a1^2)/3."""
    return (t1 - t0) * (a0 * a0 + a0 * a1 + a1 * a1) / 3.0


@dataclass
class Outcome:
    crossed: bool
    crossings: list[dict]
    boost_time: float           # [s] applied amplitude above the continuous limit
    excitation_energy: float    # [N^2 s]
    commands: int
    model_time: float

    def row(self) -> dict[str, Any]:
        first = self.crossings[0] if self.crossings else {}
        return {"crossed": self.crossed, "crossed_at": [c["crossed_at"] for c in self.crossings],
                "engaged_at": first.get("engaged_at"), "time_to_cross": first.get("time_to_cross"),
                "cleared_at": first.get("cleared_at"), "boost_time": self.boost_time,
                "excitation_energy": self.excitation_energy, "commands": self.commands,
                "model_time": self.model_time}


@dataclass
class Scenario:
    """What the bag holds of the run."""
    sim_values: dict[str, Any]
    ctl_values: dict[str, Any]
    commands: list[tuple[int, tuple]]     # (stamp [ns], COMMAND_FIELDS values), in order
    statuses: list[tuple[float, Any]]     # (stamp [s], the status row), in stamp order
    pieces: np.ndarray                    # t0, t1, amplitude0, frequency0, amplitude1, frequency1, phase0
    state: dict[str, np.ndarray]          # recorded batch columns (t, x_c, ...)
    controller_status: tuple              # (stamps, phase labels) of /controller/status
    boost_recorded: float


def _node_values(meta: dict, node: str, table) -> dict[str, Any] | None:
    import yaml
    text = meta.get(node)
    if not text or text.startswith("#"):
        return None
    vals = (yaml.safe_load(text) or {}).get(node, {}).get("ros__parameters", {})
    return {k: v for k, v in vals.items() if k in table}    # not rclpy's own


def load_scenario(bag: str | Path) -> Scenario:
    import warnings

    from capsule_bag.loader import load
    from capsule_bag.reader import BagError, BagWarning
    from capsule_bag.rosbag2_format import PARAMS_RECORD
    from capsule_control.params import PARAMETERS as CTL
    from capsule_sim.sim_config import PARAMETERS as SIM
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        try:
            run = load(bag)
        except BagError as exc:
            raise ScenarioError(str(exc)) from None
    meta = run.metadata.get(PARAMS_RECORD, {})
    sim = _node_values(meta, "/capsule_sim", SIM)
    ctl = _node_values(meta, "/capsule_controller", CTL)
    if sim is None or ctl is None:
        raise ScenarioError(f"{bag}: the bag holds no parameters of "
                            f"{'/capsule_sim' if sim is None else '/capsule_controller'} (record with "
                            "--node-params capsule_sim --node-params capsule_controller, as the demo does)")
    from capsule_graph import topics as T
    for topic in (T.STATE_BATCH.name, T.COIL_APPLIED.name, T.COIL_COMMAND.name, T.COIL_STATUS.name):
        if topic not in run or not run[topic].count:
            raise ScenarioError(f"{bag}: no {topic} recorded (the scenario needs it)")
    if sim.get("coil.driver") == "external":
        raise ScenarioError(f"{bag}: the run's coil driver was an external node, whose settings the bag "
                            "does not hold: re-run a demo with the in-process driver")
    c = run[T.COIL_COMMAND.name]
    order = np.argsort(c["stamp"], kind="stable")
    ns = (c["header.stamp.sec"].astype(np.int64) * 1_000_000_000 + c["header.stamp.nanosec"])[order]
    commands = [(int(n), tuple(float(c[f][i]) for f in COMMAND_FIELDS)) for n, i in zip(ns, order)]
    s = run[T.COIL_STATUS.name]
    rows = [SimpleNamespace(**{k: s[k][i] for k in s}) for i in range(s.count)]
    statuses = sorted(((float(r.stamp), r) for r in rows), key=lambda x: x[0])
    a = run[T.COIL_APPLIED.name]
    pieces = np.stack([a[k] for k in ("t0", "t1", "amplitude0", "frequency0", "amplitude1", "frequency1",
                                      "phase0")], axis=1)
    pieces = pieces[np.argsort(pieces[:, 0], kind="stable")]
    st = run[T.STATE_BATCH.name]
    o = np.argsort(st["t"], kind="stable")
    state = {k: np.asarray(st[k])[o] for k in ("t", "x_c", "fold_contact")}
    cs = run.get(T.CONTROLLER_STATUS.name)
    cstat: tuple = ([], [])
    boost = 0.0
    if cs is not None and cs.count:
        o = np.argsort(cs["stamp"], kind="stable")
        cstat = (cs["stamp"][o], cs["phase_label"][o])
        boost = float(cs["boost_time_used"][-1])
    return Scenario(sim, ctl, commands, statuses, pieces, state, cstat, boost)


def _outcome(t, x_c, contact, folds, status, pieces, commands: int, boost: float) -> Outcome:
    from capsule_model.analysis import crossing_events
    crossings = crossing_events(np.asarray(t), np.asarray(x_c), folds, np.asarray(contact), status)
    energy = float(sum(piece_energy(p[0], p[1], p[2], p[4]) for p in pieces))
    return Outcome(bool(folds) and all(c.crossed_at is not None for c in crossings),
                   [c.to_json() for c in crossings], float(boost), energy, int(commands), float(t[-1]))


def recorded_outcome(sc: Scenario, folds) -> Outcome:
    return _outcome(sc.state["t"], sc.state["x_c"], sc.state["fold_contact"], folds, sc.controller_status,
                    sc.pieces, len(sc.commands), sc.boost_recorded)


@dataclass
class ReRun:
    outcome: Outcome
    diverged_at: dict | None                # the first command that differs from the recorded one
    latency_chunks: int
    latencies: dict[int, int] = field(default_factory=dict)   # chunks after the stamp's chunk -> count
    identical_samples: int = 0              # chunks whose re-run samples equal the recorded ones, bit for bit
    shadow_mismatch: float | None = None    # where the shadow driver could not follow the recording


def rerun(sc: Scenario, overrides: dict[str, Any]) -> ReRun:
    from capsule_coil.contract import Command, send
    from capsule_coil.contract import Piece
    from capsule_graph.ros_time import split
    from capsule_control.crossing_map import CrossingMap, load_probability_map
    from capsule_control.feed import DriverStatusGate, command_due
    from capsule_control.logic import ControllerConfig, DriverInfo, FoldCrossingController
    from capsule_control.params import ParameterError, resolve, state_stride, validate
    from capsule_sim.sim_config import build_config
    from capsule_sim.sim_runner import SimRunner

    try:
        values = validate({**sc.ctl_values, **overrides})
        cmap = CrossingMap.load(resolve(values["crossing_map"]))
        if values.get("probability_map", "none") != "none":
            path = resolve(values["probability_map"])
            cmap = cmap.with_probabilities(load_probability_map(path), str(path))
        ctrl = FoldCrossingController(ControllerConfig(values), cmap)
        config = build_config(sc.sim_values)
    except (ParameterError, ValueError, OSError) as exc:
        raise ScenarioError(f"configuration: {exc}") from None
    runner = SimRunner(config)
    folds = sorted((f.g_b, f.far_end) for f in config.folds)
    chunk = config.chunk
    period = ctrl.cfg.command_period
    stride = state_stride(ctrl.cfg.state_rate, runner.dt)
    status_period = 1.0 / config["status_rate"]
    duration = float(config["duration"] or sc.state["t"][-1])
    gate = DriverStatusGate(ctrl.on_driver_status)
    rec_cmds = sc.commands
    rec_i = 0                        # next recorded command to compare with
    pending: list[tuple[int, Command]] = []     # recorded commands not yet applied to the shadow
    new_q: list[tuple[float, Command]] = []     # after the divergence: (boundary, command)
    diverged: dict | None = None
    latencies: Counter = Counter()
    latency = 1
    status_i = 0
    next_status = 0.0
    last_sent, t_cmd = None, -math.inf
    sent = 0
    ts, xs, contact, labels, stamps = [], [], [], [], []
    pieces_out: list = []
    identical = 0
    shadow_mismatch = None
    pc = sc.pieces
    eps = 1e-9 * chunk

    def chunk_pieces(b0: float, b1: float) -> list[Piece]:
        sel = pc[(pc[:, 0] >= b0 - eps) & (pc[:, 1] <= b1 + eps)]
        return [Piece(*map(float, r)) for r in sel]

    given: list = [None]     # the last command given to the shadow driver

    def follow(b0: float, b1: float, recorded: list[Piece]) -> None:
        """Advance the shadow driver over [b0, b1], giving it the fewest pending recorded
        commands (in order) with which its pieces are the recorded ones. A repeat of the command
        it has (the controller re-sends every command_period) changes no piece: it is given one
        chunk after its stamp's chunk, so the driver's watchdog sees it as the recording's did."""
        nonlocal shadow_mismatch
        while pending and pending[0][1] == given[0] and \
                math.ceil(pending[0][0] * 1e-9 / chunk - 1e-9) * chunk + chunk <= b0 + eps:
            send(runner.driver, pending.pop(0)[1])
        for k in range(len(pending) + 1):
            d = copy.deepcopy(runner.driver)
            for _ns, cmd in pending[:k]:
                send(d, cmd)
            got = d.update(b1)
            # to 1e-9 (s, N, Hz, rad): a burst's start is found on the driver's tick grid, whose
            # float sums differ in the last bits with the boundary it was armed at
            if len(got) == len(recorded) and all(
                    np.allclose(tuple(g), tuple(r), rtol=0.0, atol=1e-9) for g, r in zip(got, recorded)):
                if k:   # the last one given made the pieces the recorded ones: its latency
                    own = math.ceil(pending[k - 1][0] * 1e-9 / chunk - 1e-9) * chunk   # its stamp's chunk end
                    latencies[int(round((b0 - own) / chunk))] += 1
                    given[0] = pending[k - 1][1]
                del pending[:k]
                runner.driver = d
                return
        if shadow_mismatch is None:
            shadow_mismatch = b0
        for _ns, cmd in pending:        # cannot tell: at once, and on
            send(runner.driver, cmd)
            given[0] = cmd
        pending.clear()
        runner.driver.update(b1)

    while runner.t < duration - 1e-12:
        b0 = runner.t
        b1 = runner.next_boundary(duration)
        if diverged is None:
            recorded = chunk_pieces(b0, b1)
            follow(b0, b1, recorded)
            ch = runner.step(b1, recorded)
        else:
            while new_q and new_q[0][0] <= b0 + eps:
                send(runner.driver, new_q.pop(0)[1])
            ch = runner.step(b1)
        pieces_out += [tuple(p) for p in ch.pieces]
        seg = ch.seg
        if diverged is None:
            rec = sc.state
            lo = int(np.searchsorted(rec["t"], seg.t[0] - 1e-12))
            if lo + len(seg.t) <= len(rec["t"]) and np.array_equal(rec["x_c"][lo:lo + len(seg.t)], seg.x_c):
                identical += 1
        # the driver's statuses: recorded ones while the run is the recording, else the re-run's
        if diverged is None:
            while status_i < len(sc.statuses) and sc.statuses[status_i][0] <= ch.t1 + 1e-12:
                stamp, row = sc.statuses[status_i]
                gate.offer(stamp, DriverInfo.from_status(row))
                status_i += 1
        elif ch.t1 >= next_status:
            gate.offer(ch.t1, DriverInfo.from_status(runner.driver.status()))
        if ch.t1 >= next_status:
            next_status = ch.t1 + status_period - 1e-12
        seq = seg.seq
        for i in np.flatnonzero(seq % stride == 0).tolist():
            sec, ns = split(float(seg.t[i]))
            t = sec + ns * 1e-9
            gate.before_state(t)
            cmd = ctrl.on_state(t, float(seg.x_c[i]), float(seg.v_c[i]))
            for s in ctrl.take_entered():
                stamps.append(s.stamp)
                labels.append(s.phase_label)
            if command_due(cmd, last_sent, t, t_cmd, period):
                sec, ns = split(max(t, 0.0))
                stamp_ns = sec * 1_000_000_000 + ns
                fields = tuple(float(getattr(cmd, f)) for f in COMMAND_FIELDS)
                if diverged is None and (rec_i >= len(rec_cmds) or rec_cmds[rec_i] != (stamp_ns, fields)):
                    rec = rec_cmds[rec_i] if rec_i < len(rec_cmds) else None
                    diverged = {"index": rec_i, "time": stamp_ns * 1e-9,
                                "recorded": None if rec is None else dict(zip(COMMAND_FIELDS, rec[1])),
                                "replayed": dict(zip(COMMAND_FIELDS, fields))}
                    latency = latencies.most_common(1)[0][0] if latencies else 1
                    # the equal commands the shadow has not taken yet: by the latency rule too
                    for p_ns, p_cmd in pending:
                        own = math.ceil(p_ns * 1e-9 / chunk - 1e-9) * chunk
                        new_q.append((own + latency * chunk, p_cmd))
                    pending.clear()
                if diverged is None:
                    pending.append((stamp_ns, cmd))
                    rec_i += 1
                else:
                    own = math.ceil(t / chunk - 1e-9) * chunk
                    new_q.append((own + latency * chunk, cmd))
                sent += 1
                last_sent, t_cmd = cmd, t
        ts.append(seg.t)
        xs.append(seg.x_c)
        contact.append(seg.fold_contact)
    t = np.concatenate(ts)
    x = np.concatenate(xs)
    fc = np.concatenate(contact)
    _, first = np.unique(t, return_index=True)      # chunks share no sample but the run's first
    out = _outcome(t[first], x[first], fc[first], folds, (np.array(stamps), np.array(labels)),
                   pieces_out, sent, ctrl.boost_time_used)
    if diverged is None and rec_i < len(rec_cmds):
        diverged = {"index": rec_i, "time": rec_cmds[rec_i][0] * 1e-9, "recorded": dict(zip(COMMAND_FIELDS, rec_cmds[rec_i][1])),
                    "replayed": None}
    return ReRun(out, diverged, latency, dict(latencies), identical, shadow_mismatch)


def _fmt(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def main(argv: list[str]) -> int:
    """argv[0] is the subcommand name (replay-controller); tools/capsule_cli.py routes it here
    when --closed-loop is given (capsule_control.replay owns the subcommand otherwise)."""
    import yaml

    ap = Parser(prog="./capsule replay-controller BAG --closed-loop",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="bag directory or .mcap file")
    ap.add_argument("--closed-loop", action="store_true", required=True)
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="change a recorded controller parameter (repeatable)")
    ap.add_argument("--json", action="store_true", help="print the report as one JSON object")
    a = ap.parse_args(argv[1:])
    overrides: dict[str, Any] = {}
    for item in a.param:
        name, sep, text = item.partition(":=")
        if not sep:
            print(f"replay-controller: -p {item!r}: expected NAME:=VALUE", file=sys.stderr)
            return exits.BAD_INPUT
        overrides[name] = yaml.safe_load(text)
    try:
        sc = load_scenario(a.bag)
        from capsule_analysis.analyze import fold_extents
        folds = fold_extents(sc.sim_values)
        recorded = recorded_outcome(sc, folds)
        rr = rerun(sc, overrides)
    except ScenarioError as exc:
        print(f"replay-controller: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    except KeyboardInterrupt:
        return exits.INTERRUPTED
    rec_row, new_row = recorded.row(), rr.outcome.row()
    report = {"bag": str(a.bag), "overrides": overrides, "recorded": rec_row, "closed_loop": new_row,
              "identical": rec_row == new_row, "diverged": rr.diverged_at, "latency_chunks": rr.latency_chunks,
              "latencies": rr.latencies, "identical_sample_chunks": rr.identical_samples,
              "shadow_driver_mismatch_at": rr.shadow_mismatch}
    if a.json:
        print(json.dumps(report))
        return exits.OK
    print(f"replay-controller: {a.bag}: the recorded scenario re-run without ROS"
          + (f", controller changed: {overrides}" if overrides else ", controller unchanged"))
    d = rr.diverged_at
    if d is None:
        print("replay-controller: every command equal to the recorded one; "
              f"{rr.identical_samples} chunks of samples equal to the recorded ones bit for bit")
    else:
        print(f"replay-controller: the re-run's commands differ from command {d['index']} (t = {d['time']:.6f} s) "
              f"on; from there the new commands reach the driver {rr.latency_chunks} chunk(s) after their "
              f"stamp's chunk (the recording's most common latency: {rr.latencies})")
    if rr.shadow_mismatch is not None:
        print(f"replay-controller: WARNING: the shadow driver could not follow the recorded pieces from "
              f"t = {rr.shadow_mismatch:.6f} s")
    width = max(len(k) for k in rec_row)
    print(f"  {'':{width}}  {'recorded':>24}  {'closed loop':>24}")
    for k in rec_row:
        print(f"  {k:{width}}  {_fmt(rec_row[k]):>24}  {_fmt(new_row[k]):>24}")
    print("replay-controller: outcomes " + ("identical" if report["identical"] else "differ"))
    return exits.OK
