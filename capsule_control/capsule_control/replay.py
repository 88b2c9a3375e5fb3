"""`./capsule replay-controller BAG`: a recorded run's inputs through the controller's pure logic,
its commands compared with the recorded /coil/command, message by message (regression test).

What is fed is what the node consumed, in the order it was sent (publish time,
capsule_bag.reader.sent_order; the recorder's log time is its own arrival order, in which a
sample DDS had to repair comes late although the controller may have had it in time): the
state stream the node followed (parameter state_input: every /capsule/state_batch, sampled at
state_rate as the node does (node.batch_samples), or every /capsule/state; `on_state` with the
stamp, x_c, v_c) and every /coil/status (`on_driver_status`). A bag whose recorded parameters
have no state_input was made by a controller that followed /capsule/state. The node's one input that is not on the bag is its wall-clock staleness
check; the recorded /controller/status says when it fired (phase stale, stamped with the model
time of the last state the node had taken), and the replay applies it right after that state
(feed.StalePoints), not where the status lies among the inputs (it is sent when the check fires,
by then possibly after states the node had not yet received). The node gives a driver status to the logic before the first state stamped after
it (node.DriverStatusGate), not when it happens to arrive; the replay uses the same gate, so
the logic's input is the same sequence. The configuration is the controller's parameters recorded in the bag (the
`capsule_parameters` record, `record --node-params capsule_controller`, which the demo does),
unless overridden with -p NAME:=VALUE; a bag without them is replayed with
config/controller.yaml and says so.

Exit 0: every replayed command equals the recorded one (stamp and every field, exactly) and
there are as many; 1: the first divergence is reported, or the bag is damaged (replayed up to
the damage, as every command treats a partly readable bag); 2: bad input (no bag, no state in
it, a bad parameter).

Only what the controller is known to have seen is compared: replayed commands stamped after its
last recorded command or status (a run cut short stops the controller before the simulator,
whose last states then reach the bag only) are counted, not compared, and the report says
where the recording ends for the controller.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from capsule_graph import exits, topics as T
from capsule_params.cli import Parser

COMMAND_FIELDS = ("amplitude", "frequency", "ramp_time", "start_phase", "burst_time")
INPUTS = tuple(t.name for t in (T.STATE, T.STATE_BATCH, T.COIL_STATUS, T.CONTROLLER_STATUS))


class ReplayError(Exception):
    """Bad input: the message names what is wrong (exit 2)."""


def recorded_config(bag: str | Path) -> tuple[dict[str, Any] | None, str]:
    """The controller's parameters recorded in the bag, or None; and where they came from."""
    import yaml

    from capsule_bag.reader import BagReader
    from capsule_bag.rosbag2_format import PARAMS_RECORD

    from .params import NODE_NAME

    meta = BagReader(bag).read_all().metadata.get(PARAMS_RECORD, {})
    text = meta.get("/" + NODE_NAME)
    if not text or text.startswith("#"):
        return None, f"the bag holds no parameters of /{NODE_NAME}"
    data = yaml.safe_load(text) or {}
    from .params import PARAMETERS

    vals = {k: v for k, v in data.get("/" + NODE_NAME, {}).get("ros__parameters", {}).items()
            if k in PARAMETERS}     # not rclpy's own (use_sim_time, start_type_description_service)
    return vals, f"recorded in the bag ({PARAMS_RECORD} /{NODE_NAME})"


