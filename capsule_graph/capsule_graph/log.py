"""The suite's logging: through rclpy's loggers, so a node's lines come out in ROS's console
format (`[INFO] [stamp] [capsule_controller]: ...` on stderr), reach `/rosout` (rqt_console,
Foxglove's Log panel, `ros2 topic echo /rosout`) and honour `--ros-args --log-level`.

Two kinds of output stay on stdout, as plain lines, because programs read them:
- `protocol(...)`: a node's machine-readable lines, `READY ...` (the recorder, the view) and a
  node's closing `SUMMARY {json}` (what the bring-up judges a run by; its field names: FIELDS);
- a command's own results (`./capsule demo`'s outcome, `info`, `analyze`), which are not logs.

A logger named after a node publishes to /rosout once that node exists (rcl maps logger names
to node publishers), so the same logger serves before (console only) and after node creation.
"""
from __future__ import annotations

import json
import sys
from typing import Any

from . import topics as T


def logger(name: str):
    """The rclpy logger named `name` (a node's default logger name is the node's name)."""
    from rclpy.logging import get_logger

    return get_logger(name)


class NodeLog:
    """A node module's logger: named after the node until the node exists, then the node's own
    (`bind`), whose name follows a remapped name or namespace (`__ns:=/lab` logs as
    `lab.capsule_sim`), so that its lines reach /rosout under the node's name."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._logger = None

    def bind(self, node) -> None:
        self._logger = node.get_logger()

    @property
    def logger(self):
        if self._logger is None:
            self._logger = logger(self._name)
        return self._logger

    def debug(self, msg: str) -> None:
        self.logger.debug(msg)

    def info(self, msg: str) -> None:
        self.logger.info(msg)

    def warning(self, msg: str) -> None:
        self.logger.warning(msg)

    def error(self, msg: str) -> None:
        self.logger.error(msg)


def protocol(line: str) -> None:
    """A machine-readable line on stdout, flushed at once (a supervisor waits for it)."""
    print(line, file=sys.stdout, flush=True)


SUMMARY = "SUMMARY "

# Every field a SUMMARY line may hold, defined once (a bring-up judges a run by these names:
# capsule_bringup.judge). Counts are messages this node sent or took unless said otherwise;
# times are model time [s] unless marked wall.
FIELDS: dict[str, str] = {
    # every node
    "node": "the node's name",
    "exit_code": "the exit code the process ends with (capsule_graph.exits)",
    "conflict": "the CONFLICT text when a second publisher of a topic this node must be alone on "
                "appeared on the domain (capsule_graph.handshake.conflict_text); '' when none",
    # the simulator
    "model_time": "model time the run reached [s]",
    "external_coil": "the excitation came from a driver node (/coil/applied), not the in-process driver",
    "zero_force_chunks": "chunks integrated at zero force because no driver piece came in time (at a stop too)",
    "zero_force_from": "model time where the first of those chunks began [s]; null when none",
    "applied_until": "end of the last driver piece integrated [s]; null when none",
    "state": "/capsule/state messages published",
    "batches": "/capsule/state_batch messages published (and as many /capsule/events arrays)",
    "events": "hybrid events published (in the /capsule/events arrays)",
    "clock": "/clock messages published",
    "late": "times the real-time schedule fell behind and restarted",
    "blocked": "publishes that waited for a lossless subscriber",
    "dropped": "messages not sent (only on a forced stop or a subscriber given up)",
    "longest_stall": "longest wall time one publish stayed blocked [s, wall]",
    "wall": "wall time from start-up to the end [s, wall]",
    # a coil driver's commander gate (the simulator's in-process coil, the driver node)
    "commander": "the node obeyed on /coil/command, as the graph names it; '' when none was named",
    "commands_refused": "/coil/command messages refused as not the commander's",
    "intruders": "other publishers of /coil/command while commands were refused: node -> refusals seen",
    # the driver node
    "applied": "/coil/applied messages published",
    "status": "/coil/status messages published",
    "driver_state": "the driver contract's state at the end (e.g. inactive, fault)",
    "drained": "every subscriber acknowledged every /coil/applied and /coil/status message",
    # the recorder
    "messages": "messages written to the bag, per topic",
    "gaps": "sequence gaps found while recording, per topic (topics without gaps left out)",
    "closed": "the bag was closed whole (no write failed)",
    "bag": "the bag's path",
    # the controller
    "commands": "/coil/command messages published",
    "statuses": "/controller/status messages published",
    "folds_crossed": "folds the controller counts as crossed",
    "phase": "the controller's last phase",
    "last_command_t": "model time [s] of the controller's last /coil/command (null: none)",
    "stale_at": "model time [s] of the last state each time the controller went STALE (no state for "
                "stale_timeout of wall time; the last entry is the run's end when the simulator stopped first)",
    "driver_faults": "each driver fault the controller saw, [model time [s] of its last state (null: none yet), "
                     "reason]: it commands nothing after one",
    # the player
    "published": "messages the player published",
    "late_max": "the most a played message went out after its due time (recorded timing at the rate) [s, wall]",
    "late_at": "bag time of that message [s since the first played message]; null when none was played",
    # the live view (an observer)
    "scenes": "/view/scene messages sent to Foxglove clients",
    "plot_samples": "plot samples sent to Foxglove clients",
}


# The SUMMARY fields that count a topic's messages as their publisher sent them: a bring-up holds
# the bag to these (a lost tail leaves no sequence gap to see; measured: a launch's bag held 5994
# of the 11001 /capsule/state sent, gap-free)
SENT_FIELDS: dict[str, tuple[str, ...]] = {
    "state": (T.STATE.name,), "batches": (T.STATE_BATCH.name, T.EVENTS.name),
    "applied": (T.COIL_APPLIED.name,), "status": (T.COIL_STATUS.name,),
    "commands": (T.COIL_COMMAND.name,), "statuses": (T.CONTROLLER_STATUS.name,),
}


def summary(node: str, **fields: Any) -> None:
    """A node's closing account as one line, `SUMMARY {"node": ..., ...}` (JSON), on stdout.
    Every field name is one of FIELDS (a name defined nowhere is a programming error)."""
    unknown = sorted(set(fields) - set(FIELDS))
    if unknown:
        raise ValueError(f"SUMMARY fields not in capsule_graph.log.FIELDS: {', '.join(unknown)}")
    protocol(SUMMARY + json.dumps({"node": node, **fields}, sort_keys=True, default=str))


def parse_summary(line: str) -> dict | None:
    """The fields of a SUMMARY line (anywhere in the line: a supervisor may prefix it), else None."""
    i = line.find(SUMMARY + "{")
    if i < 0:
        return None
    try:
        out = json.loads(line[i + len(SUMMARY):])
    except ValueError:
        return None
    return out if isinstance(out, dict) else None
