"""The suite's logging: through rclpy's loggers, so a node's lines come out in ROS's console
format (`[INFO] [stamp] [capsule_controller]: ...` on stderr), reach `/rosout` (rqt_console,
Foxglove's Log panel, `ros2 topic echo /rosout`) and honour `--ros-args --log-level`.

Two kinds of output stay on stdout, as plain lines, because programs read them:
- `protocol(...)`: a node's machine-readable lines, `READY ...` (the recorder, the view) and a
  node's closing `SUMMARY {json}` (what the bring-up judges a run by);
- a command's own results (`./capsule demo`'s outcome, `info`, `analyze`), which are not logs.

A logger named after a node publishes to /rosout once that node exists (rcl maps logger names
to node publishers), so the same logger serves before (console only) and after node creation.
"""
from __future__ import annotations

import json
import sys
from typing import Any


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


def summary(node: str, **fields: Any) -> None:
    """A node's closing account as one line, `SUMMARY {"node": ..., ...}` (JSON), on stdout."""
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