def _stamp_ns(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def controller_values(bag: str | Path, overrides: dict[str, Any] | None = None) -> tuple[dict[str, Any], str]:
    """The controller's parameters a replay of `bag` runs with (recorded, else
    config/controller.yaml; then `overrides`), validated, and where they came from. Raises
    ReplayError (unreadable bag, refused parameter, map missing)."""
    from capsule_bag.reader import BagError

    from .node import build_controller
    from .params import ParameterError, load_file, resolve, validate

    try:
        vals, source = recorded_config(bag)
    except BagError as exc:
        raise ReplayError(str(exc)) from None
    try:
        if vals is None:
            source += "; replayed with config/controller.yaml"
            vals = load_file(resolve("config/controller.yaml"))
        elif "state_input" not in vals:
            vals = {**vals, "state_input": "state"}   # before the node followed batches
        values = validate({**vals, **(overrides or {})})
        build_controller(values)      # the map is there and has a cruise
    except (ParameterError, ValueError) as exc:
        raise ReplayError(f"controller configuration: {exc}") from None
    return values, source


def first_divergence(recorded: list, replayed: list[tuple[int, Any]]) -> dict[str, Any] | None:
    """The first command where `replayed` ((stamp [ns], command with COMMAND_FIELDS) in send
    order) differs from `recorded` (ExcitationCommand messages in recorded order): index, time
    [s], field (stamp, a COMMAND_FIELDS name, or count when one list ends first), recorded and
    replayed value; None if every command is equal, exactly, and there are as many."""
    for i in range(max(len(recorded), len(replayed))):
        rec = recorded[i] if i < len(recorded) else None
        rep = replayed[i] if i < len(replayed) else None
        if rec is None or rep is None:
            return {"index": i, "time": (_stamp_ns(rec) if rec is not None else rep[0]) * 1e-9,
                    "field": "count", "recorded": len(recorded), "replayed": len(replayed)}
        pairs = [("stamp", _stamp_ns(rec), rep[0])] + \
                [(f, getattr(rec, f), getattr(rep[1], f)) for f in COMMAND_FIELDS]
        bad = next(((f, a, b) for f, a, b in pairs if a != b), None)
        if bad is not None:
            return {"index": i, "time": _stamp_ns(rec) * 1e-9, "field": bad[0],
                    "recorded": bad[1] * 1e-9 if bad[0] == "stamp" else bad[1],
                    "replayed": bad[2] * 1e-9 if bad[0] == "stamp" else bad[2]}
    return None


def recorded_commands(bag: str | Path) -> list:
    """Every /coil/command of the bag (ExcitationCommand), in log-time order."""
    from capsule_bag.reader import BagReader
    from capsule_msgs.msg import ExcitationCommand
    from rclpy.serialization import deserialize_message

    return [deserialize_message(raw.data, ExcitationCommand)
            for raw in BagReader(bag).messages_by_time({T.COIL_COMMAND.name}, order="sent")]


def replay(bag: str | Path, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the replay; returns the report (see module docstring). Raises ReplayError."""
    from capsule_bag.reader import BagReader
    from capsule_msgs.msg import CapsuleState, CapsuleStateBatch, ControllerStatus, CoilDriverStatus, ExcitationCommand
    from rclpy.serialization import deserialize_message

    from capsule_graph.ros_time import to_seconds

    from .feed import StalePoints
    from .logic import Phase
    from .node import DriverStatusGate, batch_samples, build_controller, command_due, driver_info, to_stamp

    values, source = controller_values(bag, overrides)
    ctrl = build_controller(values)
    period = ctrl.cfg.command_period
    state_topic = T.STATE_BATCH.name if ctrl.cfg.state_input == "state_batch" else T.STATE.name
    types = {state_topic: CapsuleStateBatch if state_topic.endswith("batch") else CapsuleState,
             T.COIL_STATUS.name: CoilDriverStatus,
             T.CONTROLLER_STATUS.name: ControllerStatus, T.COIL_COMMAND.name: ExcitationCommand}
    recorded: list = []
    replayed: list = []
    n_in = {t: 0 for t in INPUTS}
    last_sent, t_cmd = None, -float("inf")
    stale_applied = 0
    t_end = None          # the last state sample fed
    last_status_ns = None   # the newest model time a /controller/status says the controller saw
    reader = BagReader(bag)
    gate = DriverStatusGate(ctrl.on_driver_status)
    statuses = [deserialize_message(raw.data, ControllerStatus)
                for raw in reader.messages_by_time({T.CONTROLLER_STATUS.name}, order="sent")]
    stale = StalePoints(((_stamp_ns(m), m.phase, m.message) for m in statuses), Phase.STALE)
    for raw in reader.messages_by_time(set(types), order="sent"):
        m = deserialize_message(raw.data, types[raw.topic])
        if raw.topic == T.COIL_COMMAND.name:
            recorded.append(m)
            continue
        n_in[raw.topic] += 1
        if raw.topic == T.COIL_STATUS.name:
            gate.offer(to_seconds(m.header.stamp), driver_info(m))
            if ctrl.phase == Phase.STALE:
                gate.flush()
        elif raw.topic == T.CONTROLLER_STATUS.name:
            last_status_ns = max(_stamp_ns(m), last_status_ns or 0)
        else:
            if raw.topic == T.STATE.name:
                samples = [(to_seconds(m.header.stamp), m.x_c, m.v_c)]      # as the node reads it
            else:
                try:
                    samples = batch_samples(m, ctrl.cfg.state_rate)
                except ValueError as exc:
                    raise ReplayError(f"{bag}: /capsule/state_batch {m.batch_seq}: {exc}") from None
            for t, x_c, v_c in samples:
                t_end = t
                gate.before_state(t)
                cmd = ctrl.on_state(t, x_c, v_c)
                st = to_stamp(t)
                t_ns = st.sec * 1_000_000_000 + st.nanosec
                if command_due(cmd, last_sent, t, t_cmd, period):
                    replayed.append((t_ns, cmd))
                    last_sent, t_cmd = cmd, t
                why = stale.due(t_ns)
                if why is not None:        # the node's wall-clock input, after the state it fired at
                    gate.flush()
                    ctrl.on_stale(why)
                    last_sent = None
                    stale_applied += 1
    # a damaged bag is replayed up to the damage and reported as partly read (exit 1), as the other
    # commands do; only a bag with nothing to replay is bad input
    if not n_in[state_topic] and reader.contents.problems:
        raise ReplayError("; ".join(reader.contents.problems[:3]))
    if not n_in[state_topic]:
        raise ReplayError(f"{bag}: no {state_topic} recorded (the controller's input, state_input "
                          f"{ctrl.cfg.state_input}): record it (`record --suite`)")
    # the recording ends for the controller at its last command or status: a run cut short stops
    # the controller before the simulator, whose last states no controller saw (issue 23: the
    # view killed mid-demo, then "divergence at command 158, recorded 158, replayed 177")
    ends = [x for x in (_stamp_ns(recorded[-1]) if recorded else None, last_status_ns) if x is not None]
    end_ns = max(ends) if ends else None
    after = [r for r in replayed if end_ns is not None and r[0] > end_ns]
    replayed = replayed[:len(replayed) - len(after)]
    divergence = first_divergence(recorded, replayed)
    return {"bag": str(bag), "configuration": source, "overrides": dict(overrides or {}),
            "inputs": {t.lstrip("/"): n for t, n in n_in.items()}, "stale_applied": stale_applied,
            "inputs_end": t_end, "recorded_commands": len(recorded), "replayed_commands": len(replayed),
            "controller_end": end_ns * 1e-9 if end_ns is not None else None, "not_compared_after_end": len(after),
            "divergence": divergence, "identical": divergence is None,
            "damaged": list(reader.contents.problems[:3])}


def parser() -> argparse.ArgumentParser:
    """The command line of `./capsule replay-controller` (offline, and --over-ros, which
    capsule_bringup.replay_ros runs: a bring-up, which this package may not import)."""
    ap = Parser(prog="./capsule replay-controller", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="bag directory or .mcap file")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="override a recorded controller parameter (repeatable)")
    ap.add_argument("--json", action="store_true", help="print the report as one JSON object")
    ap.add_argument("--over-ros", action="store_true",
                    help="through a player, a live controller node and a recorder on a ROS domain of "
                         "their own (the same comparison, over DDS, at the recorded timing)")
    ap.add_argument("-r", "--rate", type=float, default=1.0, help="with --over-ros: the player's rate (default 1)")
    ap.add_argument("-o", "--output", metavar="DIR",
                    help="with --over-ros: keep the live controller's recording there (default: a "
                         "temporary directory, removed)")
    ap.add_argument("--domain-id", type=int, metavar="N",
                    help="with --over-ros: ROS_DOMAIN_ID (default: a free one, held by a lock file)")
    ap.add_argument("--verbose", action="store_true", help="with --over-ros: echo the children's output on stderr")
    ap.add_argument("--closed-loop", action="store_true",
                    help="instead: re-run the recorded scenario (simulator parameters, folds, initial state, "
                         "driver) without ROS with the controller as changed by -p, and print the recorded and "
                         "the new outcome side by side (capsule_analysis.replay_closed_loop)")
    return ap


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """-p NAME:=VALUE items as {name: YAML value}; ReplayError for an item without :=."""
    from capsule_params.cli import load_yaml

    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition(":=")
        if not sep:
            raise ReplayError(f"-p {item!r}: expected NAME:=VALUE")
        out[name] = load_yaml(text)
    return out


def print_report(rep: dict[str, Any], bag: str, as_json: bool, how: str = "the controller") -> None:
    if as_json:
        print(json.dumps(rep))
        return
    n_states = rep['inputs'][T.STATE.relative] or rep['inputs'][T.STATE_BATCH.relative]
    what = "states" if rep['inputs'][T.STATE.relative] else "state batches"
    print(f"replay-controller: {bag}: {n_states} {what}, "
          f"{rep['inputs'][T.COIL_STATUS.relative]} driver statuses through {how} "
          f"(configuration {rep['configuration']}"
          + (f", overridden: {rep['overrides']}" if rep["overrides"] else "") + ")")
    if rep.get("controller_end") is not None:
        print(f"replay-controller: the recording ends for the controller at t = {rep['controller_end']:.6f} s "
              f"(its last command or status); {rep['not_compared_after_end']} replayed command(s) after it "
              "not compared")
    d = rep["divergence"]
    if d is None:
        print(f"replay-controller: no divergence: {rep['replayed_commands']} commands, each equal to the recorded one")
    else:
        print(f"replay-controller: first divergence at command {d['index']} (t = {d['time']:.6f} s): "
              f"{d['field']} recorded {d['recorded']!r}, replayed {d['replayed']!r}")


def main(argv: list[str]) -> int:
    """Offline only: `./capsule replay-controller` is capsule_bringup.replay_ros.main, which
    runs --over-ros itself and the offline replay through `run`."""
    a = parser().parse_args(argv[1:])
    if a.over_ros:
        print("replay-controller: --over-ros is a bring-up: run it as ./capsule replay-controller BAG --over-ros",
              file=sys.stderr)
        return exits.BAD_INPUT
    if a.closed_loop:   # the re-run needs the model and the simulator's runner, which this package must not import
        print("replay-controller: --closed-loop is run by `./capsule replay-controller` "
              "(capsule_analysis.replay_closed_loop)", file=sys.stderr)
        return exits.BAD_INPUT
    return run(a)


def run(a: argparse.Namespace) -> int:
    """The offline replay of the parsed command line; its exit code."""
    try:
        rep = replay(a.bag, parse_overrides(a.param))
    except ReplayError as exc:
        print(f"replay-controller: {exc}", file=sys.stderr)
        return exits.BAD_INPUT
    except KeyboardInterrupt:
        return exits.INTERRUPTED
    print_report(rep, a.bag, a.json)
    if rep["damaged"]:
        print(f"replay-controller: {a.bag} is damaged, replayed what is readable: {'; '.join(rep['damaged'])}",
              file=sys.stderr)
        return exits.FAILED
    return exits.OK if rep["identical"] else exits.FAILED
