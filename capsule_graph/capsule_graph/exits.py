"""The exit codes of every command and node of the suite (README, "Exit codes"), by name.

One convention: 0 ok; 1 the run failed or a file was only partly read; 2 bad input (refused
before anything started); 128 + N killed by signal N's request (130 SIGINT, 143 SIGTERM) for a
command that was interrupted. A ROS node asked to stop by SIGINT/SIGTERM has done its job and
exits OK.
"""
from __future__ import annotations

import signal

OK = 0
FAILED = 1
BAD_INPUT = 2
INTERRUPTED = 128 + int(signal.SIGINT)     # 130
TERMINATED = 128 + int(signal.SIGTERM)     # 143


def interrupted_by(signum: int) -> int:
    """The exit code of a command stopped by signal `signum`."""
    return 128 + int(signum)
